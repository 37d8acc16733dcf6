"""cell_frames: the cell's static TF tree on /tf_static.

ROS wiring only, over sculpt_perception.frames_service (parameters: FramesParameters there).
Publishes base -> camN_link for each camera (so that realsense-ros' own camN_link -> ... ->
camN_<stream>_optical_frame ends at the calibrated pose) in one latched tf2_msgs/TFMessage, as
tf2_ros' StaticTransformBroadcaster does. Listens to /tf_static for the cameras' chains (a
colour-stream frame needs the device's depth-to-colour calibration). When sculpt-calibrate
rewrites ``extrinsics_file`` the tree follows within ``watch_period``; /sculpt/reload_frames
(std_srvs/Trigger) rereads it at once. A file that does not load keeps the last good tree
(success=false and the reason; a warning when found by the watch).
"""
from __future__ import annotations

from rclpy.node import Node
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage

from sculpt_msgs_py.parameters import declare_parameters
from sculpt_msgs_py.runtime import run_node
from sculpt_msgs_py.tf import STATIC_LISTENER_QOS, STATIC_QOS, from_tf_message, tf_message

from .frames_service import FramesParameters, FramesService


class CellFrames(Node):
    def __init__(self):
        super().__init__("cell_frames")
        p = declare_parameters(self, FramesParameters)
        self.frames = FramesService(p)
        self.pub = self.create_publisher(TFMessage, "/tf_static", STATIC_QOS)
        self.create_subscription(TFMessage, "/tf_static", self._heard, STATIC_LISTENER_QOS)
        self.create_service(Trigger, "/sculpt/reload_frames", self._reload)
        self.create_timer(p.watch_period, self._watch)
        self._publish()
        self.get_logger().info("cell frames on /tf_static: " + ", ".join(
            f"{t.parent} -> {t.child}" for t in self.frames.transforms()))
        for waiting in self.frames.pending():
            self.get_logger().warning(f"waiting for the camera's own /tf_static: {waiting}")

    def _publish(self):
        self.pub.publish(tf_message(self.frames.transforms(), self.get_clock().now().to_msg()))

    def _heard(self, msg):
        if self.frames.hear(from_tf_message(msg)):
            self._publish()
            if not self.frames.pending():
                self.get_logger().info("every camera's frame is tied to the base")

    def _reload(self, request, response):
        try:
            response.message = self.frames.load()
            response.success = True
            self._publish()
        except (ValueError, OSError) as exc:       # CellConfigError is a ValueError
            response.success, response.message = False, f"kept the previous frames: {exc}"
            self.get_logger().warning(response.message)
        return response

    def _watch(self):
        if self.frames.changed():
            result = self._reload(None, Trigger.Response())
            if result.success:
                self.get_logger().info(f"extrinsics changed: republished {result.message}")


def main(argv=None):
    raise SystemExit(run_node(CellFrames, argv))


if __name__ == "__main__":
    main()
