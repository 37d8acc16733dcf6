"""What cloud_fusion does, without rclpy: camera frames checked and kept (the newest of each
camera, sculpt_perception.sync), the latest group fused for the clay-cloud topic, captures
answered (sculpt_perception.capture), every frame counted for /diagnostics
(sculpt_perception.ingest). The node only hands frames in and publishes what comes out.

A frame is checked when it is handed in (frame id, declared size, layout, rgb: no copy of the
points) and decoded and cropped only when fused. A group is fused once: the publish timer
skips a group already published, and skips altogether while a capture is fusing the newest
frames (a capture publishes its own cloud, so the topic shows what was captured).
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from sculpt_core.diagnostics import OK, WARN, RateMeter, Status
from sculpt_core.schema import StrList, Text, setting
from sculpt_msgs_py.point_cloud2 import (arrays_to_cloud, check_layout, cloud_size,
                                         decode_points, stamp_to_ns)

from .capture import MISSING_CAMERA_POLICIES, PendingCapture, too_few
from .fusion import FusionConfig, FusionError, crop_camera, fuse
from .ingest import IngestStats, IngestThresholds
from .sync import CloudSynchronizer

CAPTURE_POLL_S = 0.01


@dataclass(frozen=True)
class FusionDiagnostics:
    rate_warn_hz: float = setting(1.0, minimum=0.0, unit="Hz", description=(
        "a camera's arrival rate below this: WARN (the real cell: ~2/3 of the camera fps)"))
    rate_error_hz: float = setting(0.2, minimum=0.0, unit="Hz", description="below this: ERROR")
    age_warn_s: float = setting(1.0, above=0.0, unit="s", description="the camera's last cloud "
                                "older than this: WARN")
    age_error_s: float = setting(5.0, above=0.0, unit="s", description="older: ERROR")
    min_points_warn: int = setting(500, minimum=0, description=(
        "fewer points left after the crop: WARN (camera moved, or clay gone)"))
    failure_window_s: float = setting(60.0, above=0.0, unit="s", description=(
        "the fusion status is WARN this long after a failed capture"))

    def thresholds(self) -> IngestThresholds:
        return IngestThresholds(self.rate_warn_hz, self.rate_error_hz, self.age_warn_s,
                                self.age_error_s, self.min_points_warn)


@dataclass(frozen=True)
class FusionParameters:
    """cloud_fusion's parameters (config/cloud_fusion.yaml documents them)."""

    cell_config: str = setting("cell.yaml", description="cameras, extrinsics and fusion "
                               "settings")
    extrinsics_file: Text = setting("", description="refined extrinsics from sculpt-calibrate "
                                    "('' = the cell's)")
    camera_topics: StrList = setting(default_factory=list, description=(
        "one per camera of the cell, in its order ([] = the cell's, realsense-ros naming)"))
    sync_slop: float = setting(0.05, above=0.0, unit="s", description=(
        "camera stamps within this of the newest make a group"))
    camera_timeout: float = setting(1.0, above=0.0, unit="s", description=(
        "a camera silent this long counts as dead"))
    missing_camera: str = setting("fuse_others", choices=MISSING_CAMERA_POLICIES, description=(
        "a dead camera: fuse the others (and warn), or refuse"))
    min_cameras: int = setting(4, minimum=1, description=(
        "a capture or published cloud from fewer cameras fails with the reason"))
    publish_rate: float = setting(10.0, above=0.0, unit="Hz", description=(
        "at most, on output_topic (fused only when a camera has a new frame)"))
    capture_timeout: float = setting(5.0, above=0.0, unit="s", description=(
        "when a CaptureCloud request gives timeout <= 0"))
    max_capture_timeout: float = setting(30.0, above=0.0, unit="s", description=(
        "longer request timeouts are cut to this"))
    max_input_points: int = setting(2_000_000, minimum=1, description=(
        "larger declared clouds are dropped with a warning"))
    check_frames: bool = setting(True, description="drop clouds whose frame_id is not the "
                                 "calibrated one")
    output_topic: str = setting("/sculpt/clay_cloud", description="the fused clay cloud")
    capture_service: str = setting("/sculpt/capture", description="CaptureCloud")
    diagnostics_period: float = setting(1.0, above=0.0, unit="s",
                                        description="between /diagnostics messages")
    diagnostics: FusionDiagnostics = setting(default_factory=FusionDiagnostics,
                                             description="thresholds of the statuses")


class CloudFusion:
    def __init__(self, cfg: FusionConfig, params: FusionParameters, topics: list[str],
                 now_ns: Callable[[], int], warn: Callable[[str, str], None] | None = None):
        """``warn(kind, message)``: a warning of its kind (the node throttles each kind)."""
        if len(topics) != len(cfg.cameras):
            raise ValueError(f"parameter camera_topics has {len(topics)} topics for "
                             f"{len(cfg.cameras)} cameras in {params.cell_config}")
        if params.min_cameras > len(cfg.cameras):
            raise ValueError(f"parameter min_cameras must be in [1, {len(cfg.cameras)}], got "
                             f"{params.min_cameras}")
        self.cfg, self.params, self.now_ns = cfg, params, now_ns
        self.warn = warn or (lambda kind, message: print(message))
        self.topics = dict(zip((c.name for c in cfg.cameras), topics))
        self.sync = CloudSynchronizer(list(self.topics), int(params.sync_slop * 1e9),
                                      int(params.camera_timeout * 1e9), start_ns=now_ns())
        self.ingest = IngestStats(self.topics, params.diagnostics.thresholds())
        self.rng = np.random.default_rng(cfg.downsample.seed)
        self._fuse_lock = threading.Lock()        # the timer and captures share the rng
        self._publish_lock = threading.Lock()
        self._captures_waiting = 0                # the publish timer leaves them the cores
        self._waiting_lock = threading.Lock()
        self._last_key, self._last_newest_ns = None, 0
        self.published = RateMeter()
        self.captures = {"succeeded": 0, "failed": 0}
        self.last_failure, self.last_failure_ns = "", None

    def use_extrinsics(self, extrinsics: dict) -> None:
        """New base <- optical transforms ({camera: 4x4}, a recalibration) for the next fusions;
        an unknown camera is a ValueError and changes nothing."""
        names = {c.name for c in self.cfg.cameras}
        unknown = sorted(set(extrinsics) - names)
        if unknown:
            raise ValueError(f"extrinsics for unknown camera(s) {unknown} (cameras: "
                             f"{sorted(names)})")
        self.cfg = replace(self.cfg, cameras=tuple(
            replace(c, base_from_camera=np.asarray(extrinsics[c.name], np.float64))
            if c.name in extrinsics else c for c in self.cfg.cameras))

    @property
    def capturing(self) -> bool:
        """A capture is waiting for (or fusing) frames."""
        return self._captures_waiting > 0

    # --- frames in -----------------------------------------------------------------------
    def frame(self, camera: str, msg, sequence: int | None = None) -> None:
        """A camera's frame: counted, checked, and kept as its newest (or dropped with a
        throttled warning naming the topic and the reason)."""
        now = self.now_ns()
        self.ingest.taken(camera, now, sequence)
        cam = self.cfg.camera(camera)
        try:
            if cloud_size(msg) > self.params.max_input_points:
                raise ValueError(f"{cloud_size(msg)} points declared, more than "
                                 f"max_input_points={self.params.max_input_points}")
            if self.params.check_frames and msg.header.frame_id != cam.frame_id:
                raise ValueError(f"frame_id '{msg.header.frame_id}', expected "
                                 f"'{cam.frame_id}' (the calibrated frame of {cam.name})")
            check_layout(msg)
            if not any(f.name == "rgb" for f in msg.fields):
                raise ValueError("no rgb field: the colour step needs it (realsense-ros: "
                                 "enable_color:=true, pointcloud.enable:=true)")
        except ValueError as exc:
            self.ingest.malformed(camera, str(exc))
            self.warn("malformed", f"dropping cloud on {self.topics[camera]}: {exc}")
            return
        stamp = stamp_to_ns(msg.header.stamp)
        if self.sync.add(camera, stamp, (msg, stamp), now):
            self.ingest.stored(camera, stamp)
        else:
            self.ingest.malformed(camera, "stamped before the camera's previous cloud")

    # --- fusion --------------------------------------------------------------------------
    def _fuse(self, group):
        parts = []
        for name, (msg, stamp) in group.members.items():
            xyz, rgb = decode_points(msg)       # layout checked on arrival
            part = crop_camera(xyz, rgb, self.cfg.camera(name), self.cfg.crop, stamp)
            self.ingest.used(name, stamp, len(part.xyz))
            parts.append(part)
        with self._fuse_lock:
            fused = fuse(parts, self.cfg, self.rng)
        if fused.upsampled:
            self.warn("upsampled", f"only {fused.clay_points} clay points; repeated some to reach "
                      f"{self.cfg.downsample.points}")
        return arrays_to_cloud(fused.xyz, self.cfg.base_frame, fused.stamp_ns, rgb=fused.rgb)

    def _claim(self, group) -> bool:
        """True for a group not published yet and not older than the last one published (the
        timer and a capture may finish out of order)."""
        with self._publish_lock:
            if self._last_key is not None and (
                    group.key == self._last_key or group.newest_stamp_ns < self._last_newest_ns):
                return False
            self._last_key, self._last_newest_ns = group.key, group.newest_stamp_ns
            return True

    def latest_cloud(self):
        """The fused cloud of the newest group, when it is new and may be published; else
        None (warnings say why, throttled)."""
        if self.capturing:
            return None
        p = self.params
        allow = p.missing_camera == "fuse_others"
        group = self.sync.group(self.now_ns(), allow_missing=allow)
        if group is None:
            dead = self.sync.dead(self.now_ns())
            if dead:
                self.warn("dead", f"no cloud for {p.camera_timeout} s from: {', '.join(dead)}"
                          + ("" if allow else " (missing_camera=refuse: not publishing)"))
            return None
        if group.key == self._last_key:
            return None
        short = too_few(group, p.min_cameras)
        if short:
            self.warn("too_few", f"not publishing: {short}")
            return None
        if group.missing:
            self.warn("missing", f"fusing without {', '.join(group.missing)} (no cloud for "
                      f"{p.camera_timeout} s)")
        try:
            cloud = self._fuse(group)
        except FusionError as exc:
            self._last_key = group.key
            self.warn("no_clay", f"no clay cloud: {exc}")
            return None
        if not self._claim(group):
            return None
        self.published.add(self.now_ns())
        return cloud

    # --- captures ------------------------------------------------------------------------
    def capture(self, not_before_ns: int, timeout: float, take: Callable[[], None],
                running: Callable[[], bool], publish: Callable) -> tuple[bool, str, object]:
        """(success, message, cloud) of a CaptureCloud request; ``take()`` hands in the
        cameras' newest frames, ``running()`` is False once the node shuts down, and the
        captured cloud goes to ``publish`` too."""
        p = self.params
        if timeout <= 0 or not np.isfinite(timeout):
            timeout = p.capture_timeout
        timeout = min(timeout, p.max_capture_timeout)      # no request waits for ever
        pending = PendingCapture(self.sync, not_before_ns, timeout, p.missing_camera,
                                 p.camera_timeout, p.min_cameras)
        with self._waiting_lock:
            self._captures_waiting += 1
        cloud = None
        try:
            while True:
                take()
                answer = pending.poll(self.now_ns())
                if answer is not None:
                    break
                if not running():
                    return False, "shutting down", None
                time.sleep(CAPTURE_POLL_S)
            group = answer.group
            if group is not None:
                try:
                    cloud = self._fuse(group)
                    if self._claim(group):
                        self.published.add(self.now_ns())
                        publish(cloud)
                except FusionError as exc:
                    group, answer.reason = None, str(exc)
        finally:
            with self._waiting_lock:
                self._captures_waiting -= 1
        if group is None:
            self.captures["failed"] += 1
            self.last_failure, self.last_failure_ns = answer.reason, self.now_ns()
            return False, answer.reason, None
        self.captures["succeeded"] += 1
        return True, "fused " + ", ".join(sorted(group.members)) + (
            f" (missing: {', '.join(group.missing)})" if group.missing else ""), cloud

    # --- diagnostics ---------------------------------------------------------------------
    def statuses(self, node: str) -> list[Status]:
        now = self.now_ns()
        out = self.ingest.statuses(node, now)
        window = self.params.diagnostics.failure_window_s
        recent = self.last_failure_ns is not None and now - self.last_failure_ns < window * 1e9
        out.append(Status(f"{node}: fusion", WARN if recent else OK,
                          f"publishing {self.published.rate(now):.1f} Hz" + (
                              f"; capture failed {(now - self.last_failure_ns) / 1e9:.0f} s ago:"
                              f" {self.last_failure}" if recent else ""), {
                              "published_hz": self.published.rate(now),
                              "captures_succeeded": self.captures["succeeded"],
                              "captures_failed": self.captures["failed"],
                              "min_cameras": self.params.min_cameras,
                              "missing_camera": self.params.missing_camera,
                              "last_failure": self.last_failure}))
        return out
