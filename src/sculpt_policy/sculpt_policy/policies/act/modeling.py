"""ACT baseline (Zhao et al. 2023) on the same point-cloud latents: a CVAE transformer that
predicts the action chunk, without temporal aggregation, as the paper ran it.

Observation tokens: encode(state), encode(goal) (the shared PointBERT or the goal's own, fine-tuned end to end)
and the previous action, each projected to d_model. Training: a transformer encoder reads
[cls, observation tokens, action tokens] and gives the style latent z (mean, log-variance);
a transformer decoder with H learned queries reads [z, observation tokens] and outputs the
chunk. Loss: L1 reconstruction + kl_weight x KL. Inference: z = 0 (deterministic, the
paper's), or ``latent=prior``: z ~ N(0, I) per chunk (with consensus, the densest of K styles).
Temporal ensembling of the chunks is the predictor's (temporal_ensemble.py).

``cvae_input: actions`` (the original ACT's): the CVAE encoder reads [cls, previous action,
action tokens], not the cloud latents. With ``observation`` it reads the state and goal
latents too, and the KL term, 10x the reconstruction, reaches the shared PointBERT: it flattens
the goal latents until every goal gets the same chunk (docs/eval/levers.md).
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ...conditioning import encode_clouds, make_encoder, make_goal_encoder, normalise_previous
from ..configuration import ACTION_DIM


class ACTPolicy(nn.Module):
    def __init__(self, cfg, normalizer):
        super().__init__()
        self.cfg, self.normalizer = cfg, normalizer
        d, latent = cfg.dim_model, cfg.latent_dim
        self.encoder = make_encoder(cfg)
        self.goal_encoder = make_goal_encoder(cfg)
        zdim = cfg.cloud_latent_dim
        self.obs_proj = nn.ModuleList([nn.Linear(zdim, d), nn.Linear(zdim, d),
                                       nn.Linear(ACTION_DIM, d)])
        self.action_proj = nn.Linear(ACTION_DIM, d)
        self.cls = nn.Parameter(torch.zeros(1, 1, d))
        self.pos = nn.Parameter(torch.randn(1, 4 + cfg.horizon, d) * 0.02)
        layer = nn.TransformerEncoderLayer(d, cfg.heads, 4 * d, 0.1, batch_first=True)
        self.cvae = nn.TransformerEncoder(layer, cfg.layers)
        self.to_latent = nn.Linear(d, 2 * latent)
        self.from_latent = nn.Linear(latent, d)
        self.queries = nn.Parameter(torch.randn(1, cfg.horizon, d) * 0.02)
        dec = nn.TransformerDecoderLayer(d, cfg.heads, 4 * d, 0.1, batch_first=True)
        self.decoder = nn.TransformerDecoder(dec, cfg.layers)
        self.head = nn.Linear(d, ACTION_DIM)

    def _obs_tokens(self, state, goal, prev):
        zs, zg = encode_clouds(self.encoder, self.goal_encoder, state, goal, self.cfg.cloud_scale)
        return torch.stack([self.obs_proj[0](zs), self.obs_proj[1](zg),
                            self.obs_proj[2](prev.to(zs.dtype))], dim=1)

    def _decode(self, obs, z):
        memory = torch.cat([self.from_latent(z)[:, None], obs], dim=1)
        out = self.decoder(self.queries.expand(obs.shape[0], -1, -1), memory)
        return self.head(out)

    def style_latent(self, obs, actions_norm):
        """(mu, logvar) of z from the CVAE encoder (training only)."""
        b = obs.shape[0]
        seen = obs if self.cfg.cvae_input == "observation" else obs[:, 2:]   # prev only
        tokens = torch.cat([self.cls.expand(b, -1, -1), seen, self.action_proj(actions_norm)], 1)
        h = self.cvae(tokens + self.pos[:, : tokens.shape[1]])[:, 0]
        return self.to_latent(h).chunk(2, -1)

    def loss(self, state, goal, prev_norm, actions_norm, generator=None):
        obs = self._obs_tokens(state, goal, prev_norm)
        mu, logvar = self.style_latent(obs, actions_norm)
        eps = torch.randn(mu.shape, generator=generator, device="cpu").to(mu.device)
        z = mu + (0.5 * logvar).exp() * eps
        recon = self._decode(obs, z)
        kl = -0.5 * (1 + logvar - mu ** 2 - logvar.exp()).sum(-1).mean()
        return nn.functional.l1_loss(recon, actions_norm) + self.cfg.kl_weight * kl

    def forward(self, state, goal, prev_norm, actions_norm, generator=None):
        return self.loss(state, goal, prev_norm, actions_norm, generator)

    @torch.no_grad()
    def sample(self, state, goal, prev_norm, generator=None, sampler=None, steps=None,
               latent="zero", copies: int = 1):
        obs = self._obs_tokens(state, goal, prev_norm).repeat_interleave(copies, dim=0)
        shape = (obs.shape[0], self.cfg.latent_dim)
        z = torch.zeros(shape, device=obs.device) if latent == "zero" else \
            torch.randn(shape, generator=generator).to(obs.device)
        return self._decode(obs, z).clamp(-1, 1)

    def normalise_previous(self, previous) -> np.ndarray:
        return normalise_previous(self.normalizer, previous, self.cfg.first_previous)
