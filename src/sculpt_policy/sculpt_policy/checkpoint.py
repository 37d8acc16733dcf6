"""Checkpoints: a directory with model.safetensors (EMA weights, used for inference),
config.json (policy config + normaliser + training metadata), written atomically; and
training_state.pt beside them for resuming (optimiser, scheduler, raw weights, step).
The shipped models/ store their weights as fp16 (half the size); loading copies them into the
model's fp32 parameters, so either precision loads the same way."""
from __future__ import annotations

import json
import os
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from .normalizer import MinMaxNormalizer
from .policies import build_policy, config_from_dict


def _atomic(path: Path, write) -> None:
    """write(tmp_path) then rename over path: readers never see a half-written file."""
    tmp = path.with_name(f".{path.name}.tmp")
    write(tmp)
    os.replace(tmp, path)


def save_checkpoint(path, policy: torch.nn.Module, meta: dict | None = None,
                    training_state: dict | None = None, fp16: bool = False) -> Path:
    """Write the checkpoint files into directory ``path`` (other files there are kept);
    ``fp16``: floating-point weights stored as float16 (how models/ ships them).

    Each file is replaced atomically; config.json goes last, so a checkpoint whose
    config.json is present has its weights complete.
    """
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in policy.state_dict().items()}
    if fp16:
        state = {k: v.half() if v.is_floating_point() else v for k, v in state.items()}
    _atomic(path / "model.safetensors", lambda f: save_file(state, f))
    if training_state is not None:
        _atomic(path / "training_state.pt", lambda f: torch.save(training_state, f))
    doc = {"policy": policy.cfg.to_dict(), "normalizer": policy.normalizer.to_dict(),
           "meta": meta or {}}
    _atomic(path / "config.json", lambda f: f.write_text(json.dumps(doc, indent=2)))
    return path


def load_checkpoint(path, device="cpu") -> tuple[torch.nn.Module, dict]:
    path = Path(path)
    if not (path / "config.json").is_file():
        raise FileNotFoundError(f"{path} is not a checkpoint directory (no config.json)")
    doc = json.loads((path / "config.json").read_text())
    policy = build_policy(config_from_dict(doc["policy"], saved=True),
                          MinMaxNormalizer.from_dict(doc["normalizer"]))
    policy.load_state_dict(load_file(path / "model.safetensors", device=str(device)))
    return policy.to(device).eval(), doc.get("meta", {})


def load_training_state(path) -> dict | None:
    f = Path(path) / "training_state.pt"
    return torch.load(f, map_location="cpu", weights_only=False) if f.exists() else None
