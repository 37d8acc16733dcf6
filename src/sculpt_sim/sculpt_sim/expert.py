"""Scripted expert: sculpts 'x', 'line' and 'cone' from the default block in the simulator.

Each shape has a canonical plan (below, relative to the stage centre c and stage top t). A
demonstration randomises it the way human demos vary (the paper stresses their multimodality),
as far as the faithful (MPM) clay lets the result stay one shape. Clay is path dependent;
measured on it (CD of the final shape to the canonical plan's, cameras; noise floor 0.0033,
another particle draw of the same plan 0.0043):
- X: the order of the two diagonal squeezes 0.005-0.007, the order of the four arm pinches
  0.010-0.012 (a second, fixed pass over the arms does not undo it: 0.009);
- all shapes: +-2 mm, +-3 deg, +-1.5 mm jitter 0.005-0.007 on its own.
So (SHUFFLED, FINISH, JITTER): the stages whose order is shuffled, an optional last pass in
canonical order, and a small jitter; the line is never mirrored and the cone always starts at
the same face (either would put the final ridge elsewhere). The goals in config/goals/ are the
medoids of such demonstrations (`sculpt-gen-demos --make-goals`).

UNSEEN_SHAPES ('t', 'l') are goals no demonstration shows (never generated as training data):
new plans from the Line's squeezes across a bar and the X's narrow pinches, to measure what a
policy does with a goal it was never shown (`sculpt-gen-demos --make-goals --shapes t l`).
"""
from __future__ import annotations

import math

import numpy as np

from sculpt_core.conventions import wrap_yaw
from sculpt_core.prediction import Prediction

SHAPES = ("x", "line", "cone")             # the demonstrated (training) shapes
UNSEEN_SHAPES = ("t", "l")                 # goals only: never in a dataset
PAD_BOTTOM_CLEARANCE = 0.017    # z of a low squeeze: pad bottom 2 mm above the stage top
SHUFFLED = {"x": (0, 1), "line": (0, 1), "cone": (0, 1)}   # stages whose order varies
FINISH = {"line": True}    # the last stage once more, in canonical order
JITTER = {"xy": 0.0005, "yaw_deg": 0.75, "width": 0.0004}    # +- uniform, per grasp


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
    if shape == "t":         # a bar along x across the top (+y), a stem along y below it
        return [[[cx + dx, cy + 0.02, z0, math.pi / 2, 0.026] for dx in (-0.025, 0.0, 0.025)],
                [[cx, cy + dy, z0, 0.0, 0.022] for dy in (-0.025, -0.005)]]
    if shape == "l":         # a stem along y on the -x side, a foot along x on the -y side
        return [[[cx - 0.02, cy + dy, z0, 0.0, 0.026] for dy in (0.025, 0.005)],
                [[cx + dx, cy - 0.02, z0, math.pi / 2, 0.026] for dx in (-0.01, 0.015)]]
    raise ValueError(f"unknown shape {shape!r}; one of {SHAPES + UNSEEN_SHAPES}")


def demonstration(shape: str, centre, top: float, rng: np.random.Generator | None,
                  jitter: bool = True, fixed_order: bool = False) -> np.ndarray:
    """(K, 5) grasps of one demonstration; rng=None gives the canonical plan. ``fixed_order``:
    every stage in canonical order (jitter only), to measure what the orderings cost a policy:
    X's shuffled diagonals start at +45 or -45 deg, and policies sample between the two."""
    stages = canonical_plan(shape, centre, top)
    grasps = []
    for k, stage in enumerate(stages):
        shuffle = rng is not None and not fixed_order and k in SHUFFLED.get(shape, ())
        order = rng.permutation(len(stage)) if shuffle else range(len(stage))
        grasps += [stage[i] for i in order]
    if FINISH.get(shape):
        grasps += stages[-1]
    g = np.array(grasps, dtype=np.float64)
    if rng is None:
        return g
    if jitter:
        g[:, :2] += rng.uniform(-JITTER["xy"], JITTER["xy"], (len(g), 2))
        g[:, 3] += np.radians(rng.uniform(-JITTER["yaw_deg"], JITTER["yaw_deg"], len(g)))
        g[:, 4] += rng.uniform(-JITTER["width"], JITTER["width"], len(g))
    # The gripper is symmetric under a half turn: either yaw of the pair is a valid demo.
    g[:, 3] = wrap_yaw(g[:, 3])
    return g


class ScriptedExpert:
    """The expert as a Predictor (sculpt_core.prediction), to score it as the policies are
    scored (sculpt-eval's spec ``expert:<shape>``, e.g. on a goal no demonstration shows): the
    first call of an episode (no previous grasp) answers a whole randomised demonstration of
    ``shape``, drawn from the call's seed; every later call answers done. Open loop, as the
    demonstrations were made."""

    num_points = None

    def __init__(self, shape: str, centre, top: float):
        canonical_plan(shape, centre, top)         # ValueError for an unknown shape
        self.shape, self.centre, self.top = shape, centre, top
        self.name = f"expert:{shape}"

    def predict(self, state, goal, previous=None, seed: int = 0) -> Prediction:
        if previous is not None:
            return Prediction(np.zeros((0, 5)), True, np.zeros((0, 6)), 0.0)
        grasps = demonstration(self.shape, self.centre, self.top, np.random.default_rng(seed))
        chunk = np.column_stack([grasps, -np.ones(len(grasps))])
        return Prediction(grasps, False, chunk, 0.0)
