"""cloud_fusion: four D415 PointCloud2 streams -> /sculpt/clay_cloud and /sculpt/capture.

Thin ROS wiring over sculpt_perception (ingest counters, synchroniser, capture policy, fusion).
Built to hold at camera rate (4 x 640x480 at 30 Hz) on two cores by taking only the frames it
fuses: the camera subscriptions (depth 1: the reader keeps each camera's newest frame) belong to
a helper node that no executor spins, and the node takes their newest frames on the publish
timer, every 10 ms while a capture waits, and (to hear a camera go silent) on a liveness timer
of camera_timeout / 4 when neither took lately. A taken frame is checked (frame, size, layout;
no copy) and decoded and cropped only when fused. Frames never taken, taken but unused, or
malformed are counted per camera on /diagnostics (sculpt_perception.ingest).
(Taking every frame in subscription callbacks costs ~0.4 core for the deliveries alone at
4 x 30 Hz; an rclpy coroutine that awaits a future is re-run in a busy loop by the executor.)
"""
from __future__ import annotations

import threading
import time

import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from sculpt_msgs.srv import CaptureCloud

from sculpt_msgs_py.diagnostics import OK, WARN, RateMeter, Status
from sculpt_msgs_py.diagnostics_ros import attach_diagnostics
from sculpt_msgs_py.point_cloud2 import (arrays_to_cloud, check_layout, cloud_size,
                                         decode_points, stamp_to_ns)
from sculpt_msgs_py.runtime import LATCHED, run_node

from .capture import MISSING_CAMERA_POLICIES, PendingCapture, too_few
from .fusion import FusionError, crop_camera, fuse, load_fusion_config
from .ingest import IngestStats, IngestThresholds
from .sync import CloudSynchronizer

# Best effort (realsense-ros publishes either way), only the newest frame kept per camera.
NEWEST_FRAME = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                          reliability=ReliabilityPolicy.BEST_EFFORT)
CAPTURE_POLL_S = 0.01


class CloudFusionNode(Node):
    def __init__(self):
        super().__init__("cloud_fusion")
        p = self.declare_parameter
        cell_config = p("cell_config", "cell.yaml").value
        extrinsics_file = p("extrinsics_file", "").value
        self.slop_s = p("sync_slop", 0.05).value
        self.camera_timeout_s = p("camera_timeout", 1.0).value
        self.missing_camera = p("missing_camera", "fuse_others").value
        self.min_cameras = p("min_cameras", 4).value
        self.publish_rate = p("publish_rate", 10.0).value
        self.capture_timeout_s = p("capture_timeout", 5.0).value
        self.max_capture_timeout_s = p("max_capture_timeout", 30.0).value
        self.max_input_points = p("max_input_points", 2_000_000).value
        self.check_frames = p("check_frames", True).value
        output_topic = p("output_topic", "/sculpt/clay_cloud").value
        capture_service = p("capture_service", "/sculpt/capture").value
        thresholds = IngestThresholds(
            rate_warn_hz=p("diagnostics.rate_warn_hz", 1.0).value,
            rate_error_hz=p("diagnostics.rate_error_hz", 0.2).value,
            age_warn_s=p("diagnostics.age_warn_s", 1.0).value,
            age_error_s=p("diagnostics.age_error_s", 5.0).value,
            min_points_warn=p("diagnostics.min_points_warn", 500).value)
        diagnostics_period = p("diagnostics_period", 1.0).value
        self.failure_window_s = p("diagnostics.failure_window_s", 60.0).value   # WARN this long
        self._validate()
        self.cfg = load_fusion_config(cell_config, extrinsics_file)
        topics = p("camera_topics", [c.topic for c in self.cfg.cameras]).value
        if len(topics) != len(self.cfg.cameras):
            raise ValueError(f"parameter camera_topics has {len(topics)} topics for "
                             f"{len(self.cfg.cameras)} cameras in {cell_config}")
        if not 1 <= self.min_cameras <= len(self.cfg.cameras):
            raise ValueError(f"parameter min_cameras must be in [1, {len(self.cfg.cameras)}], "
                             f"got {self.min_cameras}")
        self.sync = CloudSynchronizer([c.name for c in self.cfg.cameras],
                                      int(self.slop_s * 1e9), int(self.camera_timeout_s * 1e9),
                                      start_ns=self.now_ns())
        self.ingest = IngestStats({c.name: t for c, t in zip(self.cfg.cameras, topics)},
                                  thresholds)
        self.rng = np.random.default_rng(self.cfg.downsample.seed)
        self._fuse_lock = threading.Lock()       # timer and capture threads share the rng
        self._take_lock = threading.Lock()
        self._captures_waiting = 0      # the publish timer leaves the cores to them meanwhile
        self._waiting_lock = threading.Lock()
        self._publish_lock = threading.Lock()
        self._last_key, self._last_newest_ns = None, 0
        self.published = RateMeter()
        self.captures = {"succeeded": 0, "failed": 0}
        self.last_failure, self.last_failure_ns = "", None
        self.pub = self.create_publisher(PointCloud2, output_topic, LATCHED)
        # Never spun: its subscriptions are taken from by take_newest() only. No global
        # arguments (a launch file's `__node:=` must not give it this node's name): topics are
        # resolved by this node, with its namespace and remaps.
        self.cameras_node = Node(f"{self.get_name()}_cameras", context=self.context,
                                 use_global_arguments=False, start_parameter_services=False,
                                 enable_rosout=False)
        topics = [self.resolve_topic_name(t) for t in topics]
        self.camera_subs = [
            (cam, topic, self.cameras_node.create_subscription(
                PointCloud2, topic, lambda msg: None, NEWEST_FRAME))
            for cam, topic in zip(self.cfg.cameras, topics)]
        self._last_take = 0.0           # time.monotonic() of the last take_newest()
        self.create_timer(1.0 / self.publish_rate, self.publish_latest,
                          callback_group=MutuallyExclusiveCallbackGroup())
        self.create_service(CaptureCloud, capture_service, self.capture,
                            callback_group=ReentrantCallbackGroup())
        attach_diagnostics(self, self.statuses, diagnostics_period,
                           callback_group=MutuallyExclusiveCallbackGroup())
        # Liveness: a camera is heard only when taken; take when nothing else did lately.
        self.liveness_period_s = max(self.camera_timeout_s / 4, 0.05)
        self.create_timer(self.liveness_period_s, self._take_if_idle,
                          callback_group=MutuallyExclusiveCallbackGroup())
        self.get_logger().info(
            f"fusing {len(topics)} cameras ({', '.join(topics)}) -> {output_topic}; "
            f"capture on {capture_service}; at least {self.min_cameras} cameras")

    def _validate(self):
        if self.missing_camera not in MISSING_CAMERA_POLICIES:
            raise ValueError(f"parameter missing_camera must be one of {MISSING_CAMERA_POLICIES}"
                             f", got {self.missing_camera!r}")
        for name in ("sync_slop", "camera_timeout", "publish_rate", "capture_timeout",
                     "max_capture_timeout", "max_input_points", "diagnostics_period"):
            if self.get_parameter(name).value <= 0:
                raise ValueError(f"parameter {name} must be > 0")

    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def close(self) -> None:
        self.cameras_node.destroy_node()

    # --- inputs ------------------------------------------------------------------------
    def _take_if_idle(self) -> None:
        if time.monotonic() - self._last_take >= self.liveness_period_s:
            self.take_newest()

    def take_newest(self) -> None:
        """Take each camera's newest frame, if it has a new one, into the synchroniser."""
        with self._take_lock:
            self._last_take = time.monotonic()
            for cam, topic, sub in self.camera_subs:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is not None:
                    self.on_cloud(cam, topic, *taken)

    def on_cloud(self, cam, topic: str, msg: PointCloud2, info) -> None:
        now = self.now_ns()
        self.ingest.taken(cam.name, now, info.get("publication_sequence_number"))
        try:
            if cloud_size(msg) > self.max_input_points:
                raise ValueError(f"{cloud_size(msg)} points declared, more than "
                                 f"max_input_points={self.max_input_points}")
            if self.check_frames and msg.header.frame_id != cam.frame_id:
                raise ValueError(f"frame_id '{msg.header.frame_id}', expected "
                                 f"'{cam.frame_id}' (the calibrated frame of {cam.name})")
            check_layout(msg)
            if not any(f.name == "rgb" for f in msg.fields):
                raise ValueError("no rgb field: the colour step needs it (realsense-ros: "
                                 "enable_color:=true, pointcloud.enable:=true)")
        except ValueError as exc:
            self.ingest.malformed(cam.name, str(exc))
            self.get_logger().warning(f"dropping cloud on {topic}: {exc}",
                                      throttle_duration_sec=5.0)
            return
        stamp = stamp_to_ns(msg.header.stamp)
        if self.sync.add(cam.name, stamp, (msg, stamp), now):
            self.ingest.stored(cam.name, stamp)
        else:
            self.ingest.malformed(cam.name, "stamped before the camera's previous cloud")

    # --- fusion ------------------------------------------------------------------------
    def _fuse_group(self, group) -> PointCloud2:
        parts = []
        for name, (msg, stamp) in group.members.items():
            cam = self.cfg.camera(name)
            xyz, rgb = decode_points(msg)       # layout checked on arrival
            part = crop_camera(xyz, rgb, cam, self.cfg.crop, stamp)
            self.ingest.used(name, stamp, len(part.xyz))
            parts.append(part)
        with self._fuse_lock:
            fused = fuse(parts, self.cfg, self.rng)
        if fused.upsampled:
            self.get_logger().warning(f"only {fused.clay_points} clay points; repeated some "
                                      f"to reach {self.cfg.downsample.points}",
                                      throttle_duration_sec=5.0)
        return arrays_to_cloud(fused.xyz, self.cfg.base_frame, fused.stamp_ns, rgb=fused.rgb)

    def publish_latest(self) -> None:
        if self._captures_waiting:
            return          # a capture is fusing the newest frames; it publishes its cloud
        self.take_newest()
        allow = self.missing_camera == "fuse_others"
        group = self.sync.group(self.now_ns(), allow_missing=allow)
        if group is None:
            dead = self.sync.dead(self.now_ns())
            if dead:
                self.get_logger().warning(
                    f"no cloud for {self.camera_timeout_s} s from: {', '.join(dead)}"
                    + ("" if allow else " (missing_camera=refuse: not publishing)"),
                    throttle_duration_sec=5.0)
            return
        if group.key == self._last_key:
            return
        short = too_few(group, self.min_cameras)
        if short:
            self.get_logger().warning(f"not publishing: {short}", throttle_duration_sec=5.0)
            return
        if group.missing:
            self.get_logger().warning(f"fusing without {', '.join(group.missing)} (no cloud "
                                      f"for {self.camera_timeout_s} s)",
                                      throttle_duration_sec=5.0)
        try:
            self._publish(group, self._fuse_group(group))
        except FusionError as exc:
            self._last_key = group.key
            self.get_logger().warning(f"no clay cloud: {exc}", throttle_duration_sec=5.0)

    def _publish(self, group, cloud: PointCloud2) -> None:
        """Publish a fused group's cloud unless it, or a newer one, was published already
        (the timer and a capture may finish out of order)."""
        with self._publish_lock:
            if self._last_key is not None and (
                    group.key == self._last_key or group.newest_stamp_ns < self._last_newest_ns):
                return
            self._last_key, self._last_newest_ns = group.key, group.newest_stamp_ns
            self.pub.publish(cloud)
        self.published.add(self.now_ns())

    # --- capture service ---------------------------------------------------------------
    def capture(self, request, response):
        not_before = stamp_to_ns(request.not_before)
        timeout = request.timeout if request.timeout > 0 else self.capture_timeout_s
        if not np.isfinite(timeout):
            timeout = self.capture_timeout_s
        timeout = min(timeout, self.max_capture_timeout_s)     # no request waits for ever
        pending = PendingCapture(self.sync, not_before, timeout, self.missing_camera,
                                 self.camera_timeout_s, self.min_cameras)
        with self._waiting_lock:
            self._captures_waiting += 1
        try:
            while True:
                self.take_newest()
                answer = pending.poll(self.now_ns())
                if answer is not None:
                    break
                if not self.context.ok():           # shutting down: answer nothing more
                    return response
                time.sleep(CAPTURE_POLL_S)
            group = answer.group
            if group is not None:
                try:
                    response.cloud = self._fuse_group(group)
                    self._publish(group, response.cloud)     # the topic shows what was captured
                except FusionError as exc:
                    group, answer.reason = None, str(exc)
        finally:
            with self._waiting_lock:
                self._captures_waiting -= 1
        if group is None:
            response.success, response.message = False, answer.reason
            self.captures["failed"] += 1
            self.last_failure, self.last_failure_ns = answer.reason, self.now_ns()
            self.get_logger().warning(f"capture failed: {response.message}")
            return response
        self.captures["succeeded"] += 1
        response.success = True
        response.message = "fused " + ", ".join(sorted(group.members)) + (
            f" (missing: {', '.join(group.missing)})" if group.missing else "")
        return response

    # --- diagnostics -------------------------------------------------------------------
    def statuses(self) -> list[Status]:
        now = self.now_ns()
        out = self.ingest.statuses(self.get_name(), now)
        recent = self.last_failure_ns is not None and \
            now - self.last_failure_ns < self.failure_window_s * 1e9
        out.append(Status(f"{self.get_name()}: fusion", WARN if recent else OK,
                          f"publishing {self.published.rate(now):.1f} Hz" + (
                              f"; capture failed {(now - self.last_failure_ns) / 1e9:.0f} s ago:"
                              f" {self.last_failure}" if recent else ""), {
                              "published_hz": self.published.rate(now),
                              "captures_succeeded": self.captures["succeeded"],
                              "captures_failed": self.captures["failed"],
                              "min_cameras": self.min_cameras,
                              "missing_camera": self.missing_camera,
                              "last_failure": self.last_failure}))
        return out


def main(argv=None):
    raise SystemExit(run_node(CloudFusionNode, argv))


if __name__ == "__main__":
    main()
