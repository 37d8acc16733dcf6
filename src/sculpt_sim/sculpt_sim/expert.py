"""Scripted expert: sculpts 'x', 'line' and 'cone' from the default block in the simulator.

Each shape has a canonical plan (below, relative to the stage centre c and stage top t). A
demonstration randomises it the way human demos vary (the paper stresses their multimodality):
the order of grasps within each stage of the plan is shuffled, whole plans are mirrored or
rotated where the shape is symmetric, and every grasp is jittered (+-2 mm, +-3 deg, +-1.5 mm
width). The goals in config/goals/ are the canonical plans' final states seen through the
virtual cameras and the fusion pipeline (scripts: `sculpt-gen-demos --make-goals`).
"""
from __future__ import annotations

import math

import numpy as np

from sculpt_msgs_py.conventions import wrap_yaw

SHAPES = ("x", "line", "cone")
PAD_BOTTOM_CLEARANCE = 0.017    # z of a low squeeze: pad bottom 2 mm above the stage top


def canonical_plan(shape: str, centre, top: float) -> list[list[list[float]]]:
    """Stages of grasps [x, y, z, yaw, width]; grasps within a stage may be reordered."""
    cx, cy = centre
    z0 = top + PAD_BOTTOM_CLEARANCE
    d45 = math.pi / 4
    if shape == "line":      # a bar along x: squeeze across y along it, then again narrower
        xs = (-0.03, -0.01, 0.01, 0.03)
        return [[[cx + dx, cy, z0, math.pi / 2, 0.032] for dx in xs],
                [[cx + dx, cy, z0, math.pi / 2, 0.022] for dx in (-0.02, 0.0, 0.02)]]
    if shape == "x":         # two diagonal bars through the centre, then pinch the arms
        arms = []
        for ang in (d45, 3 * d45, 5 * d45, 7 * d45):
            ax, ay = 0.03 * math.cos(ang), 0.03 * math.sin(ang)
            arms.append([cx + ax, cy + ay, z0, ang + math.pi / 2, 0.02])
        return [[[cx, cy, z0, d45, 0.04], [cx, cy, z0, -d45, 0.04]],
                [[cx, cy, z0, d45, 0.026], [cx, cy, z0, -d45, 0.026]],
                arms]
    if shape == "cone":      # rings of squeezes, narrower and higher
        rings = []
        for level, (dz, width) in enumerate(((0.0, 0.062), (0.012, 0.046), (0.024, 0.03))):
            rings.append([[cx, cy, z0 + dz, k * d45, width] for k in range(4)])
        return rings
    raise ValueError(f"unknown shape {shape!r}; one of {SHAPES}")


def demonstration(shape: str, centre, top: float, rng: np.random.Generator | None,
                  jitter: bool = True) -> np.ndarray:
    """(K, 5) grasps of one demonstration; rng=None gives the canonical plan."""
    stages = canonical_plan(shape, centre, top)
    grasps = []
    for stage in stages:
        order = rng.permutation(len(stage)) if rng is not None else range(len(stage))
        grasps += [stage[i] for i in order]
    g = np.array(grasps, dtype=np.float64)
    if rng is None:
        return g
    cx, cy = centre
    if shape == "line" and rng.random() < 0.5:
        g[:, 0] = 2 * cx - g[:, 0]               # run along the bar the other way
    if shape == "cone":
        offset = rng.integers(4) * math.pi / 4   # start the rings at another face
        g[:, 3] += offset
    if jitter:
        g[:, :2] += rng.uniform(-0.002, 0.002, (len(g), 2))
        g[:, 3] += np.radians(rng.uniform(-3, 3, len(g)))
        g[:, 4] += rng.uniform(-0.0015, 0.0015, len(g))
    # The gripper is symmetric under a half turn: either yaw of the pair is a valid demo.
    g[:, 3] = wrap_yaw(g[:, 3])
    return g
