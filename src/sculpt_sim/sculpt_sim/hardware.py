"""The simulated robot: the arm port (sculpt_core.arm) on the simulated cell.

``move`` takes the hand to a pose, ``set_width`` the fingers to a width: closing them with the
hand at a pose squeezes the clay there. Motion takes distance / speed x ``time_scale`` seconds
of wall time (0 = instantaneous), and ``stop`` ends a motion in progress at once.
fake_hardware serves it over ROS (sculpt_msgs/srv/HardwareCommand); ``LocalArm`` hands it to
the plan executor in one process.
"""
from __future__ import annotations

import threading

import numpy as np

from sculpt_core.arm import ArmState, BackendError, HandPose
from sculpt_core.cell_config import CellConfig


class HardwareError(RuntimeError):
    pass


class SimHardware:
    """A simulated arm and gripper. ``on_squeeze(grasp)`` is called when the fingers close
    on the clay: SimulatedCell.grasp for the simulated clay, or the next recorded state in replay."""

    def __init__(self, cell: CellConfig, on_squeeze, time_scale: float = 0.0):
        self.on_squeeze = on_squeeze
        self.time_scale = time_scale
        self.max_opening = cell.gripper.max_opening
        self.pose = np.array(cell.observation_pose_with_yaw, dtype=float)
        self.width = self.max_opening
        self.grasps_executed = 0
        self._stop = threading.Event()
        self.lock = threading.RLock()

    def _wait(self, seconds: float) -> bool:
        """Sleep as the motion would take; False if stopped meanwhile."""
        if seconds > 0 and self._stop.wait(seconds * self.time_scale):
            return False
        return not self._stop.is_set()

    def stop(self) -> None:
        self._stop.set()

    def clear_stop(self) -> None:
        self._stop.clear()

    def move(self, pose, speed: float) -> None:
        target = np.asarray(pose, dtype=float)
        if target.shape != (4,) or not np.isfinite(target).all():
            raise HardwareError(f"move needs a finite pose [x, y, z, yaw], got {list(pose)}")
        if speed <= 0:
            raise HardwareError("move needs speed > 0")
        self.clear_stop()
        distance = float(np.linalg.norm(target[:3] - self.pose[:3]))
        done = self._wait(distance / speed)
        with self.lock:
            self.pose = target if done else self.pose
        if not done:
            raise HardwareError("motion stopped")

    def set_width(self, width: float, speed: float) -> bool:
        """The fingers to ``width``; True when they closed (a squeeze of the clay)."""
        if not 0 <= width <= self.max_opening + 1e-9:
            raise HardwareError(f"width {width:.4f} m outside [0, {self.max_opening}]")
        if speed <= 0:
            raise HardwareError("set_width needs speed > 0")
        self.clear_stop()
        if not self._wait(abs(width - self.width) / speed):
            raise HardwareError("motion stopped")
        with self.lock:
            squeezed = width < self.width
            if squeezed:
                self.on_squeeze(np.array([*self.pose, width]))
                self.grasps_executed += 1
            self.width = float(width)
        return squeezed

    def command(self, command: str, pose=(), width: float = 0.0, speed: float = 0.0) -> dict:
        """One HardwareCommand request (move, set_width, stop, state): {'pose', 'width',
        'squeezed': bool}."""
        squeezed = False
        if command == "stop":
            self.stop()
        elif command == "move":
            self.move(pose, speed)
        elif command == "set_width":
            squeezed = self.set_width(width, speed)
        elif command != "state":
            raise HardwareError(f"unknown command {command!r} (move, set_width, stop, state)")
        return {"pose": self.pose.copy(), "width": self.width, "squeezed": squeezed}


class LocalArm:
    """A SimHardware behind the arm port, in one process (library use and fast tests of the
    plan executor; the driver talks to fake_hardware over ROS instead)."""

    startup_error = None
    fault = None
    connected = True

    def __init__(self, hardware: SimHardware):
        self.hardware = hardware

    def _state(self) -> ArmState:
        return ArmState(HandPose.of(self.hardware.pose), float(self.hardware.width))

    def move(self, pose: HandPose, speed: float, guarded: bool = False) -> ArmState:
        try:
            self.hardware.move(pose.as_tuple(), speed)
        except HardwareError as exc:
            raise BackendError(f"hardware 'move' failed: {exc}") from None
        return self._state()

    def set_width(self, width: float, speed: float) -> ArmState:
        try:
            self.hardware.set_width(width, speed)
        except HardwareError as exc:
            raise BackendError(f"hardware 'set_width' failed: {exc}") from None
        return self._state()

    def state(self) -> ArmState:
        return self._state()

    def stop(self) -> None:
        self.hardware.stop()

    def recover(self) -> bool:
        return False
