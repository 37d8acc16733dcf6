"""Demonstrations on disk in the authors' SculptDiff layout: the one reader and the writer.

One trajectory directory, as the authors' loader (their dataset.py) reads it:

    Trajectory<k>/state<j>.npy          (N, 3) clay cloud, world metres, j = 0..K (N = 2048)
    Trajectory<k>/pcl_center<j>.npy     (3,) centre of state j (the writer: its centroid)
    Trajectory<k>/action<j>.npy         (5,) x, y, z (m), rz (deg), width (m): the grasp that
                                        leads from state j to state j+1, j = 0..K-1
    Trajectory<k>/new_goal_unnormalized.npy   (M, 3) goal cloud, world metres
                                        (some releases: goal_unnormalized.npy)

``rz`` is the Franka hand's rotation about z from its home orientation, not our closing-axis
yaw: closing yaw = rz + 90 deg, wrapped to [-pi/2, pi/2) (sculpt_core.conventions). The
writer stores rz = yaw - 90 deg, so our files mean what theirs mean.

Where the trajectory directories sit (``read_demos`` detects it):

    <root>/<Shape>/{Train,Test}/Trajectory<k>   split layout (what the writer produces)
    <root>/{Train,Test}/Trajectory<k>           one shape, named after <root>
    <root>/<Shape>/Trajectory<k>                flat: our own split (``split_of``: each
                                                trajectory by a hash of its own name)
    <root>/Trajectory<k>                        flat, one shape, named after <root>

Our older files still read: a ``goal.npy`` (in the trajectory or the shape directory) and no
pcl_center files mark them, and their fourth action value is the closing yaw itself (deg).
Shapes: X, Line, Cone (SHAPE_DIRS maps the goal names to these directory names).
"""
from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sculpt_core.conventions import hand_rotation, wrap_yaw, yaw_from_hand_rotation

SHAPE_DIRS = {"x": "X", "line": "Line", "cone": "Cone"}
SPLITS = ("Train", "Test")
# In the order they are preferred; goal.npy (here or in the shape directory) is our old layout.
GOAL_FILES = ("new_goal_unnormalized.npy", "goal_unnormalized.npy", "goal.npy")
GOAL_FILE = GOAL_FILES[0]


class DatasetError(ValueError):
    """A dataset that cannot be read; the message names the first offending file."""


@dataclass
class Demo:
    shape: str               # directory name: X, Line, Cone
    split: str               # Train or Test
    name: str                # Trajectory<k>
    states: np.ndarray       # (K+1, N, 3) float32
    actions: np.ndarray      # (K, 5): x, y, z, yaw (rad, closing axis), width (m)
    goal: np.ndarray         # (M, 3) float32
    centers: np.ndarray | None = None   # (K+1, 3) pcl_center<j>; None: not on disk
    path: Path | None = None            # the trajectory directory it was read from


def action_to_file(grasp) -> np.ndarray:
    """Our grasp [x, y, z, yaw (rad), width] -> the authors' [x, y, z, rz (deg), width]."""
    g = np.asarray(grasp, dtype=np.float64).reshape(-1)
    return np.array([g[0], g[1], g[2], math.degrees(hand_rotation(g[3])), g[4]])


def action_from_file(a, legacy: bool = False) -> np.ndarray:
    """The authors' [x, y, z, rz (deg), width] -> our [x, y, z, yaw (rad), width]
    (legacy: our older files, whose fourth value is the closing yaw in degrees)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1)
    if a.size != 5:
        raise ValueError(f"an action file holds 5 values, got {a.size}")
    yaw = wrap_yaw(math.radians(a[3])) if legacy else \
        yaw_from_hand_rotation(math.radians(a[3]))
    return np.array([a[0], a[1], a[2], yaw, a[4]])


def trajectory_index(path: Path) -> int:
    m = re.search(r"(\d+)$", Path(path).name)
    return int(m.group(1)) if m else 0


def write_demo(root: Path, shape: str, split: str | None, index: int, states, actions,
               goal=None) -> Path:
    """Write one trajectory in the authors' layout under <root>/<shape>/<split>/ (split None:
    the flat layout <root>/<shape>/Trajectory<index>). Files of an earlier, longer trajectory
    in that directory are removed, so that nothing stale reads back."""
    states = np.asarray(states, dtype=np.float32)
    actions = np.asarray(actions, dtype=np.float64).reshape(-1, 5)
    if len(states) != len(actions) + 1:
        raise ValueError(f"{len(states)} states for {len(actions)} actions (action j leads "
                         "from state j to state j+1: one state more than actions)")
    d = Path(root) / shape / (split or "") / f"Trajectory{index}"
    d.mkdir(parents=True, exist_ok=True)
    for stem in ("state", "pcl_center", "action"):
        for old in d.glob(f"{stem}*.npy"):
            old.unlink()
    for j, s in enumerate(states):
        np.save(d / f"state{j}.npy", s)
        np.save(d / f"pcl_center{j}.npy", s.astype(np.float64).mean(axis=0))
    for j, a in enumerate(actions):
        np.save(d / f"action{j}.npy", action_to_file(a))
    if goal is not None:
        np.save(d / GOAL_FILE, np.asarray(goal, dtype=np.float32))
    return d


@dataclass
class TrajectoryRef:
    shape: str
    split: str | None        # None: flat layout, split assigned by the reader
    path: Path
    shape_dir: Path


def find_trajectories(root) -> list[TrajectoryRef]:
    """Every Trajectory directory under root, with its shape and split (see the layouts)."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"no dataset at {root}")
    refs = []
    for pattern in ("Trajectory*", "*/Trajectory*", "*/*/Trajectory*"):
        for p in root.glob(pattern):
            if not p.is_dir() or not re.fullmatch(r"Trajectory\d+", p.name):
                continue
            split = next((s for s in SPLITS if p.parent.name.lower() == s.lower()), None)
            shape_dir = p.parent.parent if split else p.parent
            refs.append(TrajectoryRef(shape_dir.name, split, p, shape_dir))
    refs.sort(key=lambda r: (r.shape, r.split or "", trajectory_index(r.path)))
    by_shape: dict[Path, set] = {}
    for r in refs:
        by_shape.setdefault(r.shape_dir, set()).add(r.split is None)
    for shape_dir, kinds in by_shape.items():
        if len(kinds) > 1:
            raise DatasetError(f"{shape_dir}: Trajectory directories both directly inside and "
                               "in Train/ or Test/; use one layout per shape")
    return refs


def layout_of(refs: list[TrajectoryRef]) -> str:
    return "split" if refs and refs[0].split else "flat"


def split_of(shape: str, name: str, test_fraction: float, seed: int = 0) -> str:
    """A flat dataset's split of one trajectory, a function of its own shape and index alone:
    appending trajectories (new indices) never moves one between Train and Test.

    Trajectory k is Test when floor((k + 1) f + u) > floor(k f + u), f = ``test_fraction``,
    u in [0, 1) a hash of (seed, shape): any run of n consecutive indices holds floor(n f) or
    ceil(n f) Test trajectories (10 at 0.2: exactly 2), spread over the indices, i.e. over
    the order they were recorded in, which ones by ``seed``."""
    digest = hashlib.sha256(f"{seed}/{shape}".encode()).digest()
    u = int.from_bytes(digest[:8], "big") / 2 ** 64
    k = trajectory_index(Path(name))
    return "Test" if math.floor((k + 1) * test_fraction + u) > \
        math.floor(k * test_fraction + u) else "Train"


def _indexed(d: Path, stem: str) -> dict[int, Path]:
    return {int(m.group(1)): p for p in d.glob(f"{stem}*.npy")
            if (m := re.fullmatch(rf"{stem}(\d+)\.npy", p.name))}


def _load(path: Path, shape_rule: str, ok) -> np.ndarray:
    try:
        a = np.load(path, allow_pickle=False)
    except Exception as exc:
        raise DatasetError(f"{path}: not a readable .npy file ({exc})") from None
    if not ok(a.shape):
        raise DatasetError(f"{path}: shape {a.shape}, expected {shape_rule}")
    if not np.issubdtype(a.dtype, np.number) or not np.isfinite(a).all():
        raise DatasetError(f"{path}: holds NaN, inf or non-numbers")
    return a


def _contiguous(files: dict[int, Path], count: int, d: Path, stem: str) -> list[Path]:
    for j in range(count):
        if j not in files:
            raise DatasetError(f"{d / f'{stem}{j}.npy'}: missing")
    return [files[j] for j in range(count)]


def read_trajectory(ref: TrajectoryRef, split: str) -> Demo:
    """One trajectory as a Demo (yaw converted from rz); DatasetError names the first
    missing or malformed file."""
    d = ref.path
    state_files = _indexed(d, "state")
    if not state_files:
        raise DatasetError(f"{d / 'state0.npy'}: missing (no states in this trajectory)")
    n_states = max(state_files) + 1
    states = []
    for p in _contiguous(state_files, n_states, d, "state"):
        states.append(_load(p, "(N, 3)", lambda s: len(s) == 2 and s[1] == 3 and s[0] > 0))
        if states[-1].shape != states[0].shape:      # one point count per trajectory
            raise DatasetError(f"{p}: shape {states[-1].shape}, expected {states[0].shape} "
                               "as state0")
    action_files = _indexed(d, "action")
    if len(action_files) != n_states - 1 or (action_files and max(action_files) != n_states - 2):
        first_missing = next((j for j in range(n_states - 1) if j not in action_files), None)
        where = (f"; first missing: action{first_missing}.npy" if first_missing is not None
                 else f"; extra: action{max(action_files)}.npy")
        raise DatasetError(f"{d}: {n_states} states and {len(action_files)} actions (action j "
                           f"leads from state j to state j+1, so {n_states - 1} expected)"
                           + where)
    center_files = _indexed(d, "pcl_center")
    centers = None
    if center_files:          # optional, but all or none
        centers = np.stack([_load(p, "(3,)", lambda s: math.prod(s) == 3).reshape(3)
                            for p in _contiguous(center_files, n_states, d, "pcl_center")])
    goal_path = next((d / g for g in GOAL_FILES if (d / g).is_file()), None) \
        or next((ref.shape_dir / g for g in GOAL_FILES if (ref.shape_dir / g).is_file()), None)
    if goal_path is None:
        raise DatasetError(f"{d / GOAL_FILE}: missing (no goal: looked for "
                           f"{', '.join(GOAL_FILES)} here and in {ref.shape_dir})")
    goal = _load(goal_path, "(M, 3)", lambda s: len(s) == 2 and s[1] == 3 and s[0] > 0)
    # Our writer before the authors' convention: goal.npy, no pcl_center, yaw stored as is.
    legacy = goal_path.name == "goal.npy" and centers is None
    actions = [action_from_file(_load(p, "5 values", lambda s: math.prod(s) == 5), legacy)
               for p in _contiguous(action_files, n_states - 1, d, "action")]
    return Demo(ref.shape, split, d.name, np.stack(states).astype(np.float32),
                np.stack(actions).reshape(-1, 5), goal.astype(np.float32), centers, d)


def read_demos(root, shapes=None, splits=None, seed: int = 0, test_fraction: float = 0.2
               ) -> list[Demo]:
    """Every trajectory under root, whatever the layout (module docstring).

    shapes: directory names or goal names to keep (case-insensitive). splits: the splits to
    return (None: all); a requested split that has no trajectory for a shape is an error, as
    is a dataset with no trajectory at all. A flat layout is split trajectory by trajectory
    (``split_of``: about ``test_fraction`` of them in Test, which ones by ``seed``).
    """
    root = Path(root)
    refs = find_trajectories(root)
    if shapes:
        wanted = {SHAPE_DIRS.get(s.lower(), s).lower() for s in shapes}
        refs = [r for r in refs if r.shape.lower() in wanted]
    if not refs:
        raise DatasetError(f"no Trajectory<k> directories under {root}"
                           + (f" for shapes {list(shapes)}" if shapes else "")
                           + " (expected <Shape>/{Train,Test}/Trajectory<k>, or "
                           "Trajectory<k> directly in a shape directory)")
    by_shape: dict[Path, list[TrajectoryRef]] = {}
    for r in refs:
        by_shape.setdefault(r.shape_dir, []).append(r)
    demos = []
    for shape_dir, shape_refs in by_shape.items():
        if shape_refs[0].split is None:
            assigned = [split_of(r.shape, r.path.name, test_fraction, seed) for r in shape_refs]
        else:
            assigned = [r.split for r in shape_refs]
        for split in splits or ():
            if split not in assigned:
                raise DatasetError(
                    f"{shape_dir}: no {split} trajectories"
                    + (f" ({shape_dir / split} missing or empty)" if shape_refs[0].split
                       else f" ({len(shape_refs)} trajectories, split by index at "
                            f"test_fraction {test_fraction}, seed {seed})"))
        for r, split in zip(shape_refs, assigned):
            if splits is None or split in splits:
                demos.append(read_trajectory(r, split))
    return demos
