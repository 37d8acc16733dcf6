"""sculpt-dataset: inspect, check, convert and split demonstration datasets.

    sculpt-dataset info DATA [--render OUT_DIR]        shapes, splits, trajectories, grasps,
                                                        action ranges; a PNG strip each
    sculpt-dataset validate DATA                       read everything; exit 1 naming the
                                                        first bad file
    sculpt-dataset from-official SRC --out DST [--shape NAME]   the authors' release -> ours
    sculpt-dataset from-bags BAG... --out DST --shape NAME [--split Train|Test] [--again]
                                                        recorded episodes (loop, teach node),
                                                        or record directories of them; ones
                                                        the dataset holds are skipped
    sculpt-dataset split DATA [--test-fraction 0.2] [--seed 0] [--out DST]

Files are in the authors' layout either way (sculpt_core.demo_files); the reading and
writing is there, the episode -> demonstration conversion here (it needs sculpt_robot.bag,
and sculpt_policy must not depend on sculpt_robot).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import shutil
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sculpt_core.demo_files import (SHAPE_DIRS, SPLITS, Demo, DatasetError,
                                      find_trajectories, layout_of, read_demos,
                                      trajectory_index, write_demo, split_of)

from sculpt_robot.bag import FUSED_TOPIC, GOAL_TOPIC, GRASP_TOPIC, read_episode


# ---------------------------------------------------------------- episodes -> demonstrations

def episode_demo(path, shape: str, split: str = "Train", log=print) -> Demo:
    """One recorded episode (goal, a fused cloud per state, the executed grasps) as a Demo.

    A state captured again before any grasp replaces the earlier one (the policy saw the
    last); a grasp with no state after it (episode aborted mid-way) is dropped.
    """
    from sculpt_msgs_py.grasp import grasp_to_vector
    from sculpt_msgs_py.point_cloud2 import cloud_to_arrays
    path = Path(path)
    goal, states, actions = None, [], []
    for topic, stamp, msg in read_episode(path, {GOAL_TOPIC, FUSED_TOPIC, GRASP_TOPIC}):
        if topic == GOAL_TOPIC:
            goal = cloud_to_arrays(msg, with_rgb=False).xyz
        elif topic == FUSED_TOPIC:
            xyz = cloud_to_arrays(msg, with_rgb=False).xyz
            if len(states) == len(actions) + 1:
                states[-1] = xyz
            else:
                states.append(xyz)
        elif topic == GRASP_TOPIC:
            if len(states) != len(actions) + 1:
                raise DatasetError(f"{path}: a grasp at {stamp} ns with no state before it")
            actions.append(grasp_to_vector(msg))
    if goal is None:
        raise DatasetError(f"{path}: no goal cloud ({GOAL_TOPIC}) in the episode")
    if len(actions) == len(states) and actions:
        log(f"{path}: last grasp has no state after it (episode aborted); dropped")
        actions.pop()
    if not actions:
        raise DatasetError(f"{path}: no grasp with a state before and after it")
    sizes = {len(s) for s in states}
    if len(sizes) != 1:
        raise DatasetError(f"{path}: states of different sizes {sorted(sizes)} (the fused "
                           "cloud has a fixed point count)")
    return Demo(shape, split, path.name, np.stack(states).astype(np.float32),
                np.stack(actions), goal.astype(np.float32), path=path)


def expand_episodes(paths) -> list[Path]:
    """Episode directories (holding .mcap) as given, or the episodes inside a record directory
    (sorted; the .unfinished originals that a repair kept are skipped)."""
    episodes = []
    for p in map(Path, paths):
        if p.name.endswith(".unfinished"):      # a repaired episode's original (a shell glob
            continue                            # such as x_* names both)
        if any(p.glob("*.mcap")):
            episodes.append(p)
            continue
        inner = sorted(q for q in p.iterdir() if q.is_dir() and any(q.glob("*.mcap"))
                       and not q.name.endswith(".unfinished")) if p.is_dir() else []
        if not inner:
            raise DatasetError(f"{p}: neither an episode (no .mcap) nor a directory of them")
        episodes += inner
    return episodes


def next_index(dst: Path, shape: str) -> int:
    """First trajectory index not used by any split of that shape (appending never
    overwrites, and indices stay unique across Train and Test)."""
    used = [trajectory_index(p) for p in (dst / shape).glob("**/Trajectory*") if p.is_dir()]
    return max(used, default=-1) + 1


# Written by from-bags into each trajectory it adds: where it came from, and a fingerprint of
# its content, by which a later from-bags knows the episode is already in the dataset.
PROVENANCE_FILE = "episode.json"


def fingerprint(demo: Demo) -> str:
    """sha256 of a converted episode's goal, states and grasps (what the dataset stores)."""
    h = hashlib.sha256()
    for array in (demo.goal.astype(np.float32), demo.states.astype(np.float32),
                  np.asarray(demo.actions, np.float64)):
        h.update(str(array.shape).encode())
        h.update(np.ascontiguousarray(array).tobytes())
    return h.hexdigest()


def held_episodes(dst: Path) -> dict[str, Path]:
    """Fingerprint -> trajectory directory, for every trajectory of dst that from-bags wrote
    (any shape, any split: `split` moves the file with its directory)."""
    if not dst.is_dir():
        return {}
    held = {}
    for ref in find_trajectories(dst):
        record = ref.path / PROVENANCE_FILE
        if record.is_file():
            held[json.loads(record.read_text())["fingerprint"]] = ref.path
    return held


def from_bags(bags, dst: Path, shape: str, split: str | None = None, log=print,
              again: bool = False) -> list[Path]:
    """Append each episode as a trajectory of dst/<shape>/ (flat layout unless split given:
    the reader then splits each trajectory by its index, or `split` makes it permanent).
    An episode the dataset already holds (same content, whatever its bag is called now) is
    skipped, saying where it is, unless ``again``; the trajectories written (none when every
    episode was held)."""
    shape = SHAPE_DIRS.get(shape.lower(), shape)
    existing = [r for r in find_trajectories(dst) if r.shape == shape] if dst.is_dir() else []
    if existing and (existing[0].split is None) != (split is None):
        raise DatasetError(f"{dst / shape} is in the {layout_of(existing)} layout; "
                           + ("pass --split Train|Test" if split is None else "omit --split"))
    # Every episode converted before anything is written: a bad one (a crashed teach session
    # has no goal, a truncated bag) is named and skipped, never leaves a half-written batch.
    held = held_episodes(dst)
    demos, duplicates = [], 0
    for bag in tqdm(expand_episodes(bags), desc="episodes", unit="episode"):
        try:
            demo = episode_demo(bag, shape, split or "Train", log)
        except Exception as exc:         # rosbags, mcap and our own errors alike
            log(f"skipping {bag}: {type(exc).__name__}: {exc}")
            continue
        key = fingerprint(demo)
        if key in held and not again:
            log(f"skipping {bag}: already in the dataset as {held[key]} (--again adds it "
                "once more)")
            duplicates += 1
            continue
        held[key] = bag
        demos.append((demo, key))
    if not demos and not duplicates:
        raise DatasetError("no episode could be converted")
    k, written = next_index(dst, shape), []
    for demo, key in demos:
        path = write_demo(dst, shape, split, k, demo.states, demo.actions, demo.goal)
        (path / PROVENANCE_FILE).write_text(json.dumps(
            {"episode": demo.name, "fingerprint": key}, indent=1) + "\n")
        written.append(path)
        k += 1
    return written


def from_official(src: Path, dst: Path, shape: str | None = None, seed: int = 0,
                  test_fraction: float = 0.2) -> list[Path]:
    """The authors' release (any layout the reader knows) -> dst in the split layout."""
    demos = read_demos(src, seed=seed, test_fraction=test_fraction)
    shapes = sorted({d.shape for d in demos})
    if shape and len(shapes) > 1:
        raise DatasetError(f"{src} holds shapes {shapes}; --shape renames only one")
    return write_split(demos, dst, rename=SHAPE_DIRS.get(shape.lower(), shape) if shape
                       else None)


def write_split(demos: list[Demo], dst: Path, rename: str | None = None) -> list[Path]:
    """Write demos in the split layout, numbered 0.. per shape (Train first), so that names
    never collide (a release may have Train/Trajectory0 and Test/Trajectory0)."""
    written, counters = [], {}
    ordered = sorted(demos, key=lambda d: (d.shape, SPLITS.index(d.split),
                                           trajectory_index(Path(d.name))))
    for d in tqdm(ordered, desc="trajectories", unit="traj"):
        shape = rename or d.shape
        k = counters[shape] = counters.get(shape, -1) + 1
        written.append(write_demo(dst, shape, d.split, k, d.states, d.actions, d.goal))
    return written


def resplit(demos: list[Demo], test_fraction: float, seed: int) -> list[Demo]:
    """Train/Test again for every demo, whatever split it had: the flat layout's rule
    (``split_of``, by each trajectory's shape and name)."""
    for d in demos:
        d.split = split_of(d.shape, d.name, test_fraction, seed)
    return demos


def split_in_place(data: Path, test_fraction: float, seed: int) -> dict[str, int]:
    """Move a flat dataset's Trajectory directories into Train/ and Test/: the split that
    reading it flat gives (``split_of``), now fixed on disk."""
    refs = find_trajectories(data)
    if not refs:
        raise DatasetError(f"no Trajectory<k> directories under {data}")
    if layout_of(refs) == "split":
        raise DatasetError(f"{data} is already split; re-split into a new dataset with --out")
    counts = {s: 0 for s in SPLITS}
    for r in refs:
        split = split_of(r.shape, r.path.name, test_fraction, seed)
        (r.shape_dir / split).mkdir(exist_ok=True)
        shutil.move(str(r.path), str(r.shape_dir / split / r.path.name))
        counts[split] += 1
    return counts


# ---------------------------------------------------------------- info and render

def summary(demos: list[Demo]) -> str:
    lines = []
    for shape in sorted({d.shape for d in demos}):
        of_shape = [d for d in demos if d.shape == shape]
        counts = {s: sum(d.split == s for d in of_shape) for s in SPLITS}
        grasps = [len(d.actions) for d in of_shape]
        a = np.concatenate([d.actions for d in of_shape])
        points = sorted({d.states.shape[1] for d in of_shape})
        lines.append(f"{shape}: {len(of_shape)} trajectories (Train {counts['Train']}, Test "
                     f"{counts['Test']}), {sum(grasps)} grasps ({min(grasps)}-{max(grasps)} "
                     f"per trajectory), {'/'.join(map(str, points))} points per state")
        for i, (name, unit, scale) in enumerate((("x", "m", 1), ("y", "m", 1), ("z", "m", 1),
                                                 ("yaw", "deg", 180 / math.pi),
                                                 ("width", "mm", 1000))):
            lines.append(f"  {name:5s} {a[:, i].min() * scale:+9.3f} .. "
                         f"{a[:, i].max() * scale:+9.3f} {unit}")
        with_centers = [d for d in of_shape if d.centers is not None]
        if with_centers:     # the policy centres on the centroid; say how far theirs is
            off = max(float(np.linalg.norm(d.centers - d.states.mean(axis=1), axis=1).max())
                      for d in with_centers)
            lines.append(f"  pcl_center in {len(with_centers)} trajectories, at most "
                         f"{off * 1000:.1f} mm from the state centroid")
        for s in SPLITS:
            if counts[s] == 0:
                lines.append(f"  warning: no {s} trajectories")
    return "\n".join(lines)


def render_strip(demo: Demo, out: Path) -> Path:
    """Top-down scatter of each state, the grasp that follows it (closing axis, finger
    positions), and the goal at the end; one PNG per trajectory."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    clouds = list(demo.states) + [demo.goal]
    fig, axes = plt.subplots(1, len(clouds), figsize=(2.2 * len(clouds), 2.5), squeeze=False)
    allxy = np.concatenate([c[:, :2] for c in clouds])
    lo, hi = allxy.min(0), allxy.max(0)
    pad = 0.2 * float((hi - lo).max()) + 1e-3
    for j, (ax, cloud) in enumerate(zip(axes[0], clouds)):
        ax.scatter(cloud[:, 0], cloud[:, 1], s=0.5, c=cloud[:, 2], cmap="viridis")
        if j < len(demo.actions):
            x, y, _, yaw, width = demo.actions[j]
            half = max(width, 0.005) / 2 * np.array([math.cos(yaw), math.sin(yaw)])
            ax.plot([x - half[0], x + half[0]], [y - half[1], y + half[1]], "r-o", ms=3)
            ax.set_title(f"s{j} yaw {math.degrees(yaw):+.0f}", fontsize=8)
        else:
            ax.set_title("goal" if j == len(clouds) - 1 else f"s{j}", fontsize=8)
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"{demo.shape}/{demo.split}/{demo.name}", fontsize=9)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{demo.shape}_{demo.split}_{demo.name}.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


# ---------------------------------------------------------------- command line

def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="sculpt-dataset", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("info", help="shapes, splits, trajectories, grasps, action ranges")
    p.add_argument("data", type=Path)
    p.add_argument("--render", type=Path, metavar="OUT_DIR", help="a PNG strip per trajectory")
    p = sub.add_parser("validate", help="read every file; exit 1 naming the first bad one")
    p.add_argument("data", type=Path)
    p = sub.add_parser("from-official", help="the authors' dataset -> ours (split layout)")
    p.add_argument("src", type=Path)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--shape", help="name for the one shape in SRC (x, line, cone or any)")
    p = sub.add_parser("from-bags", help="recorded episodes -> trajectories of one shape")
    p.add_argument("bags", type=Path, nargs="+", metavar="BAG",
                   help="episode directories, or record directories holding them")
    p.add_argument("--out", type=Path, required=True, help="dataset to append to")
    p.add_argument("--shape", required=True, help="x, line, cone (-> X, Line, Cone) or any")
    p.add_argument("--split", choices=SPLITS,
                   help="write into this split (default: flat, each trajectory split by its "
                        "index when read)")
    p.add_argument("--again", action="store_true",
                   help="add episodes the dataset already holds once more")
    p = sub.add_parser("split", help="Train/Test split of a flat dataset (in place or --out)")
    p.add_argument("data", type=Path)
    p.add_argument("--out", type=Path, help="write a new split dataset here instead")
    for name in ("info", "validate", "from-official", "split"):
        sub.choices[name].add_argument("--test-fraction", type=float, default=0.2,
                                       help="the share of Test trajectories (flat layouts)")
        sub.choices[name].add_argument("--seed", type=int, default=0,
                                       help="which trajectories go to Test (flat layouts)")
    args = parser.parse_args(argv)
    try:
        return _run(args)
    except (DatasetError, OSError, ValueError) as exc:
        print(f"sculpt-dataset {args.command}: {exc}", file=sys.stderr)
        return 1


def _run(args) -> int:
    if args.command in ("info", "validate"):
        demos = read_demos(args.data, seed=args.seed, test_fraction=args.test_fraction)
        layout = layout_of(find_trajectories(args.data))
        print(f"{args.data}: {layout} layout" + (f" (split by index, seed {args.seed}, test fraction "
                                                 f"{args.test_fraction})" if layout == "flat"
                                                 else ""))
        print(summary(demos))
        if args.command == "validate":
            print(f"OK: {len(demos)} trajectories read without error")
        elif args.render:
            for d in tqdm(demos, desc="render", unit="traj"):
                render_strip(d, args.render)
            print(f"wrote {len(demos)} strips to {args.render}")
    elif args.command == "from-official":
        written = from_official(args.src, args.out, args.shape, args.seed, args.test_fraction)
        print(f"wrote {len(written)} trajectories to {args.out}")
        print(summary(read_demos(args.out)))
    elif args.command == "from-bags":
        written = from_bags(args.bags, args.out, args.shape, args.split, again=args.again)
        if written:
            print(f"wrote {len(written)} trajectories: {written[0].parent}/"
                  f"{{{', '.join(p.name for p in written)}}}")
        else:
            print(f"nothing new: {args.out} holds every episode given")
    elif args.command == "split":
        if args.out:
            write_split(resplit(read_demos(args.data), args.test_fraction, args.seed), args.out)
            print(summary(read_demos(args.out)))
        else:
            counts = split_in_place(args.data, args.test_fraction, args.seed)
            print(f"{args.data}: Train {counts['Train']}, Test {counts['Test']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
