"""The arm port: what the plan executor asks of a robot, typed (no ROS, no robot library).

Every backend (the simulated arm over ROS, the simulated arm in-process, a Franka through
franky) implements it; poses are the fingertip midpoint in the base frame with the closing
yaw of sculpt_core.conventions, REP 103 units.

    arm.move(pose, speed, guarded=False) -> ArmState   Cartesian move; ``guarded``: a contact
                                                        on the way stops it (descents)
    arm.set_width(width, speed) -> ArmState            the fingers to a fingertip distance;
                                                        closing is a squeeze
    arm.stop()                                         stop all motion now (any thread)
    arm.state() -> ArmState                            the measured pose and width
    arm.connected, arm.fault                           for diagnostics (fault: latched error)
    arm.recover() -> bool                              operator reset of robot errors (True:
                                                        the robot had some to recover)
    arm.startup_error                                  an error found at start-up, or None

Failures raise BackendError with the reason.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


class BackendError(RuntimeError):
    """An arm command failed; the message says why.

    ``franky_type`` / ``franky_message``: the franky exception behind it (None if none);
    ``width``: the finger width reached (finger failures); ``contact``: a guarded move stopped
    by contact; ``stopped``: a motion cut short by ``stop()``.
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


@dataclass(frozen=True)
class HandPose:
    """Fingertip midpoint (m) and closing-axis yaw (rad) in the base frame."""

    x: float
    y: float
    z: float
    yaw: float

    @classmethod
    def of(cls, values) -> "HandPose":
        x, y, z, yaw = (float(v) for v in values)
        return cls(x, y, z, yaw)

    def as_tuple(self) -> tuple:
        return (self.x, self.y, self.z, self.yaw)


@dataclass(frozen=True)
class ArmState:
    """What the arm measured: the hand pose, the fingertip distance (m) and, from a real arm,
    its joint positions. ``pose`` is None for a backend that reports no state (then neither is
    ``width`` known)."""

    pose: HandPose | None
    width: float | None = None
    joints: tuple | None = None      # the arm's 7 joint positions (rad), where the backend has them


class Arm(Protocol):
    connected: bool
    fault: str | None
    startup_error: str | None

    def move(self, pose: HandPose, speed: float, guarded: bool = False) -> ArmState: ...

    def set_width(self, width: float, speed: float) -> ArmState: ...

    def stop(self) -> None: ...

    def state(self) -> ArmState: ...

    def recover(self) -> bool: ...
