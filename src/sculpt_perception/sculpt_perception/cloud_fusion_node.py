"""cloud_fusion: four D415 PointCloud2 streams -> /sculpt/clay_cloud and /sculpt/capture.

ROS wiring only, over sculpt_perception.fusion_service.CloudFusion (checks, synchroniser,
captures, fusion, diagnostics); parameters: FusionParameters there. Built to hold at camera
rate (4 x 640x480 at 30 Hz) on two cores by taking only the frames it fuses: the camera
subscriptions (best effort, depth 1: the reader keeps each camera's newest frame) belong to a
helper node that no executor spins, and the node takes their newest frames
(sculpt_msgs_py.runtime.take_newest) on the publish timer, every 10 ms while a capture waits,
and (to hear a camera go silent) on a liveness timer of camera_timeout / 4 when neither took
lately. Frames never taken count as skipped on /diagnostics (sculpt_perception.ingest).
"""
from __future__ import annotations

import threading
import time

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from sculpt_msgs.srv import CaptureCloud

from sculpt_core.cell_config import load_extrinsics
from sculpt_core.diagnostics import Throttled
from sculpt_core.file_watch import FileWatch
from sculpt_core.paths import config_path
from sculpt_msgs_py.diagnostics_ros import attach_diagnostics
from sculpt_msgs_py.parameters import declare_parameters
from sculpt_msgs_py.point_cloud2 import stamp_to_ns
from sculpt_msgs_py.runtime import LATCHED, run_node, take_newest

from .fusion import load_fusion_config
from .fusion_service import CloudFusion, FusionParameters

# Best effort (realsense-ros publishes either way), only the newest frame kept per camera.
NEWEST_FRAME = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                          reliability=ReliabilityPolicy.BEST_EFFORT)


class CloudFusionNode(Node):
    def __init__(self):
        super().__init__("cloud_fusion")
        p = declare_parameters(self, FusionParameters)
        cfg = load_fusion_config(p.cell_config, p.extrinsics_file)
        topics = [self.resolve_topic_name(t)
                  for t in (p.camera_topics or [c.topic for c in cfg.cameras])]
        warn = Throttled(self.get_logger().warning, 5.0)
        self.fusion = CloudFusion(cfg, p, topics, self.now_ns, warn)
        self._take_lock = threading.Lock()
        self._last_take = 0.0
        # Never spun: its subscriptions are taken from by take_newest() only. No global
        # arguments (a launch file's `__node:=` must not give it this node's name): topics are
        # resolved by this node, with its namespace and remaps.
        self.cameras_node = Node(f"{self.get_name()}_cameras", context=self.context,
                                 use_global_arguments=False, start_parameter_services=False,
                                 enable_rosout=False)
        self.camera_subs = [(cam.name, self.cameras_node.create_subscription(
            PointCloud2, topic, lambda msg: None, NEWEST_FRAME))
            for cam, topic in zip(cfg.cameras, topics)]
        self.pub = self.create_publisher(PointCloud2, p.output_topic, LATCHED)
        self.create_timer(1.0 / p.publish_rate, self.publish_latest,
                          callback_group=MutuallyExclusiveCallbackGroup())
        self.create_service(CaptureCloud, p.capture_service, self.capture,
                            callback_group=ReentrantCallbackGroup())
        attach_diagnostics(self, lambda: self.fusion.statuses(self.get_name()),
                           p.diagnostics_period, callback_group=MutuallyExclusiveCallbackGroup())
        if p.extrinsics_file:        # a recalibration is used without a restart
            self.extrinsics = FileWatch(config_path(p.extrinsics_file))
            self.create_timer(1.0, self._watch_extrinsics,
                              callback_group=MutuallyExclusiveCallbackGroup())
        self.liveness_period_s = max(p.camera_timeout / 4, 0.05)
        self.create_timer(self.liveness_period_s, self._take_if_idle,
                          callback_group=MutuallyExclusiveCallbackGroup())
        self.get_logger().info(
            f"fusing {len(topics)} cameras ({', '.join(topics)}) -> {p.output_topic}; capture "
            f"on {p.capture_service}; at least {p.min_cameras} cameras")

    def _watch_extrinsics(self) -> None:
        if not self.extrinsics.changed():
            return
        self.extrinsics.mark()
        try:
            self.fusion.use_extrinsics(load_extrinsics(self.extrinsics.path))
            self.get_logger().info(f"extrinsics changed: fusing with {self.extrinsics.path}")
        except (ValueError, OSError) as exc:
            self.get_logger().warning(f"kept the previous extrinsics: {exc}")

    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def close(self) -> None:
        self.cameras_node.destroy_node()

    def take_newest(self) -> None:
        """Hand each camera's newest frame, if it has a new one, to the fusion."""
        with self._take_lock:
            self._last_take = time.monotonic()
            for name, sub in self.camera_subs:
                taken = take_newest(sub)
                if taken is not None:
                    msg, info = taken
                    self.fusion.frame(name, msg, info.get("publication_sequence_number"))

    def _take_if_idle(self) -> None:
        if time.monotonic() - self._last_take >= self.liveness_period_s:
            self.take_newest()

    def publish_latest(self) -> None:
        if self.fusion.capturing:
            return          # a capture is fusing the newest frames; it publishes its cloud
        self.take_newest()
        cloud = self.fusion.latest_cloud()
        if cloud is not None:
            self.pub.publish(cloud)

    def capture(self, request, response):
        ok, message, cloud = self.fusion.capture(
            stamp_to_ns(request.not_before), request.timeout, self.take_newest,
            self.context.ok, self.pub.publish)
        response.success, response.message = ok, message
        if ok:
            response.cloud = cloud
        else:
            self.get_logger().warning(f"capture failed: {message}")
        return response


def main(argv=None):
    raise SystemExit(run_node(CloudFusionNode, argv))


if __name__ == "__main__":
    main()
