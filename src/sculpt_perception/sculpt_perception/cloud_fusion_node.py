"""cloud_fusion: four D415 PointCloud2 streams -> /sculpt/clay_cloud and /sculpt/capture.

Thin ROS wiring over sculpt_perception.fusion (decode + crop per message as it arrives, fusion
of a synchronised group on a timer, and on demand for CaptureCloud).
"""
from __future__ import annotations

import threading

import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2
from sculpt_msgs.srv import CaptureCloud

from sculpt_msgs_py.point_cloud2 import (arrays_to_cloud, cloud_size, decode_points,
                                         stamp_to_ns)
from sculpt_msgs_py.runtime import LATCHED, run_node

from .capture import MISSING_CAMERA_POLICIES, wait_for_group
from .fusion import FusionError, crop_camera, fuse, load_fusion_config
from .sync import CloudSynchronizer


class CloudFusionNode(Node):
    def __init__(self):
        super().__init__("cloud_fusion")
        p = self.declare_parameter
        cell_config = p("cell_config", "cell.yaml").value
        extrinsics_file = p("extrinsics_file", "").value
        self.slop_s = p("sync_slop", 0.05).value
        self.camera_timeout_s = p("camera_timeout", 1.0).value
        self.missing_camera = p("missing_camera", "fuse_others").value
        self.publish_rate = p("publish_rate", 5.0).value
        self.capture_timeout_s = p("capture_timeout", 5.0).value
        self.max_capture_timeout_s = p("max_capture_timeout", 30.0).value
        self.max_input_points = p("max_input_points", 2_000_000).value
        self.check_frames = p("check_frames", True).value
        output_topic = p("output_topic", "/sculpt/clay_cloud").value
        capture_service = p("capture_service", "/sculpt/capture").value
        self._validate()
        self.cfg = load_fusion_config(cell_config, extrinsics_file)
        topics = p("camera_topics", [c.topic for c in self.cfg.cameras]).value
        if len(topics) != len(self.cfg.cameras):
            raise ValueError(f"parameter camera_topics has {len(topics)} topics for "
                             f"{len(self.cfg.cameras)} cameras in {cell_config}")
        self.sync = CloudSynchronizer([c.name for c in self.cfg.cameras],
                                      int(self.slop_s * 1e9), int(self.camera_timeout_s * 1e9),
                                      start_ns=self.now_ns())
        self.rng = np.random.default_rng(self.cfg.downsample.seed)
        self._fuse_lock = threading.Lock()
        self._last_key = None
        self.pub = self.create_publisher(PointCloud2, output_topic, LATCHED)
        # One callback group per camera: a shared group lets the first topic starve the others
        # in rclpy's MultiThreadedExecutor (measured: 40/13/9/4 clouds received in 6 s).
        for cam, topic in zip(self.cfg.cameras, topics):
            self.create_subscription(PointCloud2, topic,
                                     lambda msg, cam=cam, topic=topic: self.on_cloud(cam, topic,
                                                                                     msg),
                                     qos_profile_sensor_data,
                                     callback_group=MutuallyExclusiveCallbackGroup())
        self.create_timer(1.0 / self.publish_rate, self.publish_latest,
                          callback_group=MutuallyExclusiveCallbackGroup())
        self.create_service(CaptureCloud, capture_service, self.capture,
                            callback_group=ReentrantCallbackGroup())
        self.get_logger().info(
            f"fusing {len(topics)} cameras ({', '.join(topics)}) -> {output_topic}; "
            f"capture on {capture_service}")

    def _validate(self):
        if self.missing_camera not in MISSING_CAMERA_POLICIES:
            raise ValueError(f"parameter missing_camera must be one of {MISSING_CAMERA_POLICIES}"
                             f", got {self.missing_camera!r}")
        for name in ("sync_slop", "camera_timeout", "publish_rate", "capture_timeout",
                     "max_capture_timeout", "max_input_points"):
            if self.get_parameter(name).value <= 0:
                raise ValueError(f"parameter {name} must be > 0")

    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    # --- inputs ------------------------------------------------------------------------
    def on_cloud(self, cam, topic: str, msg: PointCloud2) -> None:
        try:
            if cloud_size(msg) > self.max_input_points:
                raise ValueError(f"{cloud_size(msg)} points declared, more than "
                                 f"max_input_points={self.max_input_points}")
            if self.check_frames and msg.header.frame_id != cam.frame_id:
                raise ValueError(f"frame_id '{msg.header.frame_id}', expected "
                                 f"'{cam.frame_id}' (the calibrated frame of {cam.name})")
            xyz, rgb = decode_points(msg)
            points = crop_camera(xyz, rgb, cam, self.cfg.crop, stamp_to_ns(msg.header.stamp))
        except ValueError as exc:
            self.get_logger().warning(f"dropping cloud on {topic}: {exc}",
                                      throttle_duration_sec=5.0)
            return
        self.sync.add(cam.name, points.stamp_ns, points, self.now_ns())

    # --- outputs -----------------------------------------------------------------------
    def _fuse_group(self, group):
        with self._fuse_lock:       # timer and service threads share the rng
            fused = fuse(list(group.members.values()), self.cfg, self.rng)
        if fused.upsampled:
            self.get_logger().warning(f"only {fused.clay_points} clay points; repeated some "
                                      f"to reach {self.cfg.downsample.points}",
                                      throttle_duration_sec=5.0)
        return arrays_to_cloud(fused.xyz, self.cfg.base_frame, fused.stamp_ns, rgb=fused.rgb)

    def publish_latest(self) -> None:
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
        self._last_key = group.key
        if group.missing:
            self.get_logger().warning(f"fusing without {', '.join(group.missing)} (no cloud "
                                      f"for {self.camera_timeout_s} s)",
                                      throttle_duration_sec=5.0)
        try:
            self.pub.publish(self._fuse_group(group))
        except FusionError as exc:
            self.get_logger().warning(f"no clay cloud: {exc}", throttle_duration_sec=5.0)

    def capture(self, request, response):
        not_before = stamp_to_ns(request.not_before)
        timeout = request.timeout if request.timeout > 0 else self.capture_timeout_s
        if not np.isfinite(timeout):
            timeout = self.capture_timeout_s
        timeout = min(timeout, self.max_capture_timeout_s)     # no request holds a thread long
        wait = wait_for_group(self.sync, not_before, timeout, self.missing_camera, self.now_ns,
                              self.camera_timeout_s)
        group = wait.group
        if group is None:
            response.success, response.message = False, wait.reason
            self.get_logger().warning(f"capture failed: {response.message}")
            return response
        try:
            response.cloud = self._fuse_group(group)
        except FusionError as exc:
            response.success, response.message = False, str(exc)
            return response
        response.success = True
        response.message = "fused " + ", ".join(sorted(group.members)) + (
            f" (missing: {', '.join(group.missing)})" if group.missing else "")
        return response


def main(argv=None):
    raise SystemExit(run_node(CloudFusionNode, argv))


if __name__ == "__main__":
    main()
