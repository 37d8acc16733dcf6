"""fake_hardware: the simulated cell (mode ``sim``) or a recorded episode (mode ``replay``).

Both publish the four camera topics exactly as realsense-ros would (sensor-data QoS, the
calibrated optical frame ids, 640x480 organised xyz+rgb), and serve the driver <-> hardware
interface sculpt_msgs/srv/HardwareCommand on ``hardware_service``, so gripper_driver runs the
same code path as on the real robot.
- sim: the clay simulator deforms under each squeeze; the cameras show the clay as it is after
  it (the re-render finishes before the squeeze command returns, so no later-stamped cloud
  shows the old clay). ``/sim/reset`` (std_srvs/Trigger) restores a fresh block.
- replay: plays the camera clouds of a rosbag2 episode with their stamps remapped to now;
  each executed squeeze advances to the next recorded state.
"""
from __future__ import annotations

import threading

import numpy as np
import yaml
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2
from sculpt_msgs.srv import HardwareCommand
from std_srvs.srv import Trigger

from sculpt_msgs_py.paths import config_path
from sculpt_msgs_py.point_cloud2 import arrays_to_cloud
from sculpt_msgs_py.runtime import run_node

from .bag import episode_states

# D415 depth stream modes: intrinsics (principal point at the centre).
D415_DEPTH_MODES = {
    "640x480": {"width": 640, "height": 480, "fx": 615.0, "fy": 615.0, "cx": 320.0, "cy": 240.0},
    "848x480": {"width": 848, "height": 480, "fx": 623.0, "fy": 623.0, "cx": 424.0, "cy": 240.0},
    "424x240": {"width": 424, "height": 240, "fx": 311.5, "fy": 311.5, "cx": 212.0, "cy": 120.0},
}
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
        backend = p("backend", "voxel").value
        bag = p("bag", "").value
        hardware_service = p("hardware_service", "/sim/hardware").value
        resolution = p("camera_resolution", "640x480").value
        max_range = p("camera_max_range", 3.0).value
        self.organized = p("organized", True).value
        # Fault drills: cameras named here stop publishing (as if unplugged); settable live.
        self.muted = self._parse_muted(p("muted_cameras", "").value)
        self.add_on_set_parameters_callback(self._on_parameters)
        if self.mode not in ("sim", "replay"):
            raise ValueError(f"parameter mode must be 'sim' or 'replay', got {self.mode!r}")
        if rate <= 0:
            raise ValueError("parameter camera_rate must be > 0")
        if time_scale < 0 or self.reset_jitter < 0:
            raise ValueError("parameters time_scale and reset_jitter must be >= 0")
        with open(config_path(cell_file)) as f:
            self.cell_raw = yaml.safe_load(f)
        if resolution not in D415_DEPTH_MODES:
            raise ValueError(f"parameter camera_resolution must be one of "
                             f"{sorted(D415_DEPTH_MODES)}, got {resolution!r}")
        self.cell_raw["camera_model"].update(D415_DEPTH_MODES[resolution],
                                             max_range=float(max_range))
        self.cams = self.cell_raw["cameras"]
        unknown = self._unknown_cameras(self.muted)
        if unknown:
            raise ValueError(f"parameter muted_cameras names {unknown}")
        self.pubs = [self.create_publisher(PointCloud2, c["topic"], qos_profile_sensor_data)
                     for c in self.cams]
        self._frames_lock = threading.Lock()
        self.frames: list[PointCloud2] = []
        if self.mode == "sim":
            from .cell import load_cell
            from .sim_cell import SimCell
            cell = load_cell(cell_file)
            cell.raw["camera_model"].update(self.cell_raw["camera_model"])
            self.sim = SimCell(cell, backend=backend, seed=self.seed)
            self.hardware = SimHardware(self.cell_raw, self._squeeze_sim, time_scale)
            self._render()
            self.create_service(Trigger, "/sim/reset", self.reset,
                                callback_group=MutuallyExclusiveCallbackGroup())
        else:
            if not bag:
                raise ValueError("parameter bag is required in replay mode")
            self.states, _ = episode_states(config_path(bag), [c["topic"] for c in self.cams])
            if not self.states or not self.states[0]["cameras"]:
                raise ValueError(f"bag {bag} holds no camera clouds")
            self.state_index = 0
            self.hardware = SimHardware(self.cell_raw, self._squeeze_replay, time_scale)
            self._load_recorded(0)
        self.create_service(HardwareCommand, hardware_service, self.command,
                            callback_group=ReentrantCallbackGroup())
        # A stop must get through while a move is in progress: its own service and group
        # (rclpy does not run two requests of one service at once).
        self.create_service(Trigger, hardware_service + "/stop", self.stop,
                            callback_group=MutuallyExclusiveCallbackGroup())
        self.create_timer(1.0 / rate, self.publish, callback_group=MutuallyExclusiveCallbackGroup())
        self.get_logger().info(f"fake hardware in {self.mode} mode; cameras at {rate} Hz, "
                               f"hardware on {hardware_service}")

    # --- camera frames -----------------------------------------------------------------
    def _render(self, fingers=None) -> None:
        views = self.sim.render(fingers)
        frames = []
        for cam, model in zip(self.cams, self.sim.cameras):
            xyz, rgb = views[cam["name"]]
            if self.organized:
                frames.append(arrays_to_cloud(xyz, cam["frame_id"], 0, rgb=rgb,
                                              organized_width=model.model.width))
            else:       # realsense-ros's default: an unordered cloud of the valid points
                valid = np.isfinite(xyz[:, 0])
                frames.append(arrays_to_cloud(xyz[valid], cam["frame_id"], 0, rgb=rgb[valid]))
        with self._frames_lock:
            self.frames = frames

    def _load_recorded(self, k: int) -> None:
        recorded = self.states[k]["cameras"]
        with self._frames_lock:
            self.frames = [recorded.get(c["topic"]) for c in self.cams]

    @staticmethod
    def _parse_muted(value: str) -> set[str]:
        return {name.strip() for name in value.split(",") if name.strip()}

    def _unknown_cameras(self, names: set[str]) -> str:
        """'' when every name is a camera of the cell, else what is wrong."""
        unknown = names - {c["name"] for c in self.cams}
        return f"unknown cameras {sorted(unknown)}" if unknown else ""

    def _on_parameters(self, params):
        from rcl_interfaces.msg import SetParametersResult
        for param in params:
            if param.name == "seed":        # the next /sim/reset starts a block of this seed
                self.seed, self.resets = int(param.value), -1
            if param.name == "muted_cameras":
                muted = self._parse_muted(str(param.value))
                unknown = self._unknown_cameras(muted)
                if unknown:
                    return SetParametersResult(successful=False, reason=unknown)
                self.muted = muted
                self.get_logger().warning(f"muted cameras: {sorted(muted) or 'none'}")
        return SetParametersResult(successful=True)

    def publish(self) -> None:
        stamp = self.get_clock().now().to_msg()
        with self._frames_lock:
            frames = list(self.frames)
        for cam, pub, msg in zip(self.cams, self.pubs, frames):
            if msg is None or cam["name"] in self.muted:
                continue
            msg.header.stamp = stamp
            pub.publish(msg)

    # --- hardware ------------------------------------------------------------------------
    def _squeeze_sim(self, grasp) -> None:
        info = self.sim.grasp(grasp)
        self._render()
        self.get_logger().info(f"squeeze at {np.round(grasp, 4).tolist()}: "
                               f"{info['displaced']} voxels moved")

    def _squeeze_replay(self, grasp) -> None:
        self.state_index = min(self.state_index + 1, len(self.states) - 1)
        self._load_recorded(self.state_index)
        self.get_logger().info(f"replay: advanced to recorded state {self.state_index}")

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
        if self.render_fingers and self.mode == "sim" and request.command == "move":
            self._render(fingers=(self.hardware.pose, self.hardware.width))
        return response

    def stop(self, request, response):
        self.hardware.stop()
        response.success, response.message = True, "stopped"
        return response

    def reset(self, request, response):
        self.resets = getattr(self, "resets", 0) + 1       # a new variation on each reset
        self.sim.reset(self.seed + self.resets, jitter=self.reset_jitter)
        self._render()
        response.success, response.message = True, "fresh clay block"
        return response


def main(argv=None):
    raise SystemExit(run_node(FakeHardware, argv))


if __name__ == "__main__":
    main()
