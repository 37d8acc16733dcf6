"""Policies by spec, for policy_server and sculpt-eval.

  <checkpoint dir>        the diffusion policy or ACT (a directory written by sculpt-train)
  heuristic[:radial|linear]
  vinn:<checkpoint dir>:<dataset dir>   nearest neighbours in that checkpoint's latent space
"""
from __future__ import annotations

from sculpt_msgs_py.cell_config import CellConfig, load_cell
from sculpt_msgs_py.paths import model_path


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
        return VINNPolicy(model_path(ckpt), model_path(data),
                          centre_xy=(cell or load_cell()).stage.centre)
    from .checkpoint_predictor import CheckpointPredictor
    path = model_path(spec)
    if not (path / "config.json").is_file():
        raise ValueError(f"policy {spec!r}: no checkpoint at {path} (and not a baseline name)")
    return CheckpointPredictor(path, device=device)
