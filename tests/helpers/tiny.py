"""Small policies and data for fast tests: a tiny diffusion/ACT config, toy demonstrations,
and checkpoints of random weights (real models, real files; just small)."""
from __future__ import annotations

import numpy as np
import torch

from sculpt_core.demo_files import Demo
from sculpt_policy.checkpoint import save_checkpoint
from sculpt_policy.normalizer import MinMaxNormalizer, official_normalizer
from sculpt_policy.policies import build_policy, config_from_dict

TINY = {"name": "tiny", "num_points": 128, "horizon": 4,
        "encoder": {"num_group": 8, "group_size": 16, "encoder_dims": 32,
                    "pointnet_dims": [16, 32, 32], "trans_dim": 32, "depth": 1,
                    "num_heads": 2, "head_dims": [64, 32], "drop_path": 0.0},
        "down_dims": [32, 64], "kernel_size": 3, "n_groups": 4, "step_embed_dim": 16,
        "train_steps": 100, "sampler": "ddim", "inference_steps": 10, "cloud_scale": 0.1}
# ACT on the same encoder (the diffusion keys left out).
TINY_ACT = {**{k: v for k, v in TINY.items() if k not in (
    "down_dims", "kernel_size", "n_groups", "step_embed_dim", "train_steps", "sampler",
    "inference_steps")}, "kind": "act", "dim_model": 32, "layers": 1, "heads": 2,
    "latent_dim": 8}
CENTRE = (0.6, 0.0)
NORM = MinMaxNormalizer([0.55, -0.05, 0.11, -1.6, 0.0, -1], [0.65, 0.05, 0.15, 1.6, 0.08, 1])


def tiny_policy(seed=0, normalizer=NORM, **changes):
    torch.manual_seed(seed)
    return build_policy(config_from_dict({**TINY, **changes}), normalizer)


def tiny_checkpoint(path, seed=0, normalizer=None, config=None, **changes):
    """A checkpoint directory of a tiny policy with random weights (seeded)."""
    torch.manual_seed(seed)
    cfg = config_from_dict({**(config or TINY), **changes})
    return save_checkpoint(path, build_policy(cfg, normalizer or official_normalizer()))


def toy_demos(n_demos=2, steps=3, seed=0):
    """States that differ (a block growing along x) with one distinct action per state."""
    rng = np.random.default_rng(seed)
    demos = []
    for d in range(n_demos):
        states = []
        for j in range(steps + 1):
            half = np.array([0.02 + 0.006 * j, 0.02, 0.015 + 0.004 * d])
            states.append((rng.uniform(-half, half, (256, 3)) + [0.6, 0.0, 0.125])
                          .astype(np.float32))
        actions = np.array([[0.6 + 0.01 * (j - 1), 0.02 * d, 0.12, 0.4 * (j - 1), 0.02 + 0.01 * j]
                            for j in range(steps)])
        demos.append(Demo("Toy", "Train", f"Trajectory{d}", np.stack(states), actions,
                          states[-1]))
    return demos
