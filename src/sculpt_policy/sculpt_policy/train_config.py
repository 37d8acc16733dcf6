"""What sculpt-train reads: a preset (config/policy/*.yaml) with its ``policy:`` section (the
kind's config, sculpt_policy.policies) and its ``train:`` section (TrainConfig), validated by
the same builder as every config (sculpt_core.schema), with ``--set key=value`` overrides."""
from __future__ import annotations

from dataclasses import dataclass

import yaml

from sculpt_core import schema
from sculpt_core.paths import config_path
from sculpt_core.schema import StrList, Text, setting

from .policies import PolicyConfig, config_from_dict

NORMALIZERS = ("fitted", "official")
YAW_CUTS = ("widest_gap", "convention")


class TrainConfigError(schema.ConfigError):
    """A preset's ``train:`` section is malformed; the message names the key."""


@dataclass(frozen=True)
class TrainConfig:
    steps: int = setting(1000, minimum=1, description="optimiser steps")
    batch_size: int = setting(64, minimum=1, description="samples per step (per rank)")
    lr: float = setting(1e-4, minimum=0.0, description="AdamW learning rate (cosine decay)")
    weight_decay: float = setting(1e-6, minimum=0.0, description="AdamW weight decay")
    warmup_steps: int = setting(0, minimum=0, description="linear learning-rate warm-up")
    ema_power: float = setting(0.75, above=0.0, description=(
        "EMA warm-up: decay 1 - (1 + step)^-power, at most 0.9999; the EMA weights are saved"))
    val_every: int = setting(100, minimum=1, description="steps between validation losses")
    save_every: int = setting(500, minimum=1, description="steps between checkpoints")
    bf16: bool = setting(False, description="autocast to bfloat16 (GPUs)")
    seed: int = setting(0, minimum=0, description="seeds weights, augmentation and sampling")
    num_workers: int = setting(0, minimum=0, description="DataLoader worker processes")
    shapes: StrList = setting(default_factory=lambda: ["x", "line", "cone"],
                              description="the shapes whose demonstrations train the policy")
    final_state: bool = setting(False, description=(
        "also train on each demonstration's finished state with a chunk of stop flags "
        "(training_samples.py)"))
    augment: bool = setting(True, description=(
        "rotation augmentation and fresh point draws per sample; false: each sample's points "
        "drawn once (overfitting checks)"))
    rotation_deg: int = setting(180, minimum=0, maximum=180, description=(
        "rotation augmentation in whole degrees in [-R, R] about the stage axis (180: any, the "
        "paper's; 0: none)"))
    yaw_cut: str = setting("widest_gap", choices=YAW_CUTS, description=(
        "where the model's yaw wraps: the widest arc no demonstrated yaw uses, or the grasp "
        "convention's -90 deg (normalizer.py)"))
    min_position_span: float = setting(0.0, minimum=0.0, unit="m", description=(
        "fitted x, y, z ranges narrower than this widen to it (0: plain min-max)"))
    normalizer: str = setting("fitted", choices=NORMALIZERS, description=(
        "action ranges: fitted on the data, or the authors' fixed ones"))
    pointbert: Text = setting("", description="start the encoder from this Point-BERT "
                              "checkpoint ('' = from scratch)")
    init_from: Text = setting("", description="fine-tune from this checkpoint's weights and "
                              "action ranges ('' = no)")

    def check(self, key: str) -> None:
        if self.init_from and self.pointbert:     # it would load over the fine-tuned weights
            raise TrainConfigError(f"--init-from {self.init_from} and --pointbert "
                                   f"{self.pointbert}: give one (the checkpoint already has "
                                   "its encoder)")


@dataclass(frozen=True)
class Preset:
    """A validated preset: the policy's config, the training's, and the raw mapping (saved in
    the checkpoint's meta as what was asked)."""

    policy: PolicyConfig
    train: TrainConfig
    raw: dict


def load_config(path, overrides=()) -> dict:
    """The raw mapping of a preset with ``key.sub=value`` overrides (values parsed as YAML)."""
    with open(config_path(path)) as f:
        cfg = yaml.safe_load(f)
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"override {item!r} is not key=value")
        node = cfg
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = _override_value(value)
    return cfg


def _override_value(text: str):
    """A ``--set`` value as YAML reads it, with the numbers YAML 1.1 leaves as strings
    (``1e-3``) read as numbers."""
    value = yaml.safe_load(text)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            pass
    return value


def preset_from_dict(raw: dict) -> Preset:
    if not isinstance(raw, dict) or set(raw) - {"policy", "train"}:
        extra = sorted(set(raw) - {"policy", "train"}) if isinstance(raw, dict) else raw
        raise TrainConfigError(f"a preset has the sections policy and train, got {extra!r}")
    return Preset(config_from_dict(raw.get("policy") or {}),
                  schema.build(TrainConfig, raw.get("train"), "train", TrainConfigError), raw)


def load_preset(path, overrides=()) -> Preset:
    return preset_from_dict(load_config(path, overrides))
