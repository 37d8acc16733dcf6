"""How the policies are conditioned, shared by diffusion, ACT and VINN: cloud normalisation,
the previous action, and the encoder's embedding of (state, goal).

Cloud normalisation (our choice, documented): both clouds are centred on the *state's*
centroid, so the goal keeps its position relative to the clay, and divided by a fixed
``cloud_scale`` (0.1 m) instead of each cloud's own radius, so the clay's absolute size,
which sculpting changes, stays visible to the encoder.
"""
from __future__ import annotations

import numpy as np
import torch

from .normalizer import MinMaxNormalizer
from .policy_config import ACTION_DIM
from .prediction import resample

NO_PREVIOUS = np.zeros(ACTION_DIM)   # normalised "no previous action": mid-range, flag 0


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


@torch.no_grad()
def embed_clouds(encoder, cfg, states, goals, rng: np.random.Generator) -> tuple:
    """Encoder latents (zs, zg) as numpy arrays of the states and goals (lists of (N, 3)),
    resampled to cfg.num_points and normalised as the policy sees them."""
    n = cfg.num_points
    s = torch.from_numpy(np.stack([resample(x, n, rng) for x in states]))
    g = torch.from_numpy(np.stack([resample(x, n, rng) for x in goals]))
    s, g = normalise_clouds(s, g, cfg.cloud_scale)
    zs, zg = encoder(torch.cat([s, g], 0)).chunk(2, 0)
    return zs.numpy(), zg.numpy()
