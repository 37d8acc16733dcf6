"""Demonstrations in the published SculptDiff layout (reader and writer).

    <root>/<Shape>/goal.npy                              (2048, 3) goal cloud, world metres
    <root>/<Shape>/{Train,Test}/Trajectory<k>/state<j>.npy   (2048, 3), j = 0..K
    <root>/<Shape>/{Train,Test}/Trajectory<k>/action<j>.npy  (5,) x, y, z (m), rz (degrees),
                                                             width (m), j = 0..K-1
A trajectory may hold its own goal.npy (it wins over the shape's). Shapes: X, Line, Cone
(SHAPE_DIRS maps the goal names to these directory names).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np


SHAPE_DIRS = {"x": "X", "line": "Line", "cone": "Cone"}


@dataclass
class Demo:
    shape: str               # directory name: X, Line, Cone
    split: str               # Train or Test
    name: str                # Trajectory<k>
    states: np.ndarray       # (K+1, N, 3) float32
    actions: np.ndarray      # (K, 5): x, y, z, yaw (rad), width (m)
    goal: np.ndarray         # (N, 3) float32


def action_to_file(grasp) -> np.ndarray:
    g = np.asarray(grasp, dtype=np.float64)
    return np.array([g[0], g[1], g[2], math.degrees(g[3]), g[4]])


def action_from_file(a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64).reshape(-1)
    if a.size != 5:
        raise ValueError(f"an action file holds 5 values, got {a.size}")
    return np.array([a[0], a[1], a[2], math.radians(a[3]), a[4]])


def write_demo(root: Path, shape: str, split: str, index: int, states, actions, goal=None
               ) -> Path:
    d = Path(root) / shape / split / f"Trajectory{index}"
    d.mkdir(parents=True, exist_ok=True)
    for j, s in enumerate(states):
        np.save(d / f"state{j}.npy", np.asarray(s, dtype=np.float32))
    for j, a in enumerate(actions):
        np.save(d / f"action{j}.npy", action_to_file(a))
    if goal is not None:
        np.save(d / "goal.npy", np.asarray(goal, dtype=np.float32))
    return d


def _indexed(d: Path, stem: str) -> list[Path]:
    files = [(int(m.group(1)), p) for p in d.glob(f"{stem}*.npy")
             if (m := re.fullmatch(rf"{stem}(\d+)\.npy", p.name))]
    return [p for _, p in sorted(files)]


def read_demos(root, shapes=None, splits=("Train", "Test")) -> list[Demo]:
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"no dataset at {root}")
    demos = []
    for shape_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        if shapes and shape_dir.name.lower() not in {s.lower() for s in shapes}:
            continue
        shape_goal = shape_dir / "goal.npy"
        for split in splits:
            for traj in sorted((shape_dir / split).glob("Trajectory*"),
                               key=lambda p: int(re.sub(r"\D", "", p.name) or 0)):
                states = [np.load(p) for p in _indexed(traj, "state")]
                actions = [action_from_file(np.load(p)) for p in _indexed(traj, "action")]
                if len(states) != len(actions) + 1:
                    raise ValueError(f"{traj}: {len(states)} states for {len(actions)} actions "
                                     "(expected one state more than actions)")
                goal_path = traj / "goal.npy" if (traj / "goal.npy").exists() else shape_goal
                if not goal_path.exists():
                    raise FileNotFoundError(f"{traj}: no goal.npy here or in {shape_dir}")
                demos.append(Demo(shape_dir.name, split, traj.name,
                                  np.stack(states).astype(np.float32),
                                  np.stack(actions), np.load(goal_path).astype(np.float32)))
    if not demos:
        raise ValueError(f"no trajectories under {root}")
    return demos
