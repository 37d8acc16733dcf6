"""SculptDiff: goal-conditioned point-cloud diffusion policy.

Observation O = cat(encode(state), previous action (normalised, 6 dims with stop flag),
encode(goal)), one encoder shared by state and goal and fine-tuned end to end. A 1D
conditional U-Net predicts the noise of a chunk of H actions of 6 dims
(x, y, z, yaw, width, stop flag in {-1, +1}).

Cloud normalisation (our choice, documented): both clouds are centred on the *state's*
centroid, so the goal keeps its position relative to the clay, and divided by a fixed
``cloud_scale`` (0.1 m) instead of each cloud's own radius, so the clay's absolute size,
which sculpting changes, stays visible to the encoder.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from torch import nn

from .diffusion import NoiseSchedule
from .normalizer import MinMaxNormalizer
from .pointbert import EncoderConfig, PointBERT

ACTION_DIM = 6      # x, y, z, yaw, width, stop flag
NO_PREVIOUS = np.zeros(ACTION_DIM)   # normalised "no previous action": mid-range, flag 0


@dataclass
class PolicyConfig:
    name: str = "paper"
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    num_points: int = 2048
    horizon: int = 4
    down_dims: list = field(default_factory=lambda: [256, 512, 1024])
    kernel_size: int = 5
    n_groups: int = 8
    step_embed_dim: int = 256
    train_steps: int = 100
    sampler: str = "ddim"
    inference_steps: int = 8
    cloud_scale: float = 0.1
    kind: str = "diffusion"          # diffusion | act (the ACT baseline, sculpt_policy.act)
    act_dim: int = 128
    act_layers: int = 2
    act_heads: int = 4
    act_latent: int = 32
    act_kl_weight: float = 10.0

    @classmethod
    def from_dict(cls, d: dict) -> "PolicyConfig":
        d = dict(d)
        enc = EncoderConfig(**d.pop("encoder", {}))
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown policy config keys: {sorted(unknown)}")
        return cls(encoder=enc, **d)

    def to_dict(self) -> dict:
        return asdict(self)


def normalise_clouds(state: torch.Tensor, goal: torch.Tensor, scale: float):
    """Centre both (B, N, 3) clouds on the state's centroid, divide by a fixed scale."""
    centre = state.mean(dim=1, keepdim=True)
    return (state - centre) / scale, (goal - centre) / scale


def normalise_previous(normalizer: MinMaxNormalizer, previous) -> np.ndarray:
    """Previous executed grasp (5-vector, metres/radians) or None -> normalised 6-vector."""
    if previous is None:
        return NO_PREVIOUS.copy()
    norm = normalizer.normalize(np.concatenate([np.asarray(previous, np.float64)[:5], [-1.0]]))
    norm[5] = -1.0
    return norm


def build_policy(cfg: PolicyConfig, normalizer: MinMaxNormalizer) -> nn.Module:
    """The model a config names: the diffusion policy or the ACT baseline."""
    if cfg.kind == "act":
        from .act import ACTPolicy
        return ACTPolicy(cfg, normalizer)
    if cfg.kind != "diffusion":
        raise ValueError(f"policy kind must be 'diffusion' or 'act', got {cfg.kind!r}")
    return SculptDiffPolicy(cfg, normalizer)


class SculptDiffPolicy(nn.Module):
    def __init__(self, cfg: PolicyConfig, normalizer: MinMaxNormalizer):
        super().__init__()
        self.cfg = cfg
        self.normalizer = normalizer
        self.encoder = PointBERT(cfg.encoder)
        cond_dim = 2 * cfg.encoder.latent_dim + ACTION_DIM
        from .unet import ConditionalUnet1D
        self.noise_net = ConditionalUnet1D(ACTION_DIM, cond_dim, cfg.down_dims, cfg.kernel_size,
                                           cfg.n_groups, cfg.step_embed_dim)
        self.schedule = NoiseSchedule(cfg.train_steps)

    def observation(self, state, goal, prev_norm):
        s, g = normalise_clouds(state, goal, self.cfg.cloud_scale)
        latents = self.encoder(torch.cat([s, g], dim=0))
        zs, zg = latents.chunk(2, dim=0)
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
    def sample(self, state, goal, prev_norm, generator=None, sampler=None, steps=None):
        """Normalised action chunks (B, H, 6)."""
        obs = self.observation(state, goal, prev_norm)
        shape = (obs.shape[0], self.cfg.horizon, ACTION_DIM)
        return self.schedule.sample(self.noise_net, shape, obs, generator,
                                    sampler or self.cfg.sampler,
                                    steps or self.cfg.inference_steps)

    def normalise_previous(self, previous) -> np.ndarray:
        return normalise_previous(self.normalizer, previous)
