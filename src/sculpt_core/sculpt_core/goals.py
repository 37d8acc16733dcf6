"""Goal clouds by name: config/goals/<name>.npy (numpy only, no ROS)."""
from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from .paths import config_dir


def goals_dir() -> Path:
    return config_dir() / "goals"


def goal_names(directory: str | os.PathLike | None = None) -> list[str]:
    return sorted(p.stem for p in Path(directory or goals_dir()).glob("*.npy"))


def load_goal(name: str, directory: str | os.PathLike | None = None) -> np.ndarray:
    """(N, 3) float32 goal cloud of that name (case and surrounding spaces ignored);
    KeyError naming the known goals when there is none."""
    directory = Path(directory or goals_dir())
    key = name.strip().lower()
    path = directory / f"{key}.npy"
    if not re.fullmatch(r"[a-z0-9_]+", key) or not path.is_file():    # no paths in names
        raise KeyError(f"unknown goal_name {name!r} (known: {goal_names(directory)})")
    cloud = np.load(path)
    if cloud.ndim != 2 or cloud.shape[1] != 3 or len(cloud) == 0:
        raise ValueError(f"{path}: a goal cloud is (N, 3), got {cloud.shape}")
    return cloud.astype(np.float32)
