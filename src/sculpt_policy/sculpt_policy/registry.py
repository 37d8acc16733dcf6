"""Policies by spec, for policy_server and sculpt-eval.

  <checkpoint dir>        the diffusion policy (a directory written by sculpt-train)
  heuristic[:radial|linear]
"""
from __future__ import annotations

from pathlib import Path

from sculpt_msgs_py.paths import config_dir


def resolve_model_path(spec: str) -> Path:
    path = Path(spec).expanduser()
    if path.is_absolute() or path.exists():
        return path
    return config_dir().parent / path      # relative to the repository (models/...)


def make_predictor(spec: str, device: str = "cpu"):
    kind, _, arg = spec.partition(":")
    if kind == "heuristic":
        from .heuristic import HeuristicPolicy
        return HeuristicPolicy(arg or "radial")
    from .inference import DiffusionPredictor
    path = resolve_model_path(spec)
    if not (path / "config.json").is_file():
        raise ValueError(f"policy {spec!r}: no checkpoint at {path} (and not a baseline name)")
    return DiffusionPredictor(path, device=device)
