"""How the policies are conditioned, shared by diffusion, ACT and VINN: cloud normalisation,
the previous action, and the encoder's embedding of (state, goal).

Encoders: one PointBERT for state and goal ("shared", the paper's), or a second one for the goal
("separate"). Measured on the shared compact policy trained with full rotations: the X and Line
goals' latents were barely further apart than two resamplings of one goal, and its first grasps
for 'line' were its 'x' grasps (VINN on the same latents still tells the goals apart).

Cloud normalisation (our choice, documented): both clouds are centred on the *state's*
centroid, so the goal keeps its position relative to the clay, and divided by a fixed
``cloud_scale`` (0.1 m) instead of each cloud's own radius, so the clay's absolute size,
which sculpting changes, stays visible to the encoder.

The first step's previous action (no grasp yet): the authors' dataset.py conditions on their
home pose (x 0.6, y 0.0, z 0.165 m, rz 0 deg, width 0.05 m) normalised like any action, with
the stop flag -1 ("home", the default); checkpoints from before that option used all zeros
("zeros": mid-range, flag 0). In our convention rz 0 (hand at home) is the closing-axis yaw
+90 deg, wrapped to -90 deg.
"""
from __future__ import annotations

import math

import numpy as np
import torch

from sculpt_core.conventions import wrap_yaw

from .normalizer import MinMaxNormalizer
from .pointbert import PointBERT
from .policies.configuration import ACTION_DIM
from sculpt_core.prediction import resample

NO_PREVIOUS = np.zeros(ACTION_DIM)   # normalised "no previous action": mid-range, flag 0
# The authors' home pose as a grasp in our convention (x, y, z, closing-axis yaw, width).
AUTHORS_HOME_GRASP = np.array([0.6, 0.0, 0.165, wrap_yaw(math.pi / 2), 0.05])


def normalise_clouds(state: torch.Tensor, goal: torch.Tensor, scale: float):
    """Centre both (B, N, 3) clouds on the state's centroid, divide by a fixed scale."""
    centre = state.mean(dim=1, keepdim=True)
    return (state - centre) / scale, (goal - centre) / scale


def make_encoder(cfg):
    """The clouds' encoder: PointBERT, or for ``observation: image`` the rendered image's
    ResNet-18 (image_encoder.py)."""
    if cfg.observation == "image":
        from .image_encoder import ImageEncoder
        return ImageEncoder(cfg.image)
    return PointBERT(cfg.encoder)


def make_goal_encoder(cfg):
    """The goal's own encoder for ``goal_encoder: separate``, else None (shared)."""
    return make_encoder(cfg) if cfg.goal_encoder == "separate" else None


def encode_clouds(encoder, goal_encoder, state: torch.Tensor, goal: torch.Tensor,
                  scale: float) -> tuple:
    """Latents (zs, zg) of (B, N, 3) clouds, normalised as normalise_clouds; the goal through
    ``goal_encoder`` when there is one."""
    s, g = normalise_clouds(state, goal, scale)
    if goal_encoder is None:
        return encoder(torch.cat([s, g], 0)).chunk(2, 0)
    return encoder(s), goal_encoder(g)


def normalise_previous(normalizer: MinMaxNormalizer, previous,
                       first_previous: str = "home") -> np.ndarray:
    """Previous executed grasp (5-vector, metres/radians) or None -> normalised 6-vector.
    None (the first step) gives the home pose or zeros, as ``first_previous`` says."""
    if previous is None:
        if first_previous == "zeros":
            return NO_PREVIOUS.copy()
        if first_previous != "home":
            raise ValueError(f"first_previous must be 'home' or 'zeros', got {first_previous!r}")
        previous = AUTHORS_HOME_GRASP
    norm = normalizer.normalize(np.concatenate([np.asarray(previous, np.float64)[:5], [-1.0]]))
    norm[5] = -1.0
    return norm


@torch.no_grad()
def embed_clouds(policy, states, goals, rng: np.random.Generator) -> tuple:
    """A policy's encoder latents (zs, zg) as numpy arrays of the states and goals (lists of
    (N, 3)), resampled to its num_points and normalised as the policy sees them."""
    n = policy.cfg.num_points
    s = torch.from_numpy(np.stack([resample(x, n, rng) for x in states]))
    g = torch.from_numpy(np.stack([resample(x, n, rng) for x in goals]))
    zs, zg = encode_clouds(policy.encoder, policy.goal_encoder, s, g, policy.cfg.cloud_scale)
    return zs.numpy(), zg.numpy()
