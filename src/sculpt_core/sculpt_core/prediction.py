"""What every policy answers, torch-free: the loop, the ROS nodes and the baselines import this
without loading a model.

``predictor.predict(state, goal, previous, seed) -> Prediction``: clouds are (N, 3) arrays in
the base frame (any N >= 64; a learned policy resamples them to its ``num_points``),
``previous`` is the last executed grasp (5-vector) or None. Grasps come back in execution
order, in metres and radians (sculpt_core.conventions).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from sculpt_core.conventions import wrap_yaw


@dataclass
class Prediction:
    grasps: np.ndarray        # (K, 5): the chunk's grasps before the stop token
    done: bool                # the stop token: the policy judges the clay finished
    chunk: np.ndarray         # (H, 6) the whole denormalised chunk (for logging)
    inference_time: float     # seconds


class Predictor(Protocol):
    name: str
    num_points: int | None    # points it samples from each cloud (None: uses them all)

    def predict(self, state, goal, previous=None, seed: int = 0) -> Prediction: ...


def resample(cloud: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Exactly n points as float32: uniform without replacement, or with if fewer."""
    cloud = np.asarray(cloud, np.float32)
    if len(cloud) == n:
        return cloud
    return cloud[rng.choice(len(cloud), n, replace=len(cloud) < n)]


def split_chunk(chunk: np.ndarray) -> tuple[np.ndarray, bool]:
    """Grasps up to the first stop flag (> 0); done when a stop flag appears in the chunk."""
    stops = np.flatnonzero(chunk[:, 5] > 0)
    k = int(stops[0]) if stops.size else len(chunk)
    grasps = chunk[:k, :5].copy()
    grasps[:, 3] = wrap_yaw(grasps[:, 3])
    return grasps, bool(stops.size)
