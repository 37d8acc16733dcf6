"""Robot backends for gripper_driver, behind one interface:

    backend.command(command, pose=(), width=0.0, speed=0.0, force=0.0) -> (pose, width)
    raising BackendError with the reason on failure.

- ``RosHardwareBackend`` (sim): the fake_hardware node's HardwareCommand service.
- ``FrankyBackend`` (real): a Franka arm and gripper through franky-control; imported only
  when chosen, so everything else installs without it. ``franky_plan`` is the list of franky
  calls a command becomes, unit-tested without a robot.
"""
from __future__ import annotations

import math

from sculpt_msgs_py.runtime import wait_future, wait_until_ready


class BackendError(RuntimeError):
    pass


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

    def wait_ready(self, timeout: float) -> bool:
        return wait_until_ready(self.client, timeout)

    def _wait(self, future, what: str, timeout: float):
        try:
            return wait_future(future, timeout, f"hardware '{what}'")
        except TimeoutError as exc:
            raise BackendError(str(exc)) from None

    def command(self, command, pose=(), width=0.0, speed=0.0, force=0.0):
        if command == "stop":
            if not self.stop_client.service_is_ready():
                raise BackendError(f"hardware stop service {self.service}/stop is not available")
            self._wait(self.stop_client.call_async(self.trigger.Request()), "stop", 5.0)
            return [], 0.0
        if not wait_until_ready(self.client, min(self.timeout, 30.0)):
            raise BackendError(f"hardware service {self.service} is not available")
        req = self.srv_type.Request(command=command, pose=[float(v) for v in pose],
                                    width=float(width), speed=float(speed), force=float(force))
        resp = self._wait(self.client.call_async(req), command, self.timeout)
        if resp is None or not resp.success:
            raise BackendError(f"hardware '{command}' failed: "
                               f"{resp.message if resp else 'no response'}")
        return list(resp.pose), resp.width


def franky_plan(command, pose=(), width=0.0, speed=0.0, force=0.0, max_speed=0.1):
    """The franky calls for one command, as (call, kwargs) tuples (no robot needed)."""
    if command == "move":
        x, y, z, yaw = pose
        # Fingers pointing down (rotation pi about x), then yaw about the base z.
        q = [math.cos(yaw / 2), -math.sin(yaw / 2), 0.0, 0.0]     # (x, y, z, w) of Rz*Rx(pi)
        return [("CartesianMotion", {"position": [x, y, z], "quaternion_xyzw": q,
                                     "relative_dynamics_factor": min(1.0, speed / max_speed)})]
    if command == "fingers":
        return [("gripper.move", {"width": width, "speed": speed})]
    if command == "grasp":
        return [("gripper.grasp", {"width": width, "speed": speed, "force": force,
                                   "epsilon_inner": 0.005, "epsilon_outer": 0.08})]
    if command == "stop":
        return [("robot.stop", {}), ("gripper.stop", {})]
    if command == "state":
        return []
    raise BackendError(f"unknown command {command!r}")


class FrankyBackend:
    """A real Franka. The TCP is configured as the fingertip midpoint in franky/Desk."""

    def __init__(self, robot_ip: str, max_speed: float = 0.1):
        try:
            import franky
        except ImportError as exc:
            raise BackendError("backend 'franky' needs the franky-control package "
                               "(pip install franky-control) and a reachable robot") from exc
        self.franky = franky
        self.robot = franky.Robot(robot_ip)
        self.robot.recover_from_errors()
        self.gripper = franky.Gripper(robot_ip)
        self.max_speed = max_speed

    def command(self, command, pose=(), width=0.0, speed=0.0, force=0.0):
        f = self.franky
        try:
            for call, kw in franky_plan(command, pose, width, speed, force, self.max_speed):
                if call == "CartesianMotion":
                    target = f.Affine(kw["position"], kw["quaternion_xyzw"])
                    self.robot.relative_dynamics_factor = kw["relative_dynamics_factor"]
                    self.robot.move(f.CartesianMotion(target))
                elif call == "gripper.move":
                    self.gripper.move(kw["width"], kw["speed"])
                elif call == "gripper.grasp":
                    self.gripper.grasp(kw["width"], kw["speed"], kw["force"],
                                       epsilon_inner=kw["epsilon_inner"],
                                       epsilon_outer=kw["epsilon_outer"])
                elif call == "robot.stop":
                    self.robot.stop()
                elif call == "gripper.stop":
                    self.gripper.stop()
        except Exception as exc:     # franky raises its own error types
            self.robot.recover_from_errors()
            raise BackendError(f"franky {command} failed: {exc}") from exc
        state = self.robot.current_cartesian_state.pose.end_effector_pose
        yaw = 2 * math.atan2(-state.quaternion[0], state.quaternion[3])
        return [*state.translation, yaw], self.gripper.width
