"""A trained policy (diffusion or ACT) from a checkpoint directory, behind the Predictor
interface of sculpt_core.prediction: clouds resampled to the model's points, the previous
grasp normalised, a chunk sampled and denormalised, split at the stop token.

How it samples is the checkpoint config's, with a spec's overrides (``sampler``, ``steps``,
``consensus``, ``pick``) validated by the config of its kind (``PolicyConfig.sampling``).
``consensus=K`` samples K chunks in one batch and executes the one in the densest mode: least
summed distance to its (K - 1) // 2 nearest others, in the model's normalised action space.
Not the medoid (least distance to all others): between two modes of a multimodal expert that
is the in-between sample (measured worse than one sample: docs/eval/levers.md).
``pick=mode_mean`` executes the mean of that chunk and those nearest others that lie in its
mode (densest_mode) instead; ``densest`` (default) executes the chunk itself. ``refine=T``
(diffusion) then re-noises the executed chunk to step T and denoises it with ``refine_steps``
DDIM passes of the noise net (NoiseSchedule.refine).
``check_stop=K`` (diffusion): a chunk that stops is sampled again by DDPM over every train step
(``check_steps=S``: S DDIM steps) with consensus K, each chunk its own resampling, and that
answer is returned. A few-step sampler's one-pass map can call a shape done that the full chain
goes on sculpting (docs/eval/levers.md); the stop comes once an episode (again each time the
check goes on), so the slower sampler runs for those answers alone.
"""
from __future__ import annotations

import copy
import time

import numpy as np
import torch

from sculpt_core.prediction import Prediction, resample, split_chunk

from .checkpoint import load_checkpoint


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


class CheckpointPredictor:
    def __init__(self, checkpoint, device="cpu", sampler: str | None = None,
                 steps: int | None = None, bf16: bool = False, consensus: int | None = None,
                 pick: str = "densest", latent: str | None = None,
                 resample: str | None = None, refine: int | None = None,
                 refine_steps: int | None = None, check_stop: int | None = None,
                 check_steps: int | None = None):
        self.policy, self.meta = load_checkpoint(checkpoint, device)
        cfg = self.policy.cfg
        self.name = f"{cfg.kind}:{cfg.name}"
        self.device = torch.device(device)
        self.sampling = cfg.sampling(sampler, steps, consensus, pick, latent, resample, refine,
                                     refine_steps, check_stop, check_steps,
                                     where=str(checkpoint))
        self.bf16 = bf16
        self.num_points = cfg.num_points

    def with_sampling(self, **overrides) -> "CheckpointPredictor":
        """This checkpoint sampling otherwise (``sampler``, ``steps``, ``consensus``, ``pick``,
        ``latent``, ``resample``, ``refine``, ``refine_steps``, ``check_stop``, ``check_steps``
        over its config's; the loaded model shared, the options validated)."""
        other = copy.copy(self)
        other.sampling = self.policy.cfg.sampling(**overrides, where=self.name)
        return other

    @property
    def consensus(self) -> int:
        return self.sampling.consensus

    @property
    def sampler_name(self) -> str:
        """What runs: 'ddim-10', 'ddpm-100', or the kind for one that does not denoise ('act',
        'act prior latent')."""
        if self.sampling.sampler:
            return self.sampling.name
        return self.policy.cfg.kind + (" prior latent" if self.sampling.latent == "prior" else "")

    @torch.no_grad()
    def predict(self, state, goal, previous=None, seed: int = 0) -> Prediction:
        t0 = time.perf_counter()
        rng = np.random.default_rng(seed if seed else None)
        gen = torch.Generator().manual_seed(int(seed) if seed else int(rng.integers(1 << 62)))
        k = self.sampling.consensus
        clouds = 1 if self.sampling.resample == "once" else k      # resamplings encoded
        s = torch.from_numpy(np.stack([resample(state, self.num_points, rng)
                                       for _ in range(clouds)])).to(self.device)
        g = torch.from_numpy(np.stack([resample(goal, self.num_points, rng)
                                       for _ in range(clouds)])).to(self.device)
        prev = torch.from_numpy(self.policy.normalise_previous(previous).astype(np.float32))
        options = {"latent": "prior"} if self.sampling.latent == "prior" else {}   # ACT's
        if self.sampling.refine:                                                    # diffusion's
            options["return_obs"] = True
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16):
            out = self.policy.sample(s, g, prev[None].expand(clouds, -1).to(self.device), gen,
                                     self.sampling.sampler, self.sampling.steps,
                                     copies=k // clouds, **options)
            if self.sampling.refine:
                out, obs = out
            mode = densest_mode(out) if k > 1 else torch.zeros(1, dtype=torch.long)
            best = out[mode].mean(dim=0) if self.sampling.pick == "mode_mean" else out[mode[0]]
            if self.sampling.refine:
                best = self.policy.refine(best[None], obs[mode[:1]], self.sampling.refine,
                                          gen, self.sampling.refine_steps)[0]
        chunk = self.policy.normalizer.denormalize(best.float().cpu().numpy().astype(np.float64))
        chunk[:, 5] = best[:, 5].float().cpu().numpy()
        grasps, done = split_chunk(chunk)
        if done and self.sampling.check_stop:
            steps = self.sampling.check_steps
            full = self.with_sampling(sampler="ddim" if steps else "ddpm", steps=steps or None,
                                      consensus=self.sampling.check_stop,
                                      resample="each").predict(state, goal, previous, seed)
            return Prediction(full.grasps, full.done, full.chunk, time.perf_counter() - t0)
        return Prediction(grasps, done, chunk, time.perf_counter() - t0)
