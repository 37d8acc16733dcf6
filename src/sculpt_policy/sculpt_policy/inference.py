"""The policy interface shared by the diffusion policy and the baselines.

``predict(state, goal, previous, seed) -> Prediction``: clouds are (N, 3) arrays in the base
frame (any N >= 64; resampled to the model's size), ``previous`` the last executed grasp
(5-vector) or None. Grasps come back in execution order, in metres and radians.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from sculpt_msgs_py.grasp import wrap_yaw

from .checkpoint import load_checkpoint


@dataclass
class Prediction:
    grasps: np.ndarray        # (K, 5): the chunk's grasps before the stop token
    done: bool                # the stop token: the policy judges the clay finished
    chunk: np.ndarray         # (H, 6) the whole denormalised chunk (for logging)
    inference_time: float     # seconds


def resample(cloud: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Exactly n points: uniform without replacement, or with replacement if fewer."""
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


class DiffusionPredictor:
    name = "diffusion"

    def __init__(self, checkpoint, device="cpu", sampler: str | None = None,
                 steps: int | None = None, bf16: bool = False):
        self.policy, self.meta = load_checkpoint(checkpoint, device)
        self.device = torch.device(device)
        self.sampler, self.steps, self.bf16 = sampler, steps, bf16
        self.num_points = self.policy.cfg.num_points

    @torch.no_grad()
    def predict(self, state, goal, previous=None, seed: int = 0,
                sampler: str | None = None, steps: int | None = None) -> Prediction:
        t0 = time.perf_counter()
        rng = np.random.default_rng(seed if seed else None)
        gen = torch.Generator().manual_seed(int(seed) if seed else int(rng.integers(1 << 62)))
        s = torch.from_numpy(resample(state, self.num_points, rng))[None].to(self.device)
        g = torch.from_numpy(resample(goal, self.num_points, rng))[None].to(self.device)
        prev = torch.from_numpy(self.policy.normalise_previous(previous).astype(np.float32))
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16):
            out = self.policy.sample(s, g, prev[None].to(self.device), gen,
                                     sampler or self.sampler, steps or self.steps)
        chunk = self.policy.normalizer.denormalize(out[0].float().cpu().numpy().astype(np.float64))
        chunk[:, 5] = out[0, :, 5].float().cpu().numpy()
        grasps, done = split_chunk(chunk)
        return Prediction(grasps, done, chunk, time.perf_counter() - t0)
