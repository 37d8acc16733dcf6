"""fake_hardware: the simulated cell (mode ``sim`` or ``follow``) or a recorded episode
(mode ``replay``).

Thin ROS wiring over sculpt_sim: SimulatedCell (clay + virtual D415s), SimHardware (the arm),
CameraStreams (what the cameras publish, muted cameras) and RecordedEpisode (replay). Every
mode publishes the cell's camera topics as the cameras would (sensor-data QoS, the calibrated
optical frame ids, organised xyz+rgb); sim and replay also serve the driver <-> hardware
interface sculpt_msgs/srv/HardwareCommand on ``hardware_service``, so gripper_driver runs the
same code path as on the real robot.
- sim: the clay simulator deforms under each squeeze; the cameras show the clay as it is after
  it (the re-render finishes before the squeeze command returns, so no later-stamped cloud
  shows the old clay). ``/sim/reset`` (std_srvs/Trigger) restores a fresh block. The clay is
  ``backend``: mpm (the faithful clay, ~1.5 s a squeeze) or voxel (graph smoke tests only).
- follow: the simulated clay and cameras only, no arm: every squeeze another driver reports on
  ``squeeze_topic`` (sculpt_msgs/Grasp, the measured hand pose and width; gripper_driver
  publishes them) is applied to the clay. With a simulated Franka (franky_sim) and the driver's
  franky backend this rehearses the real configuration end to end (launch/franky_sim_cell.launch.xml).
- replay: plays the camera clouds of a rosbag2 episode with their stamps remapped to now;
  each executed squeeze advances to the next recorded state.
"""
from __future__ import annotations

import threading

import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2
from sculpt_msgs.msg import Grasp
from sculpt_msgs.srv import HardwareCommand
from std_srvs.srv import Trigger

from sculpt_msgs_py.cell_config import load_cell
from sculpt_msgs_py.grasp import grasp_to_vector
from sculpt_msgs_py.paths import config_path
from sculpt_msgs_py.runtime import run_node

from .camera_streams import CameraStreams, RecordedEpisode, cell_with_depth_mode
from .hardware import HardwareError, SimHardware


class FakeHardware(Node):
    def __init__(self):
        super().__init__("fake_hardware")
        p = self.declare_parameter
        self.mode = p("mode", "sim").value
        cell_file = p("cell_config", "cell.yaml").value
        rate = p("camera_rate", 2.0).value
        time_scale = p("time_scale", 0.0).value
        self.seed = p("seed", 0).value
        self.reset_jitter = p("reset_jitter", 0.0).value
        self.render_fingers = p("render_fingers", False).value
        backend = p("backend", "mpm").value
        bag = p("bag", "").value
        hardware_service = p("hardware_service", "/sim/hardware").value
        resolution = p("camera_resolution", "").value       # "": the cell config's model
        max_range = p("camera_max_range", 0.0).value        # <= 0: the cell config's
        organized = p("organized", True).value
        # Organised holes: zero | nan (dynamically typed: `-p invalid_depth:=nan` is a double).
        invalid_depth = str(p("invalid_depth", "zero",
                              ParameterDescriptor(dynamic_typing=True)).value)
        align_depth = p("align_depth", False).value         # clouds in camN_color_optical_frame
        muted = p("muted_cameras", "").value     # fault drills, e.g. "cam2,cam3" (settable live)
        squeeze_topic = p("squeeze_topic", "/sculpt/squeezed").value
        if self.mode not in ("sim", "follow", "replay"):
            raise ValueError(f"parameter mode must be 'sim', 'follow' or 'replay', got "
                             f"{self.mode!r}")
        if rate <= 0:
            raise ValueError("parameter camera_rate must be > 0")
        if time_scale < 0 or self.reset_jitter < 0:
            raise ValueError("parameters time_scale and reset_jitter must be >= 0")
        try:
            cell = cell_with_depth_mode(load_cell(cell_file), resolution, max_range)
        except ValueError as exc:
            raise ValueError(f"parameter camera_resolution/camera_max_range: {exc}") from None
        try:
            self.streams = CameraStreams(cell, organized, invalid_depth, align_depth)
        except ValueError as exc:
            raise ValueError(f"parameter invalid_depth: {exc}") from None
        problem = self.streams.mute(muted)
        if problem:
            raise ValueError(f"parameter muted_cameras names {problem}")
        self.resets = 0
        self._clay_lock = threading.Lock()       # squeezes and resets change the clay one at a time
        self.add_on_set_parameters_callback(self._on_parameters)
        self.pubs = [self.create_publisher(PointCloud2, c.topic, qos_profile_sensor_data)
                     for c in cell.cameras]
        if self.mode in ("sim", "follow"):
            from .simulated_cell import SimulatedCell
            self.sim = SimulatedCell(cell, backend=backend, seed=self.seed)
            self.hardware = SimHardware(cell, self._squeeze_sim, time_scale)
            self.streams.show_rendered(self.sim.render())
            self.create_service(Trigger, "/sim/reset", self.reset,
                                callback_group=MutuallyExclusiveCallbackGroup())
            if self.mode == "follow":
                self.create_subscription(Grasp, squeeze_topic,
                                         lambda m: self._squeeze_sim(grasp_to_vector(m)), 10,
                                         callback_group=MutuallyExclusiveCallbackGroup())
        else:
            if not bag:
                raise ValueError("parameter bag is required in replay mode")
            self.episode = RecordedEpisode(config_path(bag), [c.topic for c in cell.cameras])
            self.hardware = SimHardware(cell, self._squeeze_replay, time_scale)
            self.streams.show_recorded(self.episode.cameras())
        if self.mode != "follow":           # in follow mode another driver moves a real arm
            self.create_service(HardwareCommand, hardware_service, self.command,
                                callback_group=ReentrantCallbackGroup())
            # A stop must get through while a move is in progress: its own service and group
            # (rclpy does not run two requests of one service at once).
            self.create_service(Trigger, hardware_service + "/stop", self.stop,
                                callback_group=MutuallyExclusiveCallbackGroup())
        self.create_timer(1.0 / rate, self.publish, callback_group=MutuallyExclusiveCallbackGroup())
        self.get_logger().info(f"fake hardware in {self.mode} mode; cameras at {rate} Hz, " + (
            f"following squeezes on {squeeze_topic}" if self.mode == "follow" else
            f"hardware on {hardware_service}"))

    def _on_parameters(self, params):
        from rcl_interfaces.msg import SetParametersResult
        for param in params:
            if param.name == "seed":        # the next /sim/reset starts a block of this seed
                self.seed, self.resets = int(param.value), -1
            if param.name == "muted_cameras":
                problem = self.streams.mute(str(param.value))
                if problem:
                    return SetParametersResult(successful=False, reason=problem)
                self.get_logger().warning(f"muted cameras: {sorted(self.streams.muted) or 'none'}")
        return SetParametersResult(successful=True)

    def publish(self) -> None:
        for i, msg in self.streams.stamped(self.get_clock().now().to_msg()):
            self.pubs[i].publish(msg)

    # --- hardware ------------------------------------------------------------------------
    def _squeeze_sim(self, grasp) -> None:
        with self._clay_lock:
            info = self.sim.grasp(grasp)
            self.streams.show_rendered(self.sim.render())
        self.get_logger().info(f"squeeze at {np.round(grasp, 4).tolist()}: "
                               f"{info.get('displaced', '?')} voxels moved")

    def _squeeze_replay(self, grasp) -> None:
        index = self.episode.advance()
        self.streams.show_recorded(self.episode.cameras())
        self.get_logger().info(f"replay: advanced to recorded state {index}")

    def command(self, request, response):
        try:
            state = self.hardware.command(request.command, list(request.pose), request.width,
                                          request.speed, request.force)
            response.success, response.message = True, request.command
        except HardwareError as exc:
            state = {"pose": self.hardware.pose, "width": self.hardware.width}
            response.success, response.message = False, str(exc)
        response.pose = [float(v) for v in state["pose"]]
        response.width = float(state["width"])
        if self.render_fingers and self.mode != "replay" and request.command == "move":
            self.streams.show_rendered(self.sim.render(
                fingers=(self.hardware.pose, self.hardware.width)))
        return response

    def stop(self, request, response):
        self.hardware.stop()
        response.success, response.message = True, "stopped"
        return response

    def reset(self, request, response):
        with self._clay_lock:
            self.resets += 1                  # a new variation on each reset
            self.sim.reset(self.seed + self.resets, jitter=self.reset_jitter)
            self.streams.show_rendered(self.sim.render())
        response.success, response.message = True, "fresh clay block"
        return response


def main(argv=None):
    raise SystemExit(run_node(FakeHardware, argv))


if __name__ == "__main__":
    main()
