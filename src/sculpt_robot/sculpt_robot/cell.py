"""The cell's geometry from config/cell.yaml, as plain data for the simulator, driver and loop."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from sculpt_msgs_py.paths import config_path


@dataclass(frozen=True)
class Gripper:
    max_opening: float = 0.08
    pad_width: float = 0.02
    pad_height: float = 0.025
    finger_thickness: float = 0.01


@dataclass(frozen=True)
class Stage:
    centre: tuple = (0.60, 0.0)
    top_z: float = 0.10
    half_size: tuple = (0.06, 0.06)


@dataclass(frozen=True)
class Cell:
    raw: dict
    stage: Stage
    gripper: Gripper
    clay_size: tuple
    base_frame: str

    @property
    def stage_centre_xyz(self) -> np.ndarray:
        return np.array([*self.stage.centre, self.stage.top_z])


def load_cell(path: str | Path = "cell.yaml") -> Cell:
    with open(config_path(path)) as f:
        raw = yaml.safe_load(f)
    st = raw["stage"]
    g = raw["gripper"]
    return Cell(raw=raw,
                stage=Stage(tuple(st["centre"]), float(st["top_z"]), tuple(st["half_size"])),
                gripper=Gripper(float(g["max_opening"]), float(g["pad_width"]),
                                float(g["pad_height"]), float(g["finger_thickness"])),
                clay_size=tuple(raw["clay"]["size"]), base_frame=raw["base_frame"])
