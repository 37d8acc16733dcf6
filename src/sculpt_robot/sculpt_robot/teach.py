"""Kinesthetic teaching, without ROS: demonstrations recorded the way the paper's were.

The operator guides the arm and squeezes; this module only *observes* the arm (hand pose and
finger width, sampled by the caller) and records one rosbag2 episode per demonstration with
sculpt_robot.recorder, in the loop's format (states, executed grasps, goal):

    session = TeachSession(recorder, capture, TeachSettings(...))
    session.start("x", now_ns)                 # cloud before the first grasp; episode opened
    session.observe(ArmSample(t_ns, pose, width))   # every sample of the arm (~20 Hz)
        -> RecordedGrasp when a grasp and the cloud after it were recorded, else None
    session.mark(now_ns)                       # operator: "this squeeze is the grasp"
    session.end(goal_msg or None, now_ns)      # goal = named cloud, or the final state

Per grasp: the grasp is the measured hand pose at the *tightest* squeeze since the previous
grasp (fingertip midpoint, closing yaw by sculpt_core.conventions, final width). It is
taken when the fingers, having closed below ``close_threshold``, open again by
``release_margin`` (the threshold trigger), or when the operator marks it (squeezes that stay
wider than the threshold). A squeeze is a closing by ``release_margin`` or more from the widest
the fingers were since the last grasp (TightestSqueeze), so one squeeze is one grasp whatever
the operator does between squeezes (lifting before opening, opening part-way, pausing). The cloud after it is captured once the fingers are open and the
hand is clear of the clay (z >= ``clear_z``), from camera clouds stamped after the release,
so neither the fingers nor the old clay are in it.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from sculpt_core.conventions import wrap_yaw
from sculpt_core.diagnostics import OK, WARN, Status
from sculpt_msgs_py.grasp import vector_to_grasp


class TeachError(RuntimeError):
    """A teach request that cannot be done now; the message says why."""


@dataclass(frozen=True)
class ArmSample:
    stamp_ns: int
    pose: tuple           # fingertip midpoint x, y, z (m) and closing yaw (rad)
    width: float          # fingertip distance (m)


@dataclass
class TeachSettings:
    close_threshold: float = 0.05    # m: fingers closing below this start a squeeze
    release_margin: float = 0.005    # m: opening this much past the tightest ends it
    clear_z: float = -math.inf       # m: the cloud after waits until the hand is this high

    def __post_init__(self):
        if not (self.close_threshold > 0 and self.release_margin > 0):
            raise ValueError("close_threshold and release_margin must be > 0")


@dataclass
class RecordedGrasp:
    index: int                 # 1-based within the demonstration
    grasp: np.ndarray          # [x, y, z, yaw, width]
    trigger: str               # "threshold" | "mark"
    released_ns: int           # when the fingers were seen opening after the squeeze
    captured_ns: int           # when the cloud after it came back
    recorded_ns: int           # when the grasp and the cloud after it were written

    def timing(self) -> str:
        """How long recording took after the release, and of that the capture and writing."""
        return (f"recorded {(self.recorded_ns - self.released_ns) / 1e6:.0f} ms after the "
                f"release (capture {(self.captured_ns - self.released_ns) / 1e6:.0f} ms, "
                f"writing {(self.recorded_ns - self.captured_ns) / 1e6:.0f} ms)")


class TightestSqueeze:
    """The narrowest arm sample of the squeeze in progress, and whether a threshold squeeze has
    ended.

    A squeeze is a closing: the fingers narrow by at least ``release_margin`` from the widest
    they were since the last grasp (or since reset). Fingers that only open after a grasp
    (lifted still below ``close_threshold``, then opened at the top; opened part-way and
    paused) never make a second grasp, whatever the threshold; a squeeze at the same place
    again, after an opening, is one."""

    def __init__(self, settings: TeachSettings):
        self.settings = settings
        self.reset()

    def reset(self) -> None:
        self.tightest: ArmSample | None = None   # narrowest since the fingers were widest
        self.widest = -math.inf                  # widest opening since the last grasp
        self.below_threshold = False

    def update(self, sample: ArmSample) -> bool:
        """Feed one sample; True when a threshold squeeze has just been released."""
        if not self.closed() and sample.width > self.widest:
            self.widest, self.tightest = sample.width, sample     # opening: a squeeze is after
        elif sample.width < self.tightest.width:
            self.tightest = sample          # first sample at a new minimum: where it closed
        if sample.width < self.settings.close_threshold and self.closed():
            self.below_threshold = True
        return self.below_threshold and self.released(sample)

    def closed(self) -> bool:
        return self.tightest is not None and \
            self.widest - self.tightest.width >= self.settings.release_margin

    def released(self, sample: ArmSample) -> bool:
        return self.tightest is not None and \
            sample.width >= self.tightest.width + self.settings.release_margin

    def squeezed(self) -> bool:
        """Something was squeezed: the fingers closed by at least release_margin."""
        return self.below_threshold or self.closed()

    def grasp(self) -> np.ndarray:
        x, y, z, yaw = (float(v) for v in self.tightest.pose)
        return np.array([x, y, z, wrap_yaw(yaw), float(self.tightest.width)])


@dataclass
class _Pending:
    grasp: np.ndarray
    trigger: str
    released_ns: int | None = None
    clear_ns: int | None = None        # the first sample with the hand clear of the clay


@dataclass
class TeachSession:
    """One demonstration at a time. ``capture(not_before_ns) -> (camera_msgs, fused_msg)``
    blocks until a fused cloud from camera clouds stamped after not_before_ns is there
    (raising on failure); ``recorder`` is a sculpt_robot.recorder.EpisodeRecorder."""

    recorder: object
    capture: Callable[[int], tuple]
    settings: TeachSettings = field(default_factory=TeachSettings)
    clock: Callable[[], int] = time.time_ns     # the clock of the camera stamps (ns)

    def __post_init__(self):
        self.squeeze = TightestSqueeze(self.settings)
        self.pending: _Pending | None = None
        self.last_state = None           # fused cloud of the latest state
        self.grasps: list[np.ndarray] = []
        self.active = False
        self.path = None

    @property
    def phase(self) -> str:
        if not self.active:
            return "idle"
        if self.pending is not None:
            return "recording"           # grasp taken, waiting to capture the cloud after
        return "squeezing" if self.squeeze.below_threshold else "guiding"

    def start(self, name: str, now_ns: int):
        if self.active:
            raise TeachError(f"a demonstration is running ({len(self.grasps)} grasps); "
                             "end it first")
        cameras, fused = self.capture(now_ns)    # before the episode exists: a failed capture
        self.path = self.recorder.start(name, None, now_ns)     # leaves no empty bag behind
        self.recorder.state(cameras, fused, now_ns)
        self.last_state, self.grasps, self.active, self.pending = fused, [], True, None
        self.squeeze.reset()
        return self.path

    def observe(self, sample: ArmSample) -> RecordedGrasp | None:
        if not self.active:
            return None
        if self.pending is None:
            if self.squeeze.update(sample):
                self.pending = _Pending(self.squeeze.grasp(), "threshold", sample.stamp_ns)
            return None
        if self.pending.released_ns is None:
            if not self.squeeze.released(sample):
                return None
            self.pending.released_ns = sample.stamp_ns
        if sample.pose[2] < self.settings.clear_z:
            return None                  # the hand is still over the clay
        if self.pending.clear_ns is None:
            self.pending.clear_ns = sample.stamp_ns
        return self._record()

    def mark(self, now_ns: int) -> np.ndarray:
        """The operator names the tightest squeeze since the last grasp as the grasp."""
        if not self.active:
            raise TeachError("no demonstration running (call start first)")
        if self.pending is not None:
            raise TeachError("the last grasp is still being recorded (open the fingers and "
                             "move the hand clear of the clay)")
        if not self.squeeze.squeezed():
            raise TeachError("no squeeze seen since the last grasp")
        self.pending = _Pending(self.squeeze.grasp(), "mark")
        return self.pending.grasp

    def _record(self) -> RecordedGrasp:
        pending = self.pending
        # Camera clouds stamped once the hand was clear: the clay as the squeeze left it,
        # neither the old clay nor the fingers still in it.
        cameras, fused = self.capture(pending.clear_ns)
        index = len(self.grasps) + 1
        captured_ns = max(self.clock(), pending.clear_ns + 1)
        self.recorder.grasp(vector_to_grasp(pending.grasp), pending.released_ns)
        self.recorder.state(cameras, fused, captured_ns)
        self.grasps.append(pending.grasp)
        self.last_state, self.pending = fused, None
        self.squeeze.reset()
        return RecordedGrasp(index, pending.grasp, pending.trigger, pending.released_ns,
                             captured_ns, self.clock())

    def statuses(self, node: str, shape: str, last_latency_ms: float,
                 last_error: str) -> list[Status]:
        """``<node>: demonstration`` on /diagnostics: phase, shape, grasps, episode, the last
        recording latency; WARN while the last capture after a grasp failed."""
        values = {"phase": self.phase, "shape": shape, "grasps": len(self.grasps),
                  "episode": str(self.path or ""), "last_latency_ms": last_latency_ms,
                  "last_error": last_error}
        return [Status(f"{node}: demonstration", WARN if last_error else OK,
                       f"{self.phase}, {len(self.grasps)} grasps", values)]

    def end(self, goal_msg, now_ns: int):
        """Close the demonstration with goal_msg, or with its final state when None."""
        if not self.active:
            raise TeachError("no demonstration running")
        if self.pending is not None:
            raise TeachError("the last grasp is still being recorded (open the fingers and "
                             "move the hand clear of the clay)")
        if self.squeeze.below_threshold:
            raise TeachError("a squeeze is in progress (open the fingers to record it first)")
        if not self.grasps:
            raise TeachError("no grasp recorded yet: a demonstration needs at least one")
        self.recorder.goal(goal_msg if goal_msg is not None else self.last_state, now_ns)
        self.recorder.close()
        self.active = False
        return self.path
