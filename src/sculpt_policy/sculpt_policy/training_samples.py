"""Training samples from demonstrations, with the paper's rotation augmentation.

A sample: (state_j, goal, previous action a_{j-1} (the authors' home pose at j = 0), chunk a_j
.. a_{j+H-1}), at a random start step j, rotated by a random whole degree about the vertical
axis through the stage centre: state, goal and actions together (xy rotated, yaw offset and
wrapped with the gripper's half-turn symmetry).

Chunks past the last grasp are padded with the last action and the stop flag +1 (the reference
code never trains its stop token). 360 draws x steps of each demo, drawn on the fly.

``rotation_deg``: the largest rotation drawn (180: any whole degree, the paper's; R < 180: the
whole degrees in [-R, R]; 0: none, the draws then differ only in the points drawn). Turning
state and goal together teaches grasps relative to the goal's orientation, which the policy must
then read from the goal cloud; our goals are fixed files. Measured (docs/eval/levers.md): with
R 0 the first grasps' widths follow the goal, which with 180 they did not for 'line'.

``final_state``: also train on each demo's finished state (j = K, after the last grasp) with a
chunk of nothing but stop flags. Without it the finished shape is never an input, so the stop
token only ever appears behind grasps still to make: measured on held-out demos, the policy then
predicts more grasps at every finished state (8 of 8 samples, all shapes).
"""
from __future__ import annotations

import math

import numpy as np
import torch

from sculpt_core.conventions import wrap_yaw

from .conditioning import normalise_previous
from sculpt_core.prediction import resample


def rotate_about(points: np.ndarray, centre_xy, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    out = np.array(points, dtype=np.float32, copy=True)
    dx, dy = out[..., 0] - centre_xy[0], out[..., 1] - centre_xy[1]
    out[..., 0] = centre_xy[0] + c * dx - s * dy
    out[..., 1] = centre_xy[1] + s * dx + c * dy
    return out


def rotate_actions(actions: np.ndarray, centre_xy, angle: float) -> np.ndarray:
    out = np.array(actions, dtype=np.float64, copy=True)
    out[..., :2] = rotate_about(out[..., :3], centre_xy, angle)[..., :2]
    out[..., 3] = wrap_yaw(out[..., 3] + angle)
    return out


def chunk_with_stop(actions: np.ndarray, start: int, horizon: int) -> np.ndarray:
    """(H, 6): actions from ``start``, padded with the last action, stop flag -1 / +1."""
    k = len(actions)
    idx = np.minimum(np.arange(start, start + horizon), k - 1)
    flags = np.where(np.arange(start, start + horizon) < k, -1.0, 1.0)
    return np.column_stack([actions[idx], flags])


def rotation_angles_deg(rotation_deg: int) -> np.ndarray:
    """The whole degrees the augmentation turns by: any (180) or those in [-R, R]."""
    if not 0 <= rotation_deg <= 180 or int(rotation_deg) != rotation_deg:
        raise ValueError(f"rotation_deg must be a whole number in 0..180, got {rotation_deg!r}")
    r = int(rotation_deg)
    return np.arange(360) if r == 180 else np.arange(-r, r + 1)


def all_action_rows(demos, centre_xy, rotation_deg: int = 180) -> np.ndarray:
    """Every action (with both stop flags) under every rotation the augmentation draws: for
    fitting the normaliser to the range the augmented data covers."""
    rows = []
    for d in demos:
        for deg in rotation_angles_deg(rotation_deg):
            r = rotate_actions(d.actions, centre_xy, math.radians(deg))
            rows.append(np.column_stack([r, -np.ones(len(r))]))
    rows = np.concatenate(rows)
    return np.concatenate([rows, np.column_stack([rows[:, :5], np.ones(len(rows))])])


class DemoDataset(torch.utils.data.Dataset):
    """Indexes (demo, step, draw); ``length`` is 360 x steps summed over demos."""

    def __init__(self, demos, normalizer, horizon: int, num_points: int, centre_xy,
                 augment: bool = True, seed: int = 0, first_previous: str = "home",
                 final_state: bool = False, rotation_deg: int = 180):
        self.demos = demos
        self.first_previous = first_previous     # step 0's previous action (conditioning.py)
        self.normalizer = normalizer
        self.horizon, self.num_points = horizon, num_points
        self.centre_xy = np.asarray(centre_xy, np.float64)
        self.augment = augment
        last = 1 if final_state else 0          # j = K: the finished state, all stop flags
        self.index = [(i, j) for i, d in enumerate(demos) for j in range(len(d.actions) + last)]
        # Every (demo, step) has 360 draws (other points each); draw k turns it by angles[k % n].
        self.angles = rotation_angles_deg(rotation_deg)
        self.rotations = 360 if augment else 1
        self.seed = seed

    def __len__(self):
        return len(self.index) * self.rotations

    def __getitem__(self, item):
        pair, deg = divmod(item, self.rotations)
        i, j = self.index[pair]
        demo = self.demos[i]
        rng = np.random.default_rng((self.seed, item))
        angle = math.radians(self.angles[deg % len(self.angles)]) if self.augment else 0.0
        state = resample(demo.states[j], self.num_points, rng)
        goal = resample(demo.goal, self.num_points, rng)
        state = rotate_about(state, self.centre_xy, angle)
        goal = rotate_about(goal, self.centre_xy, angle)
        actions = rotate_actions(demo.actions, self.centre_xy, angle)
        raw = chunk_with_stop(actions, j, self.horizon)
        chunk = self.normalizer.normalize(raw)
        chunk[:, 5] = raw[:, 5]           # the stop flag stays exactly -1 / +1
        # Step 0 conditions on the (unrotated) home pose, as the authors' dataset.py does.
        prev = normalise_previous(self.normalizer, actions[j - 1] if j else None,
                                  self.first_previous)
        return (torch.from_numpy(state), torch.from_numpy(goal),
                torch.from_numpy(prev.astype(np.float32)),
                torch.from_numpy(chunk.astype(np.float32)))

