"""The policy kinds, laid out one folder each (``policies/<kind>/configuration.py`` and
``modeling.py``): the diffusion policy and the ACT baseline. ``config_from_dict`` reads a
``policy:`` mapping (a preset or a checkpoint's config.json) into the kind's validated config,
``build_policy`` makes its model."""
from __future__ import annotations

from sculpt_core import schema

from .act.configuration import ACTConfig
from .configuration import ACTION_DIM, PolicyConfig, PolicyConfigError, Sampling
from .diffusion.configuration import DiffusionConfig

CONFIGS = {"diffusion": DiffusionConfig, "act": ACTConfig}

# What a checkpoint's config.json means when it lacks a key added later: the behaviour it was
# trained with, not today's default.
CHECKPOINT_DEFAULTS = {"first_previous": "zeros", "cvae_input": "observation"}
# ACT's keys as checkpoints before the per-kind configs wrote them.
LEGACY_ACT_KEYS = {"act_dim": "dim_model", "act_layers": "layers", "act_heads": "heads",
                   "act_latent": "latent_dim", "act_kl_weight": "kl_weight",
                   "act_cvae_input": "cvae_input"}


def config_from_dict(d: dict, saved: bool = False) -> PolicyConfig:
    """The config of the kind ``d`` names (``kind``, default diffusion). ``saved``: ``d`` is a
    checkpoint's config.json, written by any version: keys of the other kinds are dropped
    (older checkpoints saved every kind's), ACT's older names mapped, and a key it lacks
    means CHECKPOINT_DEFAULTS' value."""
    d = dict(d)
    kind = d.pop("kind", "diffusion")
    if kind not in CONFIGS:
        raise PolicyConfigError(f"policy.kind: must be one of {', '.join(CONFIGS)}, got "
                                f"{kind!r}")
    cls = CONFIGS[kind]
    if saved:
        d = {LEGACY_ACT_KEYS.get(k, k): v for k, v in d.items()}
        own = {f for f in cls.__dataclass_fields__}
        others = {f for c in CONFIGS.values() for f in c.__dataclass_fields__} - own
        d = {k: v for k, v in d.items() if k not in others}
        d = {**{k: v for k, v in CHECKPOINT_DEFAULTS.items() if k in own}, **d}
    return schema.build(cls, d, "policy", PolicyConfigError)


def build_policy(cfg: PolicyConfig, normalizer):
    """The model a config names (torch)."""
    if isinstance(cfg, DiffusionConfig):
        from .diffusion.modeling import SculptDiffPolicy
        return SculptDiffPolicy(cfg, normalizer)
    if isinstance(cfg, ACTConfig):
        from .act.modeling import ACTPolicy
        return ACTPolicy(cfg, normalizer)
    raise PolicyConfigError(f"no model for policy kind {cfg.kind!r}")


__all__ = ["ACTION_DIM", "CONFIGS", "CHECKPOINT_DEFAULTS", "PolicyConfig", "PolicyConfigError",
           "Sampling", "DiffusionConfig", "ACTConfig", "config_from_dict", "build_policy"]
