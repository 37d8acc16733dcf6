"""SculptDiff: goal-conditioned point-cloud diffusion policy.

Observation O = cat(encode(state), previous action (normalised, 6 dims with stop flag),
encode(goal)), one encoder shared by state and goal (or the goal's own: ``goal_encoder``),
fine-tuned end to end (clouds normalised as in conditioning.py). A 1D conditional U-Net
predicts the noise of a chunk of H actions of 6 dims (x, y, z, yaw, width, stop flag +-1).
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ...conditioning import encode_clouds, make_encoder, make_goal_encoder, normalise_previous
from ...normalizer import MinMaxNormalizer
from ..configuration import ACTION_DIM
from .configuration import DiffusionConfig
from .schedule import NoiseSchedule
from .unet import ConditionalUnet1D


class SculptDiffPolicy(nn.Module):
    def __init__(self, cfg: DiffusionConfig, normalizer: MinMaxNormalizer):
        super().__init__()
        self.cfg = cfg
        self.normalizer = normalizer
        self.encoder = make_encoder(cfg)
        self.goal_encoder = make_goal_encoder(cfg)
        cond_dim = 2 * cfg.cloud_latent_dim + ACTION_DIM
        self.noise_net = ConditionalUnet1D(ACTION_DIM, cond_dim, cfg.down_dims, cfg.kernel_size,
                                           cfg.n_groups, cfg.step_embed_dim)
        # The distilled consistency net (sculpt_policy.distill): the noise net's shape, its
        # output read through the same x0 formula; the noise net stays for ddpm / ddim.
        self.consistency_net = ConditionalUnet1D(
            ACTION_DIM, cond_dim, cfg.down_dims, cfg.kernel_size, cfg.n_groups,
            cfg.step_embed_dim) if cfg.consistency else None
        self.schedule = NoiseSchedule(cfg.train_steps)

    def observation(self, state, goal, prev_norm):
        zs, zg = encode_clouds(self.encoder, self.goal_encoder, state, goal, self.cfg.cloud_scale)
        return torch.cat([zs, prev_norm.to(zs.dtype), zg], dim=-1)

    def loss(self, state, goal, prev_norm, actions_norm, generator=None) -> torch.Tensor:
        """Epsilon-prediction MSE at a random diffusion step (the paper's loss)."""
        obs = self.observation(state, goal, prev_norm)
        b = actions_norm.shape[0]
        noise = torch.randn(actions_norm.shape, generator=generator,
                            device="cpu").to(actions_norm.device)
        t = torch.randint(0, self.cfg.train_steps, (b,), generator=generator,
                          device="cpu").to(actions_norm.device)
        noisy = self.schedule.add_noise(actions_norm, noise, t)
        return nn.functional.mse_loss(self.noise_net(noisy, t, obs), noise)

    def forward(self, state, goal, prev_norm, actions_norm, generator=None) -> torch.Tensor:
        return self.loss(state, goal, prev_norm, actions_norm, generator)

    @torch.no_grad()
    def sample(self, state, goal, prev_norm, generator=None, sampler=None, steps=None,
               copies: int = 1, return_obs: bool = False):
        """Normalised action chunks (B x copies, H, 6): ``copies`` chunks per observation,
        which is encoded once; with ``return_obs`` also the observation of each chunk (for
        ``refine``)."""
        obs = self.observation(state, goal, prev_norm).repeat_interleave(copies, dim=0)
        shape = (obs.shape[0], self.cfg.horizon, ACTION_DIM)
        sampler = sampler or self.cfg.sampler
        if sampler == "consistency":
            chunks = self.schedule.consistency_sample(
                self.consistency_net, shape, obs, generator, steps or self.cfg.inference_steps,
                self.cfg.consistency_t_max)
        else:
            chunks = self.schedule.sample(self.noise_net, shape, obs, generator, sampler,
                                          steps or self.cfg.inference_steps)
        return (chunks, obs) if return_obs else chunks

    @torch.no_grad()
    def refine(self, chunks, obs, t: int, generator=None, steps: int = 1):
        """Chunks (B, H, 6) re-noised to step t and denoised by ``steps`` noise-net passes
        (NoiseSchedule.refine)."""
        return self.schedule.refine(self.noise_net, chunks, t, obs, generator, steps)

    def normalise_previous(self, previous) -> np.ndarray:
        return normalise_previous(self.normalizer, previous, self.cfg.first_previous)
