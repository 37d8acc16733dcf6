"""VINN baseline (Pari et al. 2021) on the point-cloud latents: nearest neighbours of
(encode(state), encode(goal)) among the training demonstrations' states, few neighbours
(the paper limited k: averaging two grasps gives a third, different grasp), weighted by
exp(-distance / temperature).

The encoder is a trained policy's PointBERT (its checkpoint); the database holds every state of
every Train demo under rotations in ROTATION_STEP_DEG steps (state, goal and action rotated
together, as in training). A demo's final state is labelled "stop": when the stop label
carries most of the neighbours' weight the policy reports done.
"""
from __future__ import annotations

import math
import time

import numpy as np

from sculpt_core.cell_config import load_cell
from sculpt_core.conventions import mean_grasp

from ..checkpoint import load_checkpoint
from ..conditioning import embed_clouds
from sculpt_core.demo_files import read_demos
from sculpt_core.prediction import Prediction
from ..training_samples import rotate_about, rotate_actions

ROTATION_STEP_DEG = 15


class VINNPolicy:
    def __init__(self, checkpoint, data_dir, k: int = 3, temperature: float = 1.0,
                 centre_xy=None, shapes=None, batch: int = 64):
        self.name = "vinn"
        policy, _ = load_checkpoint(checkpoint)
        self.policy, self.cfg = policy.eval(), policy.cfg
        self.num_points = self.cfg.num_points
        if centre_xy is None:       # rotations about the stage axis, as in training
            centre_xy = load_cell().stage.centre
        self.k, self.temperature = k, temperature
        self.rng = np.random.default_rng(0)
        keys, actions = [], []
        pairs = []
        for demo in read_demos(data_dir, shapes=shapes, splits=("Train",)):
            for deg in range(0, 360, ROTATION_STEP_DEG):
                a = math.radians(deg)
                goal = rotate_about(demo.goal, centre_xy, a)
                acts = rotate_actions(demo.actions, centre_xy, a)
                for j, state in enumerate(demo.states):
                    pairs.append((rotate_about(state, centre_xy, a), goal))
                    actions.append(acts[j] if j < len(acts) else np.full(5, np.nan))
        for i in range(0, len(pairs), batch):
            chunk = pairs[i:i + batch]
            keys.append(self._embed([s for s, _ in chunk], [g for _, g in chunk], self.rng))
        self.keys = np.concatenate(keys)
        self.actions = np.array(actions)      # NaN rows: "stop"

    def _embed(self, states, goals, rng) -> np.ndarray:
        zs, zg = embed_clouds(self.policy, states, goals, rng)
        return np.concatenate([zs, zg], -1)

    def predict(self, state, goal, previous=None, seed: int = 0) -> Prediction:
        """The query's clouds are resampled with ``seed`` (0: unseeded), as the diffusion
        policy's: a seeded episode gets the same answers in any process."""
        t0 = time.perf_counter()
        q = self._embed([state], [goal], np.random.default_rng(seed if seed else None))[0]
        d = np.linalg.norm(self.keys - q, axis=1)
        idx = np.argsort(d)[: self.k]
        w = np.exp(-(d[idx] - d[idx].min()) / self.temperature)
        w /= w.sum()
        stop = np.isnan(self.actions[idx, 0])
        if w[stop].sum() > 0.5:
            return Prediction(np.zeros((0, 5)), True, np.zeros((0, 6)),
                              time.perf_counter() - t0)
        mean = mean_grasp(self.actions[idx[~stop]], w[~stop])     # yaw on the half-turn circle
        return Prediction(mean[None], False, np.append(mean, -1.0)[None],
                          time.perf_counter() - t0)
