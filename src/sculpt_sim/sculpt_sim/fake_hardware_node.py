"""fake_hardware: the simulated cell (mode ``sim`` or ``follow``) or a recorded episode (mode
``replay``), behind the interfaces of the real one.

ROS wiring only, over sculpt_sim.fake_cell.FakeCell (parameters: FakeHardwareParameters
there). Every mode publishes the cell's camera topics as realsense-ros would (sensor-data QoS,
the calibrated optical frame ids, organised xyz+rgb) and, on /tf_static, each camera's
camN_link -> ... -> optical chain as realsense-ros does (sculpt_core.realsense); sim and replay also serve the arm's
sculpt_msgs/srv/HardwareCommand on ``hardware_service`` (and ``<hardware_service>/stop``,
std_srvs/Trigger, in its own group so that it overtakes a move), so gripper_driver runs the
same code path as on the real robot.
- sim: the clay simulator deforms under each squeeze; the cameras show the clay as it is after
  it (the re-render finishes before the squeeze command returns, so no later-stamped cloud
  shows the old clay). ``/sim/reset`` (std_srvs/Trigger) restores a fresh block.
- follow: the clay and cameras only, no arm: every squeeze another driver reports on
  ``squeeze_topic`` (sculpt_msgs/Grasp) is applied to the clay (franky_sim_cell.launch.xml).
- replay: plays the camera clouds of a rosbag2 episode with their stamps remapped to now;
  each executed squeeze advances to the next recorded state.
"""
from __future__ import annotations

from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2
from sculpt_msgs.msg import Grasp
from sculpt_msgs.srv import HardwareCommand
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage

from sculpt_core.frames import realsense_transforms
from sculpt_msgs_py.grasp import grasp_to_vector
from sculpt_msgs_py.parameters import declare_parameters
from sculpt_msgs_py.runtime import run_node
from sculpt_msgs_py.tf import STATIC_QOS, tf_message

from .fake_cell import FakeCell, FakeHardwareParameters


class FakeHardware(Node):
    def __init__(self):
        super().__init__("fake_hardware")
        p = declare_parameters(self, FakeHardwareParameters)
        self.cell = FakeCell(p, self.get_logger().info)
        self.add_on_set_parameters_callback(self._on_parameters)
        self.pubs = [self.create_publisher(PointCloud2, c.topic, qos_profile_sensor_data)
                     for c in self.cell.cell.cameras]
        self.camera_frames = self.create_publisher(TFMessage, "/tf_static", STATIC_QOS)
        self.camera_frames.publish(tf_message(realsense_transforms(self.cell.cell),
                                              self.get_clock().now().to_msg()))
        if p.mode in ("sim", "follow"):
            self.create_service(Trigger, "/sim/reset", self.reset,
                                callback_group=MutuallyExclusiveCallbackGroup())
        if p.mode == "follow":
            self.create_subscription(Grasp, p.squeeze_topic,
                                     lambda m: self.cell.squeeze(grasp_to_vector(m)), 10,
                                     callback_group=MutuallyExclusiveCallbackGroup())
        else:                          # in follow mode another driver moves a real arm
            self.create_service(HardwareCommand, p.hardware_service, self.command,
                                callback_group=ReentrantCallbackGroup())
            self.create_service(Trigger, p.hardware_service + "/stop", self.stop,
                                callback_group=MutuallyExclusiveCallbackGroup())
        self.create_timer(1.0 / p.camera_rate, self.publish,
                          callback_group=MutuallyExclusiveCallbackGroup())
        self.get_logger().info(f"fake hardware in {p.mode} mode; cameras at {p.camera_rate} Hz, "
                               + (f"following squeezes on {p.squeeze_topic}" if p.mode ==
                                  "follow" else f"hardware on {p.hardware_service}"))

    def _on_parameters(self, params):
        for param in params:
            if param.name == "seed":        # the next /sim/reset starts a block of this seed
                self.cell.set_seed(param.value)
            if param.name == "muted_cameras":
                problem = self.cell.streams.mute(str(param.value))
                if problem:
                    return SetParametersResult(successful=False, reason=problem)
                self.get_logger().warning(
                    f"muted cameras: {sorted(self.cell.streams.muted) or 'none'}")
        return SetParametersResult(successful=True)

    def publish(self) -> None:
        for i, msg in self.cell.streams.stamped(self.get_clock().now().to_msg()):
            self.pubs[i].publish(msg)

    def command(self, request, response):
        response.success, response.message, response.pose, response.width = self.cell.command(
            request.command, request.pose, request.width, request.speed)
        return response

    def stop(self, request, response):
        self.cell.hardware.stop()
        response.success, response.message = True, "stopped"
        return response

    def reset(self, request, response):
        self.cell.reset()
        response.success, response.message = True, "fresh clay block"
        return response


def main(argv=None):
    raise SystemExit(run_node(FakeHardware, argv))


if __name__ == "__main__":
    main()
