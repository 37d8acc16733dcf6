"""The paper's learning-free heuristic baseline.

Current and goal clouds are divided into equal segments; for each pair of opposite segments
the radius of gyration (RMS distance of the pair's points from the clay's vertical axis, or,
in linear mode, from the line's axis) is compared between current and goal; the gripper goes to
the pair with the largest difference and closes to a width set by it.

- ``radial``: segments are angular sectors about the clay's centre (SECTORS, opposite = +180
  deg); the gripper centres over the clay. Where the clay reaches out further than the goal,
  the closing axis lies along that direction (the squeeze narrows it); where it falls short,
  across it (the squeeze pushes clay out along the fingers, into that direction).
- ``linear``: segments are slices along x (SLICES); the gripper keeps a fixed yaw (closing
  along y, the line along x) and goes to the slice whose width exceeds the goal's most.
Constants: width = clip(2 * min(rg_now, rg_goal) + WIDTH_MARGIN - WIDTH_GAIN * |difference|,
MIN_WIDTH or the workspace's lower width limit, the workspace's upper one); squeeze height =
lowest clay z + Z_ABOVE_BASE (never below the workspace); done when the largest |difference| < DONE_EXCESS (m). Limits come
from the cell config.
"""
from __future__ import annotations

import math
import time

import numpy as np

from sculpt_core.cell_config import Workspace, load_cell
from sculpt_core.conventions import wrap_yaw

from sculpt_core.prediction import Prediction

SECTORS = 8
SLICES = 6
WIDTH_GAIN = 2.0
WIDTH_MARGIN = 0.004
Z_ABOVE_BASE = 0.017
DONE_EXCESS = 0.002
MIN_WIDTH = 0.01        # narrower squeezes tear the clay: the heuristic never asks for them


def radius_of_gyration(points: np.ndarray, axis_xy, direction=None) -> float:
    """RMS horizontal distance from a vertical axis (or, with ``direction``, from a
    horizontal line through axis_xy along direction)."""
    if len(points) == 0:
        return 0.0
    d = points[:, :2] - axis_xy
    if direction is not None:
        normal = np.array([-direction[1], direction[0]])
        return float(np.sqrt(np.mean((d @ normal) ** 2)))
    return float(np.sqrt(np.mean((d ** 2).sum(axis=1))))


def sector_excess(state, goal, centre, sectors=SECTORS):
    """Per opposite-sector pair: (rg now - rg goal, bisector angle, smaller of the two rg)."""
    out = []
    for k in range(sectors // 2):
        lo = 2 * math.pi * k / sectors
        angle = lo + math.pi / sectors

        def pair(points):
            a = np.arctan2(points[:, 1] - centre[1], points[:, 0] - centre[0]) % (2 * math.pi)
            first = (a >= lo) & (a < lo + 2 * math.pi / sectors)
            second = (a >= lo + math.pi) & (a < lo + math.pi + 2 * math.pi / sectors)
            return points[first | second]
        rg_s = radius_of_gyration(pair(state), centre)
        rg_g = radius_of_gyration(pair(goal), centre)
        out.append((rg_s - rg_g, angle, min(rg_s, rg_g)))
    return out


def slice_excess(state, goal, centre, slices=SLICES):
    xs = np.concatenate([state[:, 0], goal[:, 0]])
    edges = np.linspace(xs.min(), xs.max(), slices + 1)
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        s = state[(state[:, 0] >= a) & (state[:, 0] < b)]
        g = goal[(goal[:, 0] >= a) & (goal[:, 0] < b)]
        rg_s = radius_of_gyration(s, centre, direction=(1.0, 0.0))
        rg_g = radius_of_gyration(g, centre, direction=(1.0, 0.0))
        out.append((rg_s - rg_g, (a + b) / 2, min(rg_s, rg_g)))
    return out


class HeuristicPolicy:
    num_points = None       # uses every point

    def __init__(self, mode: str = "radial", workspace: Workspace | None = None):
        if mode not in ("radial", "linear"):
            raise ValueError(f"heuristic mode must be radial or linear, got {mode!r}")
        self.mode = mode
        self.name = f"heuristic:{mode}"
        workspace = workspace or load_cell().workspace
        lo, hi = workspace.width
        self.width_limits = (max(lo, MIN_WIDTH), hi)
        self.lowest_z = workspace.z[0]

    def predict(self, state, goal, previous=None, seed: int = 0) -> Prediction:
        t0 = time.perf_counter()
        state, goal = np.asarray(state, np.float64), np.asarray(goal, np.float64)
        centre = state[:, :2].mean(axis=0)
        z = max(state[:, 2].min() + Z_ABOVE_BASE, self.lowest_z)
        if self.mode == "radial":
            scores = sector_excess(state, goal, centre)
            diff, angle, rg = max(scores, key=lambda s: abs(s[0]))
            yaw = angle if diff > 0 else angle + math.pi / 2
            x, y, yaw = centre[0], centre[1], wrap_yaw(yaw)
        else:
            scores = slice_excess(state, goal, centre)
            diff, sx, rg = max(scores, key=lambda s: s[0])
            x, y, yaw = sx, centre[1], -math.pi / 2     # closing along y
        width = float(np.clip(2 * rg + WIDTH_MARGIN - WIDTH_GAIN * abs(diff), *self.width_limits))
        done = abs(diff) < DONE_EXCESS
        grasp = np.array([[x, y, z, yaw, width]])
        chunk = np.column_stack([grasp, [1.0 if done else -1.0]])
        return Prediction(grasp if not done else grasp[:0], done, chunk,
                          time.perf_counter() - t0)
