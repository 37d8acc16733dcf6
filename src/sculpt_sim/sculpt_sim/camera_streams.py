"""What fake_hardware's cameras publish, without ROS: the four camera clouds of the simulated
clay (rendered) or of a recorded episode (replayed), and the fault drill of muted cameras.

Messages are laid out exactly as realsense-ros 4.x publishes them (sculpt_core.realsense):
point_step 20 with rgb at 16, the calibrated optical frame id, organised H x W with invalid
depth as (0, 0, 0) (``invalid="nan"``: NaN) or, ``organized=False``, only the valid points
(realsense-ros' default); each publication gets a fresh stamp. ``align_depth=True`` stamps the
clouds in the colour optical frame instead, as realsense-ros does with align_depth.enable (the
simulated colour and depth cameras coincide: the cell's extrinsics are those of that frame).
"""
from __future__ import annotations

import threading


from sculpt_core.cell_config import CellConfig
from sculpt_msgs_py.point_cloud2 import realsense_cloud
from sculpt_core.realsense import optical_frame

# D415 depth stream modes: intrinsics (principal point at the centre).
D415_DEPTH_MODES = {
    "640x480": {"width": 640, "height": 480, "fx": 615.0, "fy": 615.0, "cx": 320.0, "cy": 240.0},
    "848x480": {"width": 848, "height": 480, "fx": 623.0, "fy": 623.0, "cx": 424.0, "cy": 240.0},
    "424x240": {"width": 424, "height": 240, "fx": 311.5, "fy": 311.5, "cx": 212.0, "cy": 120.0},
}


def cell_with_depth_mode(cell: CellConfig, resolution: str, max_range: float) -> CellConfig:
    """The cell with its camera model set to a D415 depth mode and range threshold; "" and
    max_range <= 0 keep the cell config's own."""
    if max_range > 0:
        cell = cell.with_camera_model(max_range=float(max_range))
    if not resolution:
        return cell
    if resolution not in D415_DEPTH_MODES:
        raise ValueError(f"camera resolution must be one of {sorted(D415_DEPTH_MODES)}, "
                         f"got {resolution!r}")
    return cell.with_camera_model(**D415_DEPTH_MODES[resolution])


class CameraStreams:
    def __init__(self, cell: CellConfig, organized: bool = True, invalid: str = "zero",
                 align_depth: bool = False):
        if invalid not in ("zero", "nan"):
            raise ValueError(f"invalid depth must be 'zero' or 'nan', got {invalid!r}")
        self.cameras = cell.cameras
        self.organized, self.invalid = organized, invalid
        self.frame_ids = [optical_frame(c.name, True) if align_depth else c.frame_id
                          for c in cell.cameras]
        self.image_width = cell.camera_model.width
        self._lock = threading.Lock()
        self._frames: list = [None] * len(self.cameras)
        self.muted: set[str] = set()

    # --- what the cameras see ------------------------------------------------------------
    def show_rendered(self, views: dict) -> None:
        """{camera name: (xyz (H*W, 3) in its optical frame, NaN holes; rgb (H*W, 3))}."""
        width = self.image_width if self.organized else None
        frames = [realsense_cloud(*views[cam.name], frame_id, 0, width=width,
                                  invalid=self.invalid)
                  for cam, frame_id in zip(self.cameras, self.frame_ids)]
        with self._lock:
            self._frames = frames

    def show_recorded(self, by_topic: dict) -> None:
        """{topic: PointCloud2} as recorded; a camera missing there publishes nothing."""
        with self._lock:
            self._frames = [by_topic.get(cam.topic) for cam in self.cameras]

    # --- fault drill ---------------------------------------------------------------------
    def mute(self, names: str) -> str:
        """Mute the cameras of a comma-separated list ("" = none); '' when done, else why not."""
        muted = {n.strip() for n in names.split(",") if n.strip()}
        unknown = muted - {c.name for c in self.cameras}
        if unknown:
            return f"unknown cameras {sorted(unknown)}"
        self.muted = muted
        return ""

    # --- publication ---------------------------------------------------------------------
    def stamped(self, stamp) -> list[tuple[int, object]]:
        """(camera index, message with this stamp) for every camera that publishes now."""
        with self._lock:
            frames = list(self._frames)
        out = []
        for i, (cam, msg) in enumerate(zip(self.cameras, frames)):
            if msg is None or cam.name in self.muted:
                continue
            msg.header.stamp = stamp
            out.append((i, msg))
        return out


class RecordedEpisode:
    """The camera clouds of a recorded episode, one state per executed squeeze."""

    def __init__(self, bag_path, camera_topics: list[str]):
        from sculpt_robot.bag import episode_states
        self.states, _ = episode_states(bag_path, camera_topics)
        if not self.states or not self.states[0]["cameras"]:
            raise ValueError(f"bag {bag_path} holds no camera clouds")
        self.index = 0

    def cameras(self) -> dict:
        return self.states[self.index]["cameras"]

    def advance(self) -> int:
        """The next recorded state (the last one stays once reached)."""
        self.index = min(self.index + 1, len(self.states) - 1)
        return self.index
