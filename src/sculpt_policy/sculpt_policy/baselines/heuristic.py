"""The paper's learning-free heuristic baseline (SculptDiff, Sec. IV).

"The heuristic baseline includes Radial and Linear modes, catering to different target shapes.
Radial mode centers the gripper above the clay, rotating it as needed, while Linear mode
maintains a fixed gripper rotation along the x-axis. For both modes, the current and goal point
clouds are divided into equal segments, and the radius of gyration is compared for opposite
pairs of these segments to determine the region of the clay with the highest difference [...]
The gripper moves to the squeeze region and the gripper width is set proportional to the radius
of gyration difference."

How this module reads it:
- ``radial``: segments are angular sectors about the clay's centre (``sectors``, opposite = +180
  deg, bisectors on multiples of 360/sectors deg) in ``layers`` equal height bands between the
  stage top and the taller cloud's top. A pair's radius of gyration is the RMS horizontal
  distance of its points from the clay's vertical axis. The gripper centres over the clay at
  the band of the largest |difference| (pad bottom ``pad_clearance`` above the band's bottom).
  Where the clay reaches out further than the goal the closing axis lies along the pair's
  bisector (the squeeze narrows it); where it falls short, across it (the squeeze pushes clay
  out along the fingers, into that direction).
- ``linear``: segments are ``slices`` equal slices along x, the opposite pair of a slice its +y and
  -y halves, the radius of gyration the RMS distance from the line y = clay centre. The gripper
  keeps its yaw (closing along y, so a line along x), goes to the slice that is wider than the
  goal's by the most and squeezes at the lowest height.
- ``auto`` (the spec ``heuristic``): linear for an elongated goal (principal axes' RMS ratio >
  ``line_aspect``), radial otherwise: "modes catering to different target shapes".
- The squeeze's depth is proportional to the difference: width = the clay's current extent
  along the closing axis between the pads (in that segment's band) - width_gain x
  |difference|, within [min_width, the workspace's widest]. Done when the largest |difference|
  < done_excess (m). The constants are HeuristicConstants' defaults.

The constants were tuned on the training demonstrations' goals only (config/goals x, line,
cone), in the simulated cell on start seeds no evaluation uses: ``sculpt-tune-heuristic``
(sculpt_eval/tune_heuristic.py) runs the grid and prints each setting's final CD;
docs/eval/levers.md has the grid's figures.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from sculpt_core.cell_config import CellConfig, load_cell
from sculpt_core.conventions import wrap_yaw
from sculpt_core.prediction import Prediction

MODES = ("auto", "radial", "linear")


@dataclass(frozen=True)
class HeuristicConstants:
    """The heuristic's constants (the defaults: tuned on the training goals, module doc)."""

    sectors: int = 8
    layers: int = 3
    slices: int = 6
    width_gain: float = 10.0
    done_excess: float = 0.003  # m
    min_width: float = 0.02     # m: the narrowest squeeze it asks for (the expert's narrowest)
    pad_clearance: float = 0.002
    line_aspect: float = 1.6


def radius_of_gyration(points: np.ndarray, axis_xy, direction=None) -> float:
    """RMS horizontal distance from a vertical axis through axis_xy (or, with ``direction``,
    from the horizontal line through axis_xy along direction)."""
    if len(points) == 0:
        return 0.0
    d = points[:, :2] - axis_xy
    if direction is not None:
        normal = np.array([-direction[1], direction[0]])
        return float(np.sqrt(np.mean((d @ normal) ** 2)))
    return float(np.sqrt(np.mean((d ** 2).sum(axis=1))))


@dataclass(frozen=True)
class Segment:
    """One opposite pair: rg now - rg goal, where it is (bisector angle or slice x), its band."""
    excess: float
    where: float
    z_low: float
    z_high: float


def height_bands(state, goal, floor_z: float, layers: int):
    top = max(state[:, 2].max(), goal[:, 2].max())
    edges = np.linspace(floor_z, top, layers + 1)
    edges[-1] += 1e-9
    return list(zip(edges[:-1], edges[1:]))


def sector_excess(state, goal, centre, sectors: int = 8, bands=None,
                  min_share: float = 0.01) -> list[Segment]:
    """Per band and opposite-sector pair: the pair's radius of gyration now minus the goal's.
    Sector k spans bisector 2 pi k / sectors +- pi / sectors (and its opposite). A pair with
    fewer than ``min_share`` of either cloud's points is left out (a band above the clay)."""
    if bands is None:
        bands = [(-np.inf, np.inf)]
    out = []
    half = math.pi / sectors

    def pair(points, k, lo_z, hi_z):
        a = np.arctan2(points[:, 1] - centre[1], points[:, 0] - centre[0])
        off = (a - 2 * math.pi * k / sectors + half) % math.pi    # both sectors of the pair
        inside = (off < 2 * half) & (points[:, 2] >= lo_z) & (points[:, 2] < hi_z)
        return points[inside]
    for lo_z, hi_z in bands:
        for k in range(sectors // 2):
            s, g = pair(state, k, lo_z, hi_z), pair(goal, k, lo_z, hi_z)
            if len(s) < min_share * len(state) or len(g) < min_share * len(goal):
                continue        # (almost) no clay of one at that height: nothing to compare
            out.append(Segment(radius_of_gyration(s, centre) - radius_of_gyration(g, centre),
                               2 * math.pi * k / sectors, lo_z, hi_z))
    return out


def slice_excess(state, goal, centre, slices: int = 6) -> list[Segment]:
    """Per slice along x: its radius of gyration about the line y = centre now minus the
    goal's (the slice's +y and -y halves are the opposite pair)."""
    xs = np.concatenate([state[:, 0], goal[:, 0]])
    edges = np.linspace(xs.min(), xs.max() + 1e-9, slices + 1)
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        s = state[(state[:, 0] >= a) & (state[:, 0] < b)]
        g = goal[(goal[:, 0] >= a) & (goal[:, 0] < b)]
        rg_s = radius_of_gyration(s, centre, direction=(1.0, 0.0))
        rg_g = radius_of_gyration(g, centre, direction=(1.0, 0.0))
        out.append(Segment(rg_s - rg_g, (a + b) / 2, -np.inf, np.inf))
    return out


def extent_along(points, centre, direction, reach: float, z_low=-np.inf,
                 z_high=np.inf) -> float:
    """The clay's width along a horizontal closing direction through centre, between the
    pads: the points within ``reach`` of the closing line (the pads' half width) in a height
    band; 2 x the 98th percentile of |projection|, so a stray point does not set it."""
    d = points[:, :2] - centre
    along = d @ np.asarray(direction)
    across = d @ np.array([-direction[1], direction[0]])
    between = (np.abs(across) < reach) & (points[:, 2] >= z_low) & (points[:, 2] < z_high)
    if not between.any():
        return 0.0
    return float(2 * np.percentile(np.abs(along[between]), 98))


def goal_mode(goal, aspect: float) -> str:
    """linear for an elongated goal, radial otherwise."""
    xy = np.asarray(goal)[:, :2]
    eig = np.linalg.eigvalsh(np.cov((xy - xy.mean(0)).T))
    return "linear" if math.sqrt(eig[1] / max(eig[0], 1e-12)) > aspect else "radial"


class HeuristicPolicy:
    num_points = None       # uses every point

    def __init__(self, mode: str = "auto", cell: CellConfig | None = None,
                 constants: HeuristicConstants | None = None):
        if mode not in MODES:
            raise ValueError(f"heuristic mode must be one of {MODES}, got {mode!r}")
        self.mode = mode
        self.name = f"heuristic:{mode}"
        cell = cell or load_cell()
        self.k = constants or HeuristicConstants()
        lo, hi = cell.workspace.width
        self.width_limits = (max(lo, self.k.min_width), hi)
        self.z_limits = tuple(cell.workspace.z)
        self.floor_z = cell.stage.top_z
        self.pad_half = cell.gripper.pad_height / 2
        self.pad_reach = cell.gripper.pad_width / 2      # along the fingers

    def predict(self, state, goal, previous=None, seed: int = 0) -> Prediction:
        t0 = time.perf_counter()
        state, goal = np.asarray(state, np.float64), np.asarray(goal, np.float64)
        centre = state[:, :2].mean(axis=0)
        k = self.k
        mode = goal_mode(goal, k.line_aspect) if self.mode == "auto" else self.mode
        if mode == "radial":
            bands = height_bands(state, goal, self.floor_z, k.layers)
            segments = sector_excess(state, goal, centre, k.sectors, bands) or \
                sector_excess(state, goal, centre, k.sectors)
            if not segments:            # no sector pair holds both clouds: nothing to compare
                return Prediction(np.zeros((0, 5)), True, np.zeros((0, 6)),
                                  time.perf_counter() - t0)
            best = max(segments, key=lambda s: abs(s.excess))
            # along the bisector where the clay reaches too far, across it where too short
            yaw = best.where if best.excess > 0 else best.where + math.pi / 2
            x, y = centre
            z = best.z_low + self.pad_half + k.pad_clearance
            excess = abs(best.excess)
            now = extent_along(state, centre, (math.cos(yaw), math.sin(yaw)), self.pad_reach,
                               best.z_low, best.z_high)
        else:
            best = max(slice_excess(state, goal, centre, k.slices), key=lambda s: s.excess)
            x, y, yaw = best.where, centre[1], math.pi / 2       # closing along y
            z = -np.inf                                          # the lowest squeeze
            excess = best.excess
            now = extent_along(state, (x, y), (0.0, 1.0), self.pad_reach)
        z = float(np.clip(z, *self.z_limits))
        width = float(np.clip(now - k.width_gain * excess, *self.width_limits))
        done = excess < k.done_excess
        grasp = np.array([[x, y, z, wrap_yaw(yaw), width]])
        chunk = np.column_stack([grasp, [1.0 if done else -1.0]])
        return Prediction(grasp if not done else grasp[:0], done, chunk,
                          time.perf_counter() - t0)
