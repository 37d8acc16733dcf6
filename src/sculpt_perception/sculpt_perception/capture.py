"""When a capture may be answered: the deadline, missing-camera policy and camera minimum of
CaptureCloud, over a CloudSynchronizer (no ROS; the cloud_fusion node only wires the service to
it).

A capture wants one cloud of every camera stamped after ``not_before``. It waits until such a
group exists, at most ``timeout`` seconds. A camera silent for the synchroniser's ``max_age``
is dead: with ``missing_camera = "refuse"`` a dead camera fails the capture at once (not at
the deadline); with ``"fuse_others"`` the group leaves dead cameras out, and at the deadline
whichever cameras have a cloud after ``not_before`` are fused. Either way a group of fewer than
``min_cameras`` cameras is never answered: the capture waits on for the others and fails at the
deadline with the reason (the policy must never silently get a cloud of one or two cameras).

``PendingCapture`` is the non-blocking form: cloud_fusion polls it in its capture callback
between takes of the cameras' newest frames; ``wait_for_group`` blocks on it, waking when the
synchroniser gets a cloud.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

from .sync import CloudSynchronizer, Group

MISSING_CAMERA_POLICIES = ("fuse_others", "refuse")


@dataclass
class CaptureWait:
    group: Group | None       # the cameras to fuse, or None
    reason: str = ""          # why there is no group


def too_few(group: Group, min_cameras: int) -> str:
    """'' if the group has at least min_cameras members, else the reason it fails."""
    if len(group.members) >= min_cameras:
        return ""
    return (f"only {len(group.members)} of {len(group.members) + len(group.missing)} cameras "
            f"({', '.join(sorted(group.members)) or 'none'}; missing: "
            f"{', '.join(group.missing)}), fewer than min_cameras={min_cameras}")


class PendingCapture:
    """One capture request in progress; ``poll()`` answers it once it can be answered."""

    def __init__(self, sync: CloudSynchronizer, not_before_ns: int, timeout_s: float,
                 missing_camera: str, camera_timeout_s: float, min_cameras: int = 1,
                 monotonic: Callable[[], float] = time.monotonic):
        if missing_camera not in MISSING_CAMERA_POLICIES:
            raise ValueError(f"missing_camera must be one of {MISSING_CAMERA_POLICIES}, "
                             f"got {missing_camera!r}")
        self.sync, self.not_before_ns, self.timeout_s = sync, not_before_ns, timeout_s
        self.allow_missing = missing_camera == "fuse_others"
        self.camera_timeout_s, self.min_cameras = camera_timeout_s, int(min_cameras)
        self.monotonic = monotonic
        self.deadline = monotonic() + timeout_s

    def _answer(self, group: Group) -> CaptureWait:
        short = too_few(group, self.min_cameras)
        return CaptureWait(None, short) if short else CaptureWait(group)

    def poll(self, now_ns: int) -> CaptureWait | None:
        """The answer, or None while the capture should go on waiting."""
        sync = self.sync
        group = sync.group(now_ns, self.not_before_ns, allow_missing=self.allow_missing)
        # A group short of min_cameras waits on: a camera counted dead may only be late (just
        # started, or a restarting driver); at the deadline it fails with the reason.
        if group is not None and not too_few(group, self.min_cameras):
            return CaptureWait(group)
        dead = sync.dead(now_ns)
        if dead and not self.allow_missing:
            return CaptureWait(None, f"refused: no cloud for {self.camera_timeout_s} s from "
                                     f"{', '.join(dead)} (missing_camera=refuse)")
        if self.monotonic() < self.deadline:
            return None
        if self.allow_missing:
            group = sync.group(now_ns, self.not_before_ns, allow_missing=True,
                               wait_for_live=False)
            if group is not None:
                return self._answer(group)
        return CaptureWait(None, f"no camera clouds stamped after {self.not_before_ns / 1e9:.3f}"
                                 f" s within {self.timeout_s:.2f} s"
                                 + (f" (silent: {', '.join(dead)})" if dead else ""))


def wait_for_group(sync: CloudSynchronizer, not_before_ns: int, timeout_s: float,
                   missing_camera: str, now_ns: Callable[[], int],
                   camera_timeout_s: float, poll_s: float = 0.1,
                   min_cameras: int = 1) -> CaptureWait:
    """Block until the capture can be answered (see PendingCapture)."""
    pending = PendingCapture(sync, not_before_ns, timeout_s, missing_camera, camera_timeout_s,
                             min_cameras)
    while True:
        answer = pending.poll(now_ns())
        if answer is not None:
            return answer
        sync.wait(max(0.0, min(pending.deadline - time.monotonic(), poll_s)))
