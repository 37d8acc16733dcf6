"""A trained policy (diffusion or ACT) from a checkpoint directory, behind the Predictor
interface of prediction.py: clouds resampled to the model's points, the previous grasp
normalised, a chunk sampled and denormalised, split at the stop token. ``sampler``/``steps``
override the checkpoint's config (validated here, where the train steps are known).
``consensus=K`` (default: the config's ``consensus``, validated with the config) samples K
chunks in one batch and executes the one in the densest mode: least summed distance to its
(K - 1) // 2 nearest others, in the model's normalised action space.
Not the medoid (least distance to all others): between two modes of a multimodal expert that
is the in-between sample (measured worse than one sample: docs/eval/levers.md).
``pick=mode_mean`` executes the mean of that chunk and those nearest others that lie in its
mode (densest_mode) instead: the mean stays in the mode and its sampling noise shrinks;
``densest`` (default) executes the chunk itself."""
from __future__ import annotations

import time

import numpy as np
import torch

from .checkpoint import load_checkpoint
from .prediction import Prediction, resample, split_chunk


SAMPLERS = ("ddpm", "ddim")
CONSENSUS_PICKS = ("densest", "mode_mean")


def validate_sampler(cfg, sampler, steps, where) -> tuple:
    """(sampler, steps) overrides checked against the model: ValueError naming ``where``."""
    if sampler is None and steps is None:
        return None, None
    if cfg.kind != "diffusion":
        raise ValueError(f"{where}: the {cfg.kind} policy has no sampler (sampler/steps apply to "
                         f"diffusion checkpoints)")
    if sampler is not None and sampler not in SAMPLERS:
        raise ValueError(f"{where}: sampler must be one of {SAMPLERS}, got {sampler!r}")
    effective = sampler or cfg.sampler
    if steps is not None:
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ValueError(f"{where}: steps must be a whole number >= 1, got {steps!r}")
        if effective == "ddpm" and steps != cfg.train_steps:
            raise ValueError(f"{where}: ddpm runs all {cfg.train_steps} train steps; steps="
                             f"{steps} needs sampler=ddim")
        if effective == "ddim" and steps > cfg.train_steps:
            raise ValueError(f"{where}: ddim steps={steps} exceeds the model's "
                             f"{cfg.train_steps} train steps")
    return sampler, steps


def validate_consensus(cfg, consensus, where) -> int:
    if isinstance(consensus, bool) or not isinstance(consensus, int) or consensus < 1:
        raise ValueError(f"{where}: consensus must be a whole number >= 1, got {consensus!r}")
    if consensus > 1 and cfg.kind != "diffusion":
        raise ValueError(f"{where}: consensus needs a diffusion checkpoint (the {cfg.kind} "
                         f"policy decodes one chunk deterministically)")
    return consensus


def validate_pick(cfg, pick, where) -> str:
    if pick not in CONSENSUS_PICKS:
        raise ValueError(f"{where}: pick must be one of {CONSENSUS_PICKS}, got {pick!r}")
    if pick != "densest" and cfg.kind != "diffusion":
        raise ValueError(f"{where}: pick={pick} needs a diffusion checkpoint (consensus)")
    return pick


def densest_mode(chunks: torch.Tensor) -> torch.Tensor:
    """Indices into (K, H, D): first the chunk with the least summed distance to its
    (K - 1) // 2 nearest others (a member of the largest cluster), then those of them within
    twice their median distance to it: a sample between two modes is not one of them."""
    flat = chunks.reshape(chunks.shape[0], -1).float()
    neighbours = max(1, (len(flat) - 1) // 2)
    dist, order = torch.cdist(flat, flat).sort(dim=1)           # column 0: itself
    best = int(dist[:, 1:neighbours + 1].sum(dim=1).argmin())
    near = dist[best, 1:neighbours + 1]
    keep = near <= 2 * near.median()
    return torch.cat([order[best, :1], order[best, 1:neighbours + 1][keep]])


def densest_index(chunks: torch.Tensor) -> int:
    return int(densest_mode(chunks)[0])


class CheckpointPredictor:
    def __init__(self, checkpoint, device="cpu", sampler: str | None = None,
                 steps: int | None = None, bf16: bool = False, consensus: int | None = None,
                 pick: str = "densest"):
        self.policy, self.meta = load_checkpoint(checkpoint, device)
        self.name = f"{self.policy.cfg.kind}:{self.policy.cfg.name}"
        self.device = torch.device(device)
        self.sampler, self.steps = validate_sampler(self.policy.cfg, sampler, steps, checkpoint)
        self.bf16 = bf16
        self.consensus = self.policy.cfg.consensus if consensus is None else \
            validate_consensus(self.policy.cfg, consensus, checkpoint)
        self.pick = validate_pick(self.policy.cfg, pick, checkpoint)
        self.num_points = self.policy.cfg.num_points

    @property
    def sampler_name(self) -> str:
        """What runs by default: 'ddim-10', 'ddpm-100', or 'act' (no denoising)."""
        cfg = self.policy.cfg
        if cfg.kind != "diffusion":
            return cfg.kind
        sampler = self.sampler or cfg.sampler
        steps = cfg.train_steps if sampler == "ddpm" else (self.steps or cfg.inference_steps)
        return f"{sampler}-{steps}"

    @torch.no_grad()
    def predict(self, state, goal, previous=None, seed: int = 0,
                sampler: str | None = None, steps: int | None = None) -> Prediction:
        t0 = time.perf_counter()
        rng = np.random.default_rng(seed if seed else None)
        gen = torch.Generator().manual_seed(int(seed) if seed else int(rng.integers(1 << 62)))
        k = self.consensus
        s = torch.from_numpy(np.stack([resample(state, self.num_points, rng)
                                       for _ in range(k)])).to(self.device)
        g = torch.from_numpy(np.stack([resample(goal, self.num_points, rng)
                                       for _ in range(k)])).to(self.device)
        prev = torch.from_numpy(self.policy.normalise_previous(previous).astype(np.float32))
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16):
            out = self.policy.sample(s, g, prev[None].expand(k, -1).to(self.device), gen,
                                     sampler or self.sampler, steps or self.steps)
        if k == 1:
            best = out[0]
        elif self.pick == "mode_mean":
            best = out[densest_mode(out)].mean(dim=0)
        else:
            best = out[densest_index(out)]
        chunk = self.policy.normalizer.denormalize(best.float().cpu().numpy().astype(np.float64))
        chunk[:, 5] = best[:, 5].float().cpu().numpy()
        grasps, done = split_chunk(chunk)
        return Prediction(grasps, done, chunk, time.perf_counter() - t0)
