"""A trained policy (diffusion or ACT) from a checkpoint directory, behind the Predictor
interface of prediction.py: clouds resampled to the model's points, the previous grasp
normalised, a chunk sampled and denormalised, split at the stop token."""
from __future__ import annotations

import time

import numpy as np
import torch

from .checkpoint import load_checkpoint
from .prediction import Prediction, resample, split_chunk


class CheckpointPredictor:
    def __init__(self, checkpoint, device="cpu", sampler: str | None = None,
                 steps: int | None = None, bf16: bool = False):
        self.policy, self.meta = load_checkpoint(checkpoint, device)
        self.name = f"{self.policy.cfg.kind}:{self.policy.cfg.name}"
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
