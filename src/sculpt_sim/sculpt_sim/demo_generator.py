"""Generate scripted demonstrations (and the goals) in the SculptDiff dataset layout.

    sculpt-gen-demos OUT_DIR [--per-shape 10] [--shapes x line cone] [--observation cameras]
    sculpt-gen-demos --make-goals      # rewrite config/goals/{x,line,cone}.npy

The files mean what the authors' mean (sculpt_policy.demo_files: rz is the hand's rotation,
the goal is in each trajectory), so their loader reads them too.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sculpt_msgs_py.goals import goals_dir, load_goal
from sculpt_policy.demo_files import SHAPE_DIRS, write_demo
from sculpt_policy.metrics import all_metrics

from .expert import SHAPES, demonstration
from .simulated_cell import SimulatedCell


def run_demonstration(sim: SimulatedCell, grasps: np.ndarray, observation: str):
    """States (before each grasp and after the last) and per-grasp simulation times."""
    states, times = [sim.observe(mode=observation)], []
    for g in grasps:
        t0 = time.perf_counter()
        sim.grasp(g)
        times.append(time.perf_counter() - t0)
        states.append(sim.observe(mode=observation))
    return np.stack(states), times


def make_goals(seed: int = 0) -> None:
    out = goals_dir()
    out.mkdir(parents=True, exist_ok=True)
    sim = SimulatedCell(seed=seed)
    for shape in SHAPES:
        sim.reset(seed)
        for g in demonstration(shape, sim.cell.stage.centre, sim.cell.stage.top_z, None):
            sim.grasp(g)
        np.save(out / f"{shape}.npy", sim.observe(mode="cameras").astype(np.float32))
        print(f"wrote {out / (shape + '.npy')}")


def generate(out: Path, per_shape: int, shapes, observation: str, seed: int,
             test_fraction: float = 0.2) -> dict:
    rng = np.random.default_rng(seed)
    sim = SimulatedCell(seed=seed)
    report = {}
    n_test = max(1, int(round(per_shape * test_fraction))) if per_shape > 1 else 0
    for shape in shapes:
        goal = load_goal(shape)
        name = SHAPE_DIRS[shape]
        finals, times = [], []
        for k in tqdm(range(per_shape), desc=f"{shape} demos", unit="demo"):
            sim.reset(int(rng.integers(1 << 31)), jitter=0.002)
            grasps = demonstration(shape, sim.cell.stage.centre, sim.cell.stage.top_z, rng)
            states, t = run_demonstration(sim, grasps, observation)
            split = "Test" if k >= per_shape - n_test else "Train"
            write_demo(out, name, split, k, states, grasps, goal)
            finals.append(all_metrics(states[-1], goal))
            times += t
        report[shape] = {m: [float(np.mean([f[m] for f in finals])),
                             float(np.std([f[m] for f in finals]))] for m in finals[0]}
        report[shape]["grasp_time_s"] = [float(np.mean(times)), float(np.max(times))]
    return report


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[1])
    parser.add_argument("out", nargs="?", type=Path)
    parser.add_argument("--per-shape", type=int, default=10)
    parser.add_argument("--shapes", nargs="*", default=list(SHAPES), choices=SHAPES)
    parser.add_argument("--observation", choices=("cameras", "truth"), default="cameras",
                        help="cameras: virtual D415s + fusion (as the real cell); truth: fast")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--make-goals", action="store_true")
    args = parser.parse_args(argv)
    if args.make_goals:
        make_goals(args.seed)
        return
    if args.out is None:
        parser.error("OUT_DIR is required unless --make-goals")
    report = generate(args.out, args.per_shape, args.shapes, args.observation, args.seed)
    (args.out / "expert_report.json").write_text(json.dumps(report, indent=2))
    for shape, r in report.items():
        print(f"{shape:5s} expert vs goal: CD {r['chamfer'][0]:.4f} +- {r['chamfer'][1]:.4f}  "
              f"EMD {r['emd'][0]:.4f} +- {r['emd'][1]:.4f}  Hausdorff {r['hausdorff'][0]:.4f} "
              f"+- {r['hausdorff'][1]:.4f}  (grasp sim {r['grasp_time_s'][0] * 1000:.0f} ms "
              f"mean, {r['grasp_time_s'][1] * 1000:.0f} ms max)")


if __name__ == "__main__":
    main()
