"""What fake_hardware is, without ROS: the simulated cell (``sim``: clay, arm and cameras;
``follow``: clay and cameras, the squeezes another driver reports) or a recorded episode
(``replay``: its camera clouds, one state per executed squeeze), its parameters, and the
answers to the driver's hardware commands.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from sculpt_core.cell_config import load_cell
from sculpt_core.paths import config_path
from sculpt_core.schema import Text, setting

from .camera_streams import CameraStreams, RecordedEpisode, cell_with_depth_mode
from .clay import BACKENDS
from .hardware import HardwareError, SimHardware

MODES = ("sim", "follow", "replay")


@dataclass(frozen=True)
class FakeHardwareParameters:
    """fake_hardware's parameters (config/fake_hardware.yaml documents them)."""

    mode: str = setting("sim", choices=MODES, description=(
        "sim: simulated clay and arm; follow: clay only, squeezes from squeeze_topic; replay: "
        "a rosbag2 episode"))
    cell_config: str = setting("cell.yaml", description="stage, clay, gripper, cameras")
    backend: str = setting("mpm", choices=BACKENDS, description=(
        "clay simulator: mpm (faithful) | voxel (smoke tests only)"))
    seed: int = setting(0, description="block variation; set live, the next /sim/reset uses "
                        "exactly it")
    reset_jitter: float = setting(0.0, minimum=0.0, unit="m", description=(
        "random variation of the block size on /sim/reset"))
    camera_rate: float = setting(2.0, above=0.0, unit="Hz", description="per camera")
    time_scale: float = setting(0.0, minimum=0.0, description=(
        "motion time = distance / speed x this (1.0 = real speed, 0 = instantaneous)"))
    render_fingers: bool = setting(False, description="re-render with the fingers in view "
                                   "after each move")
    bag: Text = setting("", description="replay mode: a rosbag2 episode directory")
    hardware_service: str = setting("/sim/hardware", description="HardwareCommand (sim, "
                                    "replay)")
    squeeze_topic: str = setting("/sculpt/squeezed", description="follow mode: squeezes "
                                 "another driver executed")
    camera_resolution: Text = setting("", description=(
        "'' = cell.yaml's camera_model; or a D415 depth mode: 640x480 | 848x480 | 424x240"))
    camera_max_range: float = setting(0.0, unit="m", description=(
        "like realsense-ros threshold_filter.max_distance (<= 0: cell.yaml's)"))
    organized: bool = setting(True, description=(
        "true: H x W (realsense-ros pointcloud.ordered_pc); false: valid points only"))
    invalid_depth: Text = setting("zero", dynamic=True, description=(
        "organised clouds: a pixel without depth is zero (0,0,0, as realsense-ros writes it) "
        "or nan"))
    align_depth: bool = setting(False, description=(
        "true: clouds in camN_color_optical_frame, as with realsense-ros align_depth.enable"))
    muted_cameras: Text = setting("", description=(
        "fault drills: e.g. 'cam2,cam3' stop publishing (settable live)"))

    def check(self, key: str) -> None:
        from sculpt_core.schema import ConfigError
        if self.mode == "replay" and not self.bag:
            raise ConfigError(f"{key}.bag: required in replay mode")


class FakeCell:
    def __init__(self, p: FakeHardwareParameters, log=print):
        self.params, self.log = p, log
        try:
            cell = cell_with_depth_mode(load_cell(p.cell_config), p.camera_resolution,
                                        p.camera_max_range)
        except ValueError as exc:
            raise ValueError(f"parameter camera_resolution/camera_max_range: {exc}") from None
        self.cell = cell
        try:
            self.streams = CameraStreams(cell, p.organized, str(p.invalid_depth), p.align_depth)
        except ValueError as exc:
            raise ValueError(f"parameter invalid_depth: {exc}") from None
        problem = self.streams.mute(p.muted_cameras)
        if problem:
            raise ValueError(f"parameter muted_cameras names {problem}")
        self.seed, self.resets = p.seed, 0
        self._clay_lock = threading.Lock()   # squeezes and resets change the clay one at a time
        if p.mode in ("sim", "follow"):
            from .simulated_cell import SimulatedCell
            self.sim = SimulatedCell(cell, backend=p.backend, seed=p.seed)
            self.hardware = SimHardware(cell, self.squeeze, p.time_scale)
            self.streams.show_rendered(self.sim.render())
        else:
            self.sim = None
            self.episode = RecordedEpisode(config_path(p.bag), [c.topic for c in cell.cameras])
            self.hardware = SimHardware(cell, self._replay_squeeze, p.time_scale)
            self.streams.show_recorded(self.episode.cameras())

    def squeeze(self, grasp) -> None:
        """A squeeze of the simulated clay (the arm's, or one another driver reported)."""
        with self._clay_lock:
            info = self.sim.grasp(grasp)
            self.streams.show_rendered(self.sim.render())
        self.log(f"squeeze at {np.round(grasp, 4).tolist()}: {info.get('displaced', '?')} "
                 "voxels moved")

    def _replay_squeeze(self, grasp) -> None:
        index = self.episode.advance()
        self.streams.show_recorded(self.episode.cameras())
        self.log(f"replay: advanced to recorded state {index}")

    def command(self, command: str, pose, width: float, speed: float):
        """A HardwareCommand: (success, message, pose, width) after it."""
        try:
            state = self.hardware.command(command, list(pose), width, speed)
            ok, message = True, command
        except HardwareError as exc:
            state = {"pose": self.hardware.pose, "width": self.hardware.width}
            ok, message = False, str(exc)
        if self.params.render_fingers and self.sim is not None and command == "move":
            self.streams.show_rendered(self.sim.render(
                fingers=(self.hardware.pose, self.hardware.width)))
        return ok, message, [float(v) for v in state["pose"]], float(state["width"])

    def reset(self) -> None:
        """A fresh block: the next variation of the seed."""
        with self._clay_lock:
            self.resets += 1
            self.sim.reset(self.seed + self.resets, jitter=self.params.reset_jitter)
            self.streams.show_rendered(self.sim.render())

    def set_seed(self, seed: int) -> None:
        """The next reset starts a block of exactly this seed."""
        self.seed, self.resets = int(seed), -1
