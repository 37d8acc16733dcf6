"""ACT's temporal ensembling (Zhao et al. 2023, Sec. 3.3) around any chunk predictor.

The policy is asked at every step; each answer is a chunk of H grasps for this step and the
H - 1 after it. The grasp executed at step t is the weighted mean of every chunk's prediction
for t, weights exp(-m * i) with i = 0 for the oldest prediction (the original's order: older
predictions weigh more for m > 0; m = 0 is the plain mean; the original uses m = 0.01). The stop
flag is averaged with them: the ensemble stops where the mean flag is > 0. One grasp is
answered per call, so a loop executes it and asks again.

One ensemble follows one episode at a time (policy_server answers under a lock). An episode
starts with a call without a previous grasp, and a previous grasp that is not the
one this ensemble answered last (another client, a grasp the loop changed) starts one too: a
chunk is only a plan for the episode that asked for it. The yaw is averaged on the gripper's
half-turn circle (sculpt_core.conventions.mean_grasp, as VINN's): +89 and -89 deg are one
grasp, and their plain mean, 0 deg, another one.
"""
from __future__ import annotations

import time

import numpy as np

from sculpt_core.conventions import mean_grasp
from sculpt_core.prediction import Prediction, split_chunk


class TemporalEnsemble:
    def __init__(self, predictor, decay: float):
        if not np.isfinite(decay) or decay < 0:
            raise ValueError(f"temporal ensembling decay must be >= 0, got {decay!r}")
        self.inner, self.decay = predictor, float(decay)
        self.name = f"{predictor.name}+ensemble({decay:g})"
        self.num_points = getattr(predictor, "num_points", None)
        self.chunks: list[tuple[int, np.ndarray]] = []     # (step asked at, chunk)
        self.step = 0
        self.answered = None

    def __getattr__(self, name):           # sampler_name, consensus, ... of the wrapped one
        if name == "inner":                # not set yet (a copy being made)
            raise AttributeError(name)
        return getattr(self.inner, name)

    def reset(self) -> None:
        self.chunks, self.step, self.answered = [], 0, None

    def predict(self, state, goal, previous=None, seed: int = 0) -> Prediction:
        t0 = time.perf_counter()
        if previous is None or self.answered is None or \
                not np.allclose(np.asarray(previous, float), self.answered, atol=1e-4):
            self.reset()
        pred = self.inner.predict(state, goal, previous, seed=seed)
        self.chunks.append((self.step, np.asarray(pred.chunk, np.float64)))
        horizon = len(self.chunks[-1][1])
        self.chunks = [(t, c) for t, c in self.chunks if self.step - t < horizon]
        rows = np.array([c[self.step - t] for t, c in self.chunks])      # oldest first
        weights = np.exp(-self.decay * np.arange(len(rows)))
        row = mean_grasp(rows, weights)
        grasps, done = split_chunk(row[None])
        if len(grasps):
            self.answered = grasps[0].copy()
            self.step += 1
        return Prediction(grasps, done, row[None], time.perf_counter() - t0)
