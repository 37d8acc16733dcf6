"""When a capture may be answered: the deadline and missing-camera policy of CaptureCloud,
over a CloudSynchronizer (no ROS; the cloud_fusion node only wires the service to it).

A capture wants one cloud of every camera stamped after ``not_before``. It waits until such a
group exists, at most ``timeout`` seconds. A camera silent for the synchroniser's ``max_age``
is dead: with ``missing_camera = "refuse"`` a dead camera fails the capture at once (not at
the deadline); with ``"fuse_others"`` the group leaves dead cameras out, and at the deadline
whichever cameras have a cloud after ``not_before`` are fused.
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


def wait_for_group(sync: CloudSynchronizer, not_before_ns: int, timeout_s: float,
                   missing_camera: str, now_ns: Callable[[], int],
                   camera_timeout_s: float, poll_s: float = 0.1) -> CaptureWait:
    if missing_camera not in MISSING_CAMERA_POLICIES:
        raise ValueError(f"missing_camera must be one of {MISSING_CAMERA_POLICIES}, "
                         f"got {missing_camera!r}")
    allow = missing_camera == "fuse_others"
    deadline = time.monotonic() + timeout_s
    dead: list[str] = []
    while True:
        group = sync.group(now_ns(), not_before_ns, allow_missing=allow)
        remaining = deadline - time.monotonic()
        if group is not None or remaining <= 0:
            break
        dead = sync.dead(now_ns())
        if dead and not allow:
            break           # refuse: a silent camera fails the capture now, not at timeout
        sync.wait(min(remaining, poll_s))
    if group is None and allow:
        group = sync.group(now_ns(), not_before_ns, allow_missing=True, wait_for_live=False)
    if group is not None:
        return CaptureWait(group)
    dead = dead or sync.dead(now_ns())
    if dead and not allow:
        return CaptureWait(None, f"refused: no cloud for {camera_timeout_s} s from "
                                 f"{', '.join(dead)} (missing_camera=refuse)")
    return CaptureWait(None, f"no camera clouds stamped after {not_before_ns / 1e9:.3f} s "
                             f"within {timeout_s:.2f} s"
                             + (f" (silent: {', '.join(dead)})" if dead else ""))
