"""The simulated robot: executes the driver's low-level commands on the simulated cell.

Commands (see sculpt_msgs/srv/HardwareCommand): move, fingers, grasp, stop, state. A "grasp"
closing the fingers to a width with the hand at a pose squeezes the clay there. Motion takes
distance / speed x ``time_scale`` seconds of wall time (0 = instantaneous), and "stop" ends
a motion in progress at once.
"""
from __future__ import annotations

import threading

import numpy as np

from sculpt_msgs_py.cell_config import CellConfig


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

    def command(self, command: str, pose=(), width: float = 0.0, speed: float = 0.0,
                force: float = 0.0) -> dict:
        """Execute one command; returns {'pose', 'width', 'squeezed': bool}."""
        squeezed = False
        if command == "stop":
            self.stop()
        elif command == "state":
            pass
        elif command == "move":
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
        elif command in ("fingers", "grasp"):
            if not 0 <= width <= self.max_opening + 1e-9:
                raise HardwareError(f"width {width:.4f} m outside [0, {self.max_opening}]")
            if speed <= 0:
                raise HardwareError(f"{command} needs speed > 0")
            self.clear_stop()
            if not self._wait(abs(width - self.width) / speed):
                raise HardwareError("motion stopped")
            with self.lock:
                if command == "grasp" and width < self.width:
                    self.on_squeeze(np.array([*self.pose, width]))
                    self.grasps_executed += 1
                    squeezed = True
                self.width = float(width)
        else:
            raise HardwareError(f"unknown command {command!r}")
        return {"pose": self.pose.copy(), "width": self.width, "squeezed": squeezed}


class LocalBackend:
    """A SimHardware behind gripper_driver's backend interface, in one process (library use and
    fast tests of the driver's executor; the node talks to fake_hardware over ROS instead)."""

    def __init__(self, hardware: SimHardware):
        self.hardware = hardware

    def command(self, command, pose=(), width=0.0, speed=0.0, force=0.0, phase=""):
        from sculpt_robot.backends import BackendError
        try:
            state = self.hardware.command(command, pose, width, speed, force)
        except HardwareError as exc:
            raise BackendError(f"hardware '{command}' failed: {exc}") from None
        return list(state["pose"]), state["width"]
