"""The arms gripper_driver and teach drive or watch, behind the arm port
(sculpt_core.arm), and the one factory that picks one from a node's ArmParameters:

- ``RosHardwareArm`` (``backend: sim``): the simulated cell's HardwareCommand service
  (fake_hardware);
- ``FrankyBackend`` (``backend: franky``): a Franka arm and hand through franky-control
  (sculpt_robot.franky_backend); imported only when chosen, so everything else runs without
  franky.
"""
from __future__ import annotations

import time

from sculpt_core.arm import ArmState, BackendError, HandPose

from .arm_parameters import ArmParameters


class RosHardwareArm:
    """The simulated arm over ROS: each port call is one HardwareCommand request; stops go
    through their own Trigger service so they overtake a motion in progress."""

    startup_error = None
    fault = None

    def __init__(self, node, service: str, callback_group, timeout: float = 60.0):
        from sculpt_msgs.srv import HardwareCommand
        from std_srvs.srv import Trigger
        self.srv_type, self.trigger = HardwareCommand, Trigger
        self.client = node.create_client(HardwareCommand, service, callback_group=callback_group)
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

    def _call(self, command: str, **fields) -> ArmState:
        from sculpt_msgs_py.runtime import wait_until_ready
        if not wait_until_ready(self.client, min(self.timeout, 30.0)):
            raise BackendError(f"hardware service {self.service} is not available")
        response = self._wait(self.client.call_async(self.srv_type.Request(command=command,
                                                                           **fields)),
                              command, self.timeout)
        if response is None or not response.success:
            raise BackendError(f"hardware '{command}' failed: "
                               f"{response.message if response else 'no response'}")
        pose = HandPose.of(response.pose) if len(response.pose) == 4 else None
        return ArmState(pose, float(response.width) if pose is not None else None)

    def state_async(self, on_state) -> None:
        """Ask for the state without waiting: ``on_state(ArmState)`` when the answer comes,
        nothing if it fails (for a periodic publisher that must never block a shutdown)."""
        if not self.client.service_is_ready():
            return

        def done(future):
            r = None if future.exception() else future.result()
            if r is not None and r.success and len(r.pose) == 4:
                on_state(ArmState(HandPose.of(r.pose), float(r.width)))

        self.client.call_async(self.srv_type.Request(command="state")).add_done_callback(done)

    def move(self, pose: HandPose, speed: float, guarded: bool = False) -> ArmState:
        return self._call("move", pose=[float(v) for v in pose.as_tuple()], speed=float(speed),
                          guarded=bool(guarded))

    def set_width(self, width: float, speed: float) -> ArmState:
        return self._call("set_width", width=float(width), speed=float(speed))

    def state(self) -> ArmState:
        return self._call("state")

    def stop(self) -> None:
        if not self.stop_client.service_is_ready():
            raise BackendError(f"hardware stop service {self.service}/stop is not available")
        self._wait(self.stop_client.call_async(self.trigger.Request()), "stop", 5.0)

    def recover(self) -> bool:
        return False          # the simulated arm latches no errors


def make_arm(node, params: ArmParameters, cell, callback_group, **franky_options):
    """The arm the parameters name; a franky robot that is not up yet is retried for
    ``params.connect_timeout`` seconds (Ctrl-C stops the retrying)."""
    if params.backend == "sim":
        return RosHardwareArm(node, params.hardware_service, callback_group,
                              params.command_timeout)
    from .franky_backend import FrankyBackend
    deadline = time.monotonic() + params.connect_timeout
    while True:
        try:
            return FrankyBackend.for_cell(cell, params.robot_ip,
                                          realtime_config=params.realtime_config,
                                          **franky_options)
        except BackendError as exc:
            if "cannot connect" not in str(exc) or time.monotonic() > deadline:
                raise
            node.get_logger().warning(f"{exc}; retrying", throttle_duration_sec=5.0)
            time.sleep(1.0)
            if not node.context.ok():        # Ctrl-C / SIGTERM while retrying
                from rclpy.executors import ExternalShutdownException
                raise ExternalShutdownException() from None


def hardware_id(params: ArmParameters) -> str:
    return f"franky {params.robot_ip}" if params.backend == "franky" else \
        f"sim {params.hardware_service}"
