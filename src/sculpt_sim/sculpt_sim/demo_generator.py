"""Generate scripted demonstrations (and the goals) in the SculptDiff dataset layout.

    sculpt-gen-demos OUT_DIR [--per-shape 10] [--shapes x line cone] [--observation cameras]
                     [--clay mpm|voxel] [--seed S] [--first-index K] [--workers N]
                     [--ray-address HOST:PORT]
    sculpt-gen-demos --make-goals [OUT_DIR] [--shapes ...]   # rewrite config/goals/<shape>.npy
                                   # (or write them to OUT_DIR); also the unseen 't', 'l'


The clay is the faithful MPM clay unless ``--clay voxel`` (a smoke-test backend: its shapes
are not clay's). A goal is the most typical final state of the expert on that clay: the
medoid (least mean Chamfer distance to the others) of ``--goal-candidates`` randomised
demonstrations from the default block, seen through the virtual cameras and fusion.

The files mean what the authors' mean (sculpt_core.demo_files: rz is the hand's rotation,
the goal is in each trajectory), so their loader reads them too. A larger dataset grows in
batches: ``--seed 1 --first-index 10`` adds Trajectory10.. to a ``--seed 0`` dataset. Each
demonstration is drawn from (seed, shape, index) alone, so ``--workers N`` (Ray) writes the
files one worker writes.
"""
from __future__ import annotations

import argparse
import functools
import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sculpt_core.cell_config import load_cell
from sculpt_core.goals import goals_dir, load_goal
from sculpt_core.demo_files import SHAPE_DIRS, write_demo
from sculpt_core.metrics import all_metrics

from .clay import BACKENDS, DEFAULT_BACKEND
from .expert import SHAPES, UNSEEN_SHAPES, demonstration
from .fanout import run_jobs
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


def medoid(clouds) -> tuple[int, np.ndarray]:
    """Index of the cloud with the least summed Chamfer distance to the others, and the
    pairwise distance matrix."""
    from sculpt_core.metrics import chamfer
    n = len(clouds)
    d = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            d[i, j] = d[j, i] = chamfer(clouds[i], clouds[j])
    return int(np.argmin(d.sum(axis=1))), d


def make_goals(seed: int = 0, clay: str = DEFAULT_BACKEND, candidates: int = 6,
               out: Path | None = None, shapes=SHAPES) -> dict:
    out = out or goals_dir()
    out.mkdir(parents=True, exist_ok=True)
    sim = SimulatedCell(seed=seed, backend=clay)
    rng = np.random.default_rng(seed)
    report = {}
    for shape in shapes:
        finals = []
        for _ in tqdm(range(candidates), desc=f"{shape} goal candidates", unit="demo"):
            sim.reset(int(rng.integers(1 << 31)))
            grasps = demonstration(shape, sim.cell.stage.centre, sim.cell.stage.top_z, rng)
            for g in grasps:
                sim.grasp(g)
            finals.append(sim.observe(mode="cameras").astype(np.float32))
        best, d = medoid(finals)
        np.save(out / f"{shape}.npy", finals[best])
        others = np.delete(d[best], best)
        report[shape] = {"candidates": candidates, "cd_to_medoid": [float(others.mean()),
                                                                    float(others.std())]}
        print(f"wrote {out / (shape + '.npy')}: the medoid of {candidates}, CD of the others "
              f"to it {others.mean():.4f} +- {others.std():.4f}")
    return report


def render_demo(path: Path, states, grasps, goal, stage_top: float) -> None:
    """Start, the state after each grasp (the grasp drawn on the panel before it) and the goal."""
    from .render import render_strip
    titles = ["start"] + [f"grasp {k + 1}" for k in range(len(grasps))] + ["goal"]
    render_strip(list(states) + [goal], path, titles,
                 grasps=list(grasps) + [None, None], base_z=stage_top)


def render_goals(path: Path, stage_top: float, shapes=SHAPES) -> None:
    from .render import render_strip
    render_strip([load_goal(s) for s in shapes], path, list(shapes), base_z=stage_top)


class DemoWorker:
    """Runs (shape, index) jobs in its own simulated cell: the expert's demonstration drawn from
    (seed, shape, index) alone, so any worker, in any order, draws the same one. A worker of
    sculpt_sim.fanout; the files are written by the caller."""

    def __init__(self, seed: int, observation: str, clay: str, fixed_order: bool):
        self.seed, self.observation, self.fixed_order = seed, observation, fixed_order
        self.sim = SimulatedCell(seed=seed, backend=clay)

    def __call__(self, job) -> dict:
        shape, index = job
        rng = np.random.default_rng([self.seed, SHAPES.index(shape), index])
        self.sim.reset(int(rng.integers(1 << 31)), jitter=0.002)
        grasps = demonstration(shape, self.sim.cell.stage.centre, self.sim.cell.stage.top_z,
                               rng, fixed_order=self.fixed_order)
        states, times = run_demonstration(self.sim, grasps, self.observation)
        return {"states": states, "grasps": grasps, "times": times}


def generate(out: Path, per_shape: int, shapes, observation: str, seed: int,
             test_fraction: float = 0.2, clay: str = DEFAULT_BACKEND,
             render: Path | None = None, fixed_order: bool = False,
             first_index: int = 0, workers: int = 1, ray_address: str | None = None) -> dict:
    """``per_shape`` demonstrations of each shape, the last ``test_fraction`` of them in Test.
    They are numbered from ``first_index``: batches drawn with other seeds can be added to one
    dataset (Trajectory10.. beside 0..9), each batch split 80/20 on its own. ``workers`` /
    ``ray_address``: over Ray (sculpt_sim.fanout), the same files as one worker."""
    n_test = max(1, int(round(per_shape * test_fraction))) if per_shape > 1 else 0
    goals = {shape: load_goal(shape) for shape in shapes}
    finals = {shape: [] for shape in shapes}
    times = {shape: [] for shape in shapes}
    stage_top = load_cell().stage.top_z

    def write(job, demo):
        shape, index = job
        k = index - first_index
        split = "Test" if k >= per_shape - n_test else "Train"
        write_demo(out, SHAPE_DIRS[shape], split, index, demo["states"], demo["grasps"],
                   goals[shape])
        if render is not None and k == 0:
            render.mkdir(parents=True, exist_ok=True)
            render_demo(render / f"expert_{shape}.png", demo["states"], demo["grasps"],
                        goals[shape], stage_top)
        finals[shape].append(all_metrics(demo["states"][-1], goals[shape]))
        times[shape] += demo["times"]

    jobs = [(shape, first_index + k) for shape in shapes for k in range(per_shape)]
    run_jobs(jobs, functools.partial(DemoWorker, seed, observation, clay, fixed_order),
             workers, ray_address, write, "demonstrations", "demo")
    report = {}
    for shape in shapes:
        report[shape] = {m: [float(np.mean([f[m] for f in finals[shape]])),
                             float(np.std([f[m] for f in finals[shape]]))]
                         for m in finals[shape][0]}
        report[shape]["grasp_time_s"] = [float(np.mean(times[shape])),
                                         float(np.max(times[shape]))]
    return report


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[1])
    parser.add_argument("out", nargs="?", type=Path)
    parser.add_argument("--per-shape", type=int, default=10)
    parser.add_argument("--shapes", nargs="*", default=list(SHAPES),
                        choices=SHAPES + UNSEEN_SHAPES, help=f"demonstrations: of {SHAPES}; "
                        f"--make-goals also of the goals no demonstration shows {UNSEEN_SHAPES}")
    parser.add_argument("--observation", choices=("cameras", "truth"), default="cameras",
                        help="cameras: virtual D415s + fusion (as the real cell); truth: fast")
    parser.add_argument("--clay", choices=BACKENDS, default=DEFAULT_BACKEND,
                        help="mpm: the faithful clay; voxel: smoke tests only")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--first-index", type=int, default=0, metavar="K",
                        help="number the trajectories from K, to add a batch (another --seed) "
                             "to an existing dataset; its report is expert_report_K.json")
    parser.add_argument("--fixed-order", action="store_true",
                        help="every demonstration in the canonical stage order (jitter only)")
    parser.add_argument("--make-goals", action="store_true")
    parser.add_argument("--goal-candidates", type=int, default=6)
    parser.add_argument("--workers", type=int, default=1,
                        help="demonstrations in parallel (Ray, one core each; the same files)")
    parser.add_argument("--ray-address", help="a running Ray cluster's address: --workers "
                        "actors spread over its machines")
    parser.add_argument("--render", type=Path, metavar="DIR",
                        help="PNGs with height maps: goals.png (--make-goals), or the first "
                             "demonstration of each shape, expert_<shape>.png")
    args = parser.parse_args(argv)
    if args.make_goals:
        make_goals(args.seed, args.clay, args.goal_candidates, out=args.out, shapes=args.shapes)
        if args.render:
            args.render.mkdir(parents=True, exist_ok=True)
            render_goals(args.render / "goals.png", load_cell().stage.top_z, args.shapes)
        return
    if args.out is None:
        parser.error("OUT_DIR is required unless --make-goals")
    unseen = sorted(set(args.shapes) & set(UNSEEN_SHAPES))
    if unseen:
        parser.error(f"{unseen}: goals no demonstration shows (--make-goals only)")
    report = generate(args.out, args.per_shape, args.shapes, args.observation, args.seed,
                      clay=args.clay, render=args.render, fixed_order=args.fixed_order,
                      first_index=args.first_index, workers=args.workers,
                      ray_address=args.ray_address)
    name = f"expert_report_{args.first_index}.json" if args.first_index else "expert_report.json"
    (args.out / name).write_text(json.dumps(report, indent=2))
    for shape, r in report.items():
        print(f"{shape:5s} expert vs goal: CD {r['chamfer'][0]:.4f} +- {r['chamfer'][1]:.4f}  "
              f"EMD {r['emd'][0]:.4f} +- {r['emd'][1]:.4f}  Hausdorff {r['hausdorff'][0]:.4f} "
              f"+- {r['hausdorff'][1]:.4f}  (grasp sim {r['grasp_time_s'][0] * 1000:.0f} ms "
              f"mean, {r['grasp_time_s'][1] * 1000:.0f} ms max)")


if __name__ == "__main__":
    main()
