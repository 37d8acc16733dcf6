"""Policies by spec, for policy_server and sculpt-eval.

  <checkpoint dir>        the diffusion policy or ACT (a directory written by sculpt-train)
  heuristic[:radial|linear]
  vinn:<checkpoint dir>:<dataset dir>   nearest neighbours in that checkpoint's latent space
"""
from __future__ import annotations

from pathlib import Path

from sculpt_msgs_py.cell_config import CellConfig, load_cell
from sculpt_msgs_py.paths import config_dir


def resolve_model_path(spec: str) -> Path:
    path = Path(spec).expanduser()
    if path.is_absolute() or path.exists():
        return path
    return config_dir().parent / path      # relative to the repository (models/...)


def make_predictor(spec: str, device: str = "cpu", cell: CellConfig | None = None):
    """The Predictor (prediction.py) a spec names."""
    kind, _, arg = spec.partition(":")
    if kind == "heuristic":
        from .heuristic import HeuristicPolicy
        return HeuristicPolicy(arg or "radial", (cell or load_cell()).workspace)
    if kind == "vinn":
        ckpt, sep, data = arg.partition(":")
        if not sep:
            raise ValueError(f"policy {spec!r}: vinn needs vinn:<checkpoint>:<dataset>")
        from .vinn import VINNPolicy
        return VINNPolicy(resolve_model_path(ckpt), resolve_model_path(data),
                          centre_xy=(cell or load_cell()).stage.centre)
    from .checkpoint_predictor import CheckpointPredictor
    path = resolve_model_path(spec)
    if not (path / "config.json").is_file():
        raise ValueError(f"policy {spec!r}: no checkpoint at {path} (and not a baseline name)")
    return CheckpointPredictor(path, device=device)
