"""The model a policy config names: the diffusion policy or the ACT baseline."""
from __future__ import annotations

from torch import nn

from .act import ACTPolicy
from .normalizer import MinMaxNormalizer
from .policy import SculptDiffPolicy
from .policy_config import PolicyConfig


def build_policy(cfg: PolicyConfig, normalizer: MinMaxNormalizer) -> nn.Module:
    """The model a config names: the diffusion policy or the ACT baseline."""
    kinds = {"diffusion": SculptDiffPolicy, "act": ACTPolicy}
    if cfg.kind not in kinds:
        raise ValueError(f"policy kind must be one of {sorted(kinds)}, got {cfg.kind!r}")
    return kinds[cfg.kind](cfg, normalizer)
