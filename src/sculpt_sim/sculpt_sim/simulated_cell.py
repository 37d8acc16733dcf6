"""The simulated cell: clay simulator + stage + four virtual D415s (no ROS)."""
from __future__ import annotations

import numpy as np

from sculpt_core.cell_config import CellConfig, load_cell
from sculpt_perception.fusion import FusionConfig, fuse_raw
from sculpt_perception.virtual_camera import cameras_from_cell, finger_boxes, stage_box

from .clay import DEFAULT_BACKEND, make_clay


class SimulatedCell:
    def __init__(self, cell: CellConfig | None = None, backend: str = DEFAULT_BACKEND,
                 seed: int = 0, clay=None, **clay_options):
        """``clay``: a clay simulator already made (its cell's), instead of a new one."""
        self.cell = cell or load_cell()
        self.clay = clay or make_clay(backend, self.cell, seed=seed, **clay_options)
        self.cameras = cameras_from_cell(self.cell)
        self.stage = stage_box(self.cell)
        self.clay_colour = np.array(self.cell.clay.colour, np.float32)
        self.fusion = FusionConfig.from_cell(self.cell)
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None, jitter: float = 0.0, size=None,
              yaw: float = 0.0) -> None:
        """A fresh block: the cell's (or ``size``), its size varied by +-``jitter`` (m),
        turned by ``yaw`` (rad) about z."""
        self.clay.reset(seed, size=size, jitter=jitter, yaw=yaw)
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def grasp(self, grasp) -> dict:
        return self.clay.grasp(np.asarray(grasp, dtype=float))

    def render(self, fingers=None) -> dict:
        """{camera name: (xyz optical frame (H*W, 3), rgb (H*W, 3))}.

        ``fingers`` = (grasp, opening) draws the fingers at that pose (occlusion during a grasp).
        """
        boxes = [self.stage]
        if fingers is not None:
            boxes += finger_boxes(self.cell.gripper, *fingers)
        pts, normals = self.clay.surface(samples_per_face=2)
        return {cam.name: cam.render(boxes, pts, normals, self.clay_colour, self.rng)
                for cam in self.cameras}

    def observe(self, mode: str = "cameras") -> np.ndarray:
        """The clay cloud the policy sees (fusion.downsample.points points).

        ``cameras``: render the four virtual D415s and run the perception pipeline, exactly as
        on the real cell (~0.3 s). ``truth``: the simulator's surface sampled as perception
        samples (surface + base plane, farthest points; ~0.05 s).
        """
        if mode == "truth":
            return self.clay.surface_cloud(self.fusion.downsample.points,
                                           seed=int(self.rng.integers(1 << 31)))
        if mode != "cameras":
            raise ValueError(f"observation mode must be 'cameras' or 'truth', got {mode!r}")
        clouds = {name: (xyz, rgb, 0) for name, (xyz, rgb) in self.render().items()}
        return fuse_raw(clouds, self.fusion, self.rng).xyz
