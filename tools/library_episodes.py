"""Library episodes to compare a change against: each case's seed, grasps, CD after every grasp
and final metrics, as JSON; with --compare, the cases that differ from an earlier run.

    OMP_NUM_THREADS=1 .venv/bin/python tools/library_episodes.py out/episodes_after.json \
        [--compare before.json]

One torch thread in both runs: two threads reduce in another order (grasps differ by ~1e-7 m,
enough for the MPM clay to end elsewhere after a few grasps).

The cases: the multi-goal diffusion policy, ACT and the heuristic on every goal on the voxel
clay (seconds each), and one episode of each on the MPM clay; camera observation, cap 15, the
evaluation's seeds (sculpt_eval.episodes.run_episode, the loop the sculpt_loop node runs).
A refactor that changes no behaviour gives identical records.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from sculpt_core.goals import load_goal
from sculpt_eval.episodes import run_episode
from sculpt_policy.registry import make_predictor
from sculpt_sim.simulated_cell import SimulatedCell

POLICIES = ("models/compact", "heuristic:radial", "models/act_compact")
CASES = [("voxel", p, s, 1000) for p in POLICIES for s in ("x", "line", "cone")] + [
    ("mpm", "models/compact", "x", 1000), ("mpm", "heuristic:radial", "line", 1001),
    ("mpm", "models/act_compact", "cone", 1002)]
KEPT = ("seed", "grasps", "chamfer_per_grasp", "n_grasps", "stop_reason", "chamfer", "emd",
        "hausdorff")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--compare", type=Path, help="an earlier run's JSON")
    args = parser.parse_args(argv)
    sims, predictors, records = {}, {}, {}
    for clay, spec, shape, seed in CASES:
        sim = sims.setdefault(clay, SimulatedCell(seed=0, backend=clay))
        predictor = predictors.setdefault(spec, make_predictor(spec))
        t0 = time.time()
        record = run_episode(sim, predictor, load_goal(shape), seed, 15, "cameras")
        key = f"{clay}|{spec}|{shape}|{seed}"
        records[key] = {k: record[k] for k in KEPT}
        print(f"{key}: {record['n_grasps']} grasps, CD {record['chamfer']:.6f}, "
              f"{time.time() - t0:.0f} s", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(records, indent=1))
    if args.compare:
        before = json.loads(args.compare.read_text())
        differ = [k for k in records if before.get(k) != records[k]]
        print(f"{len(records) - len(differ)} of {len(records)} cases identical to "
              f"{args.compare}" + (f"; differ: {', '.join(differ)}" if differ else ""))


if __name__ == "__main__":
    main()
