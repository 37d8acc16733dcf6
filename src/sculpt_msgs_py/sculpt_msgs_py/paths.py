"""Where the project's config/ lives, for every package (no ROS needed)."""
from __future__ import annotations

import os
from pathlib import Path


def config_dir() -> Path:
    """$SCULPT_CONFIG_DIR, else the repository's config/ (editable and colcon-from-repo builds)."""
    env = os.environ.get("SCULPT_CONFIG_DIR")
    if env:
        return Path(env)
    for parent in Path(__file__).resolve().parents:
        if (parent / "config" / "cell.yaml").is_file():
            return parent / "config"
    return Path.cwd() / "config"


def config_path(name: str | os.PathLike) -> Path:
    """An absolute path as given; a relative one from the cwd if it exists, else from config/."""
    path = Path(name).expanduser()
    if path.is_absolute() or path.exists():
        return path
    return config_dir() / path
