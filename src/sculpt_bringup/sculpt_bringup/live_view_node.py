"""live_view: the cell's live web page (http://<host>:<port>, offline in any browser), for a
venv install where there is no RViz.

ROS wiring only, over sculpt_bringup.live_view.LiveScene (parameters: LiveViewParameters).
Draws what the cell publishes: the fused clay (/sculpt/clay_cloud), the goal
(/sculpt/goal_cloud), planned and executed grasps (/sculpt/planned_grasps,
/sculpt/executed_grasps), each camera's optical frame and the fingertips from the TF tree
(/tf_static, /tf: cell_frames, the cameras, the driver) and the running episode's CD per grasp
(the Sculpt action's feedback).
"""
from __future__ import annotations

from dataclasses import dataclass

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from sculpt_msgs.action import Sculpt
from sensor_msgs.msg import PointCloud2
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from sculpt_core.cell_config import load_cell
from sculpt_core.frames import FINGERTIP_FRAME, compose
from sculpt_core.schema import setting
from sculpt_msgs_py.markers import marker_grasps
from sculpt_msgs_py.parameters import declare_parameters
from sculpt_msgs_py.point_cloud2 import cloud_to_arrays
from sculpt_msgs_py.runtime import run_node
from sculpt_msgs_py.tf import DYNAMIC_QOS, STATIC_LISTENER_QOS, from_tf_message

from .live_view import LiveScene

LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


@dataclass(frozen=True)
class LiveViewParameters:
    cell_config: str = setting("cell.yaml", description="the cell: stage, cameras, base frame")
    host: str = setting("0.0.0.0", description="the address the page is served on (0.0.0.0: "
                        "every interface, the lab's network)")
    port: int = setting(8080, minimum=1, maximum=65535, description="the page's TCP port")


class LiveView(Node):
    def __init__(self):
        super().__init__("live_view")
        p = declare_parameters(self, LiveViewParameters)
        self.cell = load_cell(p.cell_config)
        self.scene = LiveScene(self.cell, p.host, p.port)
        self.edges: dict = {}
        self.create_subscription(PointCloud2, "/sculpt/clay_cloud", self._clay, LATCHED)
        self.create_subscription(PointCloud2, "/sculpt/goal_cloud",
                                 lambda m: self.scene.goal(cloud_to_arrays(m, False).xyz),
                                 LATCHED)
        self.create_subscription(MarkerArray, "/sculpt/planned_grasps",
                                 lambda m: self.scene.grasps("planned", marker_grasps(m)), 1)
        self.create_subscription(MarkerArray, "/sculpt/executed_grasps",
                                 lambda m: self.scene.grasps("executed", marker_grasps(m)),
                                 LATCHED)
        self.create_subscription(TFMessage, "/tf_static", lambda m: self._tf(m, True),
                                 STATIC_LISTENER_QOS)
        self.create_subscription(TFMessage, "/tf", lambda m: self._tf(m, False), DYNAMIC_QOS)
        self.create_subscription(Sculpt.Impl.FeedbackMessage, "/sculpt/sculpt/_action/feedback",
                                 lambda m: self.scene.chamfer(m.feedback.grasp_index,
                                                              m.feedback.chamfer), 10)
        self.get_logger().info(f"live view on http://{p.host}:{self.scene.port}")

    def _clay(self, msg):
        arrays = cloud_to_arrays(msg)
        self.scene.clay(arrays.xyz, arrays.rgb)

    def _tf(self, msg, static: bool):
        """The cameras move only with the static tree (a recalibration); the fingertips with
        every /tf."""
        for t in from_tf_message(msg):
            self.edges[t.child] = t
        tree, base = list(self.edges.values()), self.cell.base_frame
        for cam in self.cell.cameras if static else ():
            try:
                self.scene.camera(cam.name, compose(tree, base, cam.frame_id))
            except KeyError:
                pass
        try:
            self.scene.fingertips(compose(tree, base, FINGERTIP_FRAME))
        except KeyError:
            pass

    def close(self) -> None:
        self.scene.close()


def main(argv=None):
    raise SystemExit(run_node(LiveView, argv))


if __name__ == "__main__":
    main()
