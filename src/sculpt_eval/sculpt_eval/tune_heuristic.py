"""sculpt-tune-heuristic: the heuristic's constants on the training goals only.

    sculpt-tune-heuristic [--grid layers=1,2,3 width_gain=2,4 ...] [--shapes x line cone]
        [--runs 1] [--workers 2] [--out out/tune_heuristic] [--clay mpm]

Every combination of the grid's values (fields of HeuristicConstants) sculpts each training
goal (config/goals: the medoids of the demonstrations) from ``--runs`` start blocks in the
simulated cell, cameras observing, the evaluation's loop and cap; the start seeds are
TUNING_SEED + run, which no evaluation uses (sculpt-eval's are 1000 + run). Prints every
setting's final CD per goal and their mean, best first, and writes results.json (resumable:
a setting's episode already there is not run again).
"""
from __future__ import annotations

import argparse
import dataclasses
import functools
import itertools
import json
from pathlib import Path

import numpy as np

from sculpt_core import loop
from sculpt_core.goals import load_goal
from sculpt_policy.baselines.heuristic import HeuristicConstants, HeuristicPolicy
from sculpt_sim.clay import BACKENDS, DEFAULT_BACKEND
from sculpt_sim.fanout import run_jobs
from sculpt_sim.simulated_cell import SimulatedCell

from .episodes import run_episode

TUNING_SEED = 5000
DEFAULT_GRID = {"layers": [1, 2, 3], "width_gain": [2.0, 4.0], "done_excess": [0.001, 0.002]}


def parse_grid(items: list[str]) -> dict:
    fields = {f.name: f.type for f in dataclasses.fields(HeuristicConstants)}
    grid = {}
    for item in items:
        key, eq, values = item.partition("=")
        if not eq or key not in fields:
            raise SystemExit(f"sculpt-tune-heuristic: {item!r} is not FIELD=V1,V2 with FIELD one"
                             f" of {sorted(fields)}")
        cast = int if fields[key] in (int, "int") else float
        grid[key] = [cast(v) for v in values.split(",")]
    return grid


def settings(grid: dict) -> list[dict]:
    keys = sorted(grid)
    return [dict(zip(keys, values)) for values in itertools.product(*(grid[k] for k in keys))]


def setting_name(setting: dict) -> str:
    return " ".join(f"{k}={v}" for k, v in sorted(setting.items()))


class TuneWorker:
    """(shape, setting, run) -> the episode's record, in its own simulated cell."""

    def __init__(self, clay: str, max_grasps: int):
        self.sim = SimulatedCell(seed=0, backend=clay)
        self.max_grasps = max_grasps

    def __call__(self, job) -> dict:
        shape, setting, run = job
        policy = HeuristicPolicy("auto", self.sim.cell, HeuristicConstants(**setting))
        return run_episode(self.sim, policy, load_goal(shape), TUNING_SEED + run,
                           self.max_grasps, "cameras")


def ranking(results: dict, shapes, names) -> list[tuple[str, float, dict]]:
    """(setting, mean final CD over goals, {goal: mean final CD}) best first."""
    rows = []
    for name in names:
        per = {s: float(np.mean([r["chamfer"] for r in results[s][name]])) for s in shapes
               if results.get(s, {}).get(name)}
        if len(per) == len(shapes):
            rows.append((name, float(np.mean(list(per.values()))), per))
    return sorted(rows, key=lambda r: r[1])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Tune the heuristic on the training goals.")
    parser.add_argument("--grid", nargs="*", default=[], metavar="FIELD=V1,V2")
    parser.add_argument("--shapes", nargs="+", default=["x", "line", "cone"])
    parser.add_argument("--runs", type=int, default=1)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--max-grasps", type=int, default=loop.LoopSettings.max_grasps)
    parser.add_argument("--clay", choices=BACKENDS, default=DEFAULT_BACKEND)
    parser.add_argument("--out", type=Path, default=Path("out/tune_heuristic"))
    args = parser.parse_args(argv)
    grid = {**DEFAULT_GRID, **parse_grid(args.grid)} if args.grid else dict(DEFAULT_GRID)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "results.json"
    results = json.loads(path.read_text()) if path.exists() else {}
    names = [setting_name(s) for s in settings(grid)]
    jobs = [(shape, setting, run) for shape in args.shapes for setting in settings(grid)
            for run in range(args.runs)
            if TUNING_SEED + run not in {r["seed"] for r in
                                         results.get(shape, {}).get(setting_name(setting), [])}]

    def save(job, record):
        shape, setting, _ = job
        results.setdefault(shape, {}).setdefault(setting_name(setting), []).append(record)
        path.write_text(json.dumps(results))

    run_jobs(jobs, functools.partial(TuneWorker, args.clay, args.max_grasps), args.workers,
             None, save, "tuning episodes", "episode")
    rows = ranking(results, args.shapes, names)
    lines = ["| setting | mean CD | " + " | ".join(args.shapes) + " | grasps |",
             "| --- | --- | " + " | ".join("---" for _ in args.shapes) + " | --- |"]
    for name, mean, per in rows:
        grasps = "/".join(str(round(np.mean([r["n_grasps"] for r in results[s][name]])))
                          for s in args.shapes)
        lines.append(f"| {name} | {mean:.4f} | " +
                     " | ".join(f"{per[s]:.4f}" for s in args.shapes) + f" | {grasps} |")
    table = "\n".join(lines)
    (args.out / "ranking.md").write_text(table + "\n")
    print(table)


if __name__ == "__main__":
    main()
