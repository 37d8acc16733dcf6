"""Robot backends for gripper_driver, behind one interface:

    backend.command(command, pose=(), width=0.0, speed=0.0, force=0.0, phase="")
        -> (pose [x, y, z, yaw], width), raising BackendError with the reason on failure.

- ``RosHardwareBackend`` (sim): the fake_hardware node's HardwareCommand service.
- ``FrankyBackend`` (real): a Franka arm and gripper through franky-control
  (sculpt_robot.franky_backend); imported only when chosen, so everything else installs
  without it.
"""
from __future__ import annotations



class BackendError(RuntimeError):
    """A backend command failed; the message says why.

    ``franky_type`` / ``franky_message``: the franky exception behind it (None if none);
    ``width``: the finger width reached (grasp/fingers failures); ``contact``: a descent stopped
    by the contact reaction; ``stopped``: a motion cut short by ``stop()``.
    """

    def __init__(self, message, *, franky_type=None, franky_message=None, width=None,
                 pose=None, contact=False, stopped=False):
        super().__init__(message)
        self.franky_type = franky_type
        self.franky_message = franky_message
        self.width = width
        self.pose = pose
        self.contact = contact
        self.stopped = stopped


class RosHardwareBackend:
    def __init__(self, node, service: str, callback_group, timeout: float = 60.0):
        from sculpt_msgs.srv import HardwareCommand
        from std_srvs.srv import Trigger
        self.srv_type, self.trigger = HardwareCommand, Trigger
        self.client = node.create_client(HardwareCommand, service, callback_group=callback_group)
        # Stops go through their own service so they overtake a motion in progress.
        self.stop_client = node.create_client(Trigger, service + "/stop",
                                              callback_group=callback_group)
        self.service, self.timeout = service, timeout

    @property
    def connected(self) -> bool:
        """The hardware service is up (for diagnostics; commands wait for it themselves)."""
        return self.client.service_is_ready()

    def _wait(self, future, what: str, timeout: float):
        from sculpt_msgs_py.runtime import wait_future
        try:
            return wait_future(future, timeout, f"hardware '{what}'")
        except TimeoutError as exc:
            raise BackendError(str(exc)) from None

    def command(self, command, pose=(), width=0.0, speed=0.0, force=0.0, phase=""):
        if command == "stop":
            if not self.stop_client.service_is_ready():
                raise BackendError(f"hardware stop service {self.service}/stop is not available")
            self._wait(self.stop_client.call_async(self.trigger.Request()), "stop", 5.0)
            return [], 0.0
        from sculpt_msgs_py.runtime import wait_until_ready
        if not wait_until_ready(self.client, min(self.timeout, 30.0)):
            raise BackendError(f"hardware service {self.service} is not available")
        req = self.srv_type.Request(command=command, pose=[float(v) for v in pose],
                                    width=float(width), speed=float(speed), force=float(force))
        resp = self._wait(self.client.call_async(req), command, self.timeout)
        if resp is None or not resp.success:
            raise BackendError(f"hardware '{command}' failed: "
                               f"{resp.message if resp else 'no response'}")
        return list(resp.pose), resp.width
