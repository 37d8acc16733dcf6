"""sculpt-eval: closed-loop evaluation in the simulated cell, tables like the paper's I/II.

    sculpt-eval --data DATA --out out/eval [--shapes x line cone] [--runs 10]
        [--policy NAME=SPEC ...] [--max-grasps 15] [--observation cameras|truth] [--ros]
        [--clay mpm|voxel] [--starts default|varied] [--replan-each-grasp] [--min-grasps K]
        [--workers N] [--ray-address HOST:PORT] [--merge OTHER_OUT ...]
        [--confusion-goals GOAL ...]
    sculpt-eval --cell --out out/cell_eval --policy NAME=SERVED_NAME ... [--data DATA]
        [--operator-timeout S]     # the paper's protocol on a running cell (cell_protocol.py)

Each policy (spec as for policy_server: a checkpoint dir, heuristic[:mode], vinn:ckpt:data;
or ``expert:{shape}``, the scripted expert's randomised plan, open loop; ``{shape}`` in a spec
is replaced by the shape, for single-goal policies) sculpts each shape
from a fresh block N times (seeds recorded) on the faithful MPM clay (``--clay voxel``: a fast
smoke test whose figures mean nothing about sculpting) through the loop library (sculpt_core.loop; the
same loop the ROS node runs), or with ``--ros`` through the whole ROS graph (sim_cell launch file:
cameras -> cloud_fusion -> policy_server -> gripper_driver, sculpt_loop's action; slower).
Without --policy: the policies of the paper's tables, point-cloud and image-based
(DEFAULT_POLICIES). The demonstrations themselves are scored
as the "demo" row, and the noise floor (two samplings of one surface) is reported.
Episodes run on ``--workers`` Ray workers (sculpt_sim.fanout; each episode seeded by its run
and its policy on one torch thread, so any worker gives the same record), saved as each ends.
Outputs in --out: results.json (every run, in seed order; the command resumes from it, and
``--merge`` adds other machines'), tables.md (with our rows beside the paper's: paper.py; the
confusion matrix also against ``--confusion-goals``, e.g. the training goals when the goals
evaluated are ones no demonstration shows), final_shapes.png (final clouds per policy next
to the goal), tsne.png (encoder embeddings of demonstration states coloured by state index,
the paper's Fig. 4).
"""
from __future__ import annotations

import argparse
import functools
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sculpt_core import loop
from sculpt_core.demo_files import SHAPE_DIRS, read_demos
from sculpt_core.goals import load_goal
from sculpt_core.metrics import all_metrics
from sculpt_core.paths import model_path
from sculpt_policy.registry import make_predictor, set_torch_threads
from sculpt_sim.clay import BACKENDS, DEFAULT_BACKEND
from sculpt_sim.expert import ScriptedExpert, demonstration
from sculpt_sim.fanout import run_jobs
from sculpt_sim.simulated_cell import SimulatedCell

from .aggregate import confusion, summarise
from .episodes import loop_record, run_episode, settings_mismatch
from .plots import cd_curves_png, final_shapes_png, tsne_png
from .paper import comparison_markdown
from .tables import markdown_tables

DEFAULT_POLICIES = {"diffusion (S)": "models/single_{shape}", "diffusion (M)": "models/compact",
                    "ACT (M)": "models/act_compact", "VINN": "vinn:models/compact:{data}",
                    "heuristic": "heuristic", "diffusion (M, image)": "models/image_compact",
                    "ACT (M, image)": "models/act_image_compact",
                    "VINN (image)": "vinn:models/image_compact:{data}"}


def resolve_spec(spec: str, shape: str, data: Path) -> str:
    return spec.replace("{shape}", shape).replace("{data}", str(data))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Closed-loop evaluation in the simulated cell.")
    parser.add_argument("--data", type=Path, help="demonstrations (the 'demo' row, VINN); "
                        "required but with --cell")
    parser.add_argument("--out", type=Path, default=Path("out/eval"))
    parser.add_argument("--shapes", nargs="+", default=list(SHAPE_DIRS))
    parser.add_argument("--runs", type=int, help="episodes per goal and policy (default 10; "
                        "with --cell 5, the paper's protocol)")
    parser.add_argument("--policy", action="append", default=[], metavar="NAME=SPEC")
    parser.add_argument("--max-grasps", type=int, default=loop.LoopSettings.max_grasps,
                        help="the loop's default (15); at 12, the Cone demonstrations' length, "
                             "every Cone episode was cut before the policy's own stop")
    parser.add_argument("--observation", choices=("cameras", "truth"), default="cameras")
    parser.add_argument("--clay", choices=BACKENDS, default=DEFAULT_BACKEND,
                        help="mpm: the faithful clay; voxel: a smoke test, not a figure")
    parser.add_argument("--starts", choices=("default", "varied"), default="default",
                        help="varied: start blocks +-1 cm a side, turned about z (per seed)")
    parser.add_argument("--replan-each-grasp", action="store_true",
                        help="execute only each chunk's first grasp, then ask again")
    parser.add_argument("--min-grasps", type=int, default=0,
                        help="stop tokens before this many grasps are not taken (loop.py)")
    parser.add_argument("--confusion-goals", nargs="+", default=[], metavar="GOAL", help=(
        "goals the confusion matrix also compares each final shape with (e.g. the training "
        "goals, when evaluating goals no demonstration shows)"))
    parser.add_argument("--tsne", default="models/compact", help="checkpoint for tsne.png")
    parser.add_argument("--ros", action="store_true",
                        help="run the episodes through the ROS graph (cameras observation)")
    parser.add_argument("--cell", action="store_true", help=(
        "a running cell (the real one, or franky_sim_cell) through ROS: the operator resets "
        "the clay before each episode and keeps or voids it after (sculpt_eval.cell_protocol);"
        " --policy names are the policies its policy_server serves"))
    parser.add_argument("--operator-timeout", type=float, default=3600.0,
                        help="--cell: seconds to wait for an operator answer")
    parser.add_argument("--workers", type=int, default=1, help=(
        "episodes in parallel, each worker its own simulated cell on one core (Ray; one "
        "machine unless --ray-address); the same seeds give the same records"))
    parser.add_argument("--ray-address", help="a running Ray cluster's address (e.g. "
                        "head:6379): --workers actors spread over its machines")
    parser.add_argument("--merge", type=Path, nargs="+", default=[], metavar="OUT_DIR",
                        help="first add the episodes of these evaluations' results.json "
                             "(other machines' --out) that --out lacks; then run what is "
                             "still missing")
    args = parser.parse_args(argv)
    if args.runs is None:
        args.runs = 5 if args.cell else 10
    if args.data is None and not args.cell:
        parser.error("--data is required (but with --cell)")
    if args.cell and not args.policy:
        parser.error("--cell needs --policy NAME=SERVED_NAME (the names policy_server serves)")
    if args.workers < 1:
        parser.error("--workers must be >= 1")
    if (args.ros or args.cell) and (args.workers > 1 or args.ray_address):
        parser.error("--workers and --ray-address run library episodes (not --ros or --cell)")
    if args.ros and (args.starts != "default" or args.replan_each_grasp or args.min_grasps):
        parser.error("--starts varied, --replan-each-grasp and --min-grasps need the library "
                     "episodes (the ROS graph takes them from sculpt_loop's parameters)")
    specs = dict(p.split("=", 1) for p in args.policy) or dict(DEFAULT_POLICIES)
    if (args.ros or args.cell) and any(v.startswith("expert:") for v in specs.values()):
        parser.error("expert:<shape> runs in the library episodes only (policy_server does "
                     "not serve the scripted expert)")
    args.out.mkdir(parents=True, exist_ok=True)
    results_path = args.out / "results.json"
    results = json.loads(results_path.read_text()) if results_path.exists() else {}
    wanted = {"starts": "cell" if args.cell else args.starts,
              "loop": loop_record(args.replan_each_grasp, args.min_grasps)}
    saved = settings_mismatch(results, wanted)
    if saved is not None:
        parser.error(f"{results_path} holds episodes run with {saved}, not {wanted}: resuming "
                     f"would mix them, use another --out")
    goals = {s: load_goal(s) for s in args.shapes}
    if args.cell:
        return cell_protocol(args, specs, results, results_path, goals)
    for source in args.merge:
        merge_results(results, json.loads((source / "results.json").read_text()), wanted,
                      source)
    jobs = [(s, n, r) for s in args.shapes for n in specs for r in range(args.runs)]
    todo = [j for j in jobs if episode_seed(j[2]) not in saved_seeds(results, j[0], j[1])]
    resolved = {(s, n): resolve_spec(specs[n], s, args.data) for s, n, _ in todo}

    def save(job, record):
        save_record(results, results_path, job[0], job[1], record)

    if args.ros:
        from .ros_episodes import RosEpisodes
        server_names = {spec: f"p{i}" for i, spec in enumerate(sorted(set(resolved.values())))}
        with RosEpisodes({v: k for k, v in server_names.items()}, args.out / "cell.log",
                         args.clay) as ros:
            for shape, name, run in tqdm(todo, desc="episodes", unit="episode"):
                save((shape, name), ros.run(server_names[resolved[(shape, name)]], shape,
                                            episode_seed(run), args.max_grasps))
    else:
        worker = functools.partial(EpisodeWorker, resolved, args.clay, args.observation,
                                   args.starts, args.replan_each_grasp, args.min_grasps,
                                   args.max_grasps)
        run_jobs(todo, worker, args.workers, args.ray_address, save, "episodes", "episode")
    if args.merge:
        save_results(results, results_path)
    sim = SimulatedCell(seed=0, backend=args.clay)
    demos = read_demos(args.data)
    summary = {shape: summary_rows(results, specs, shape, goals[shape], demos, args.runs)
               for shape in args.shapes}
    noise = {}
    for shape in args.shapes:
        sim.reset(0)
        for g in demonstration(shape, sim.cell.stage.centre, sim.cell.stage.top_z, None):
            sim.grasp(g)
        # Two looks at one state (other camera noise and sampling draws): how far apart two
        # clouds of one surface are.
        looks = []
        for draw in (12345, 54321):
            sim.rng = np.random.default_rng(draw)
            looks.append(sim.observe(mode=args.observation))
        noise[shape] = all_metrics(*looks)
    tables = write_outputs(args, results, summary, noise, goals)
    try:
        tsne_png(model_path(args.tsne), [d for d in demos if d.shape == SHAPE_DIRS["x"]],
                 args.out / "tsne.png")
    except (FileNotFoundError, ValueError) as exc:
        print(f"no t-SNE: {exc}")
    print(tables)
    print(f"wrote {args.out}/tables.md, results.json, final_shapes.png, cd_curves.png, tsne.png")


def episode_seed(run: int) -> int:
    """The seed of a policy's run-th episode on a shape (its start block, camera noise and
    sampler seeds derive from it)."""
    return 1000 + run


class EpisodeWorker:
    """Runs (shape, policy name, run) jobs in its own simulated cell, each policy loaded once
    (``resolved``: the spec of each (shape, name)). A worker of sculpt_sim.fanout."""

    def __init__(self, resolved: dict, clay: str, observation: str, starts: str,
                 replan_each_grasp: bool, min_grasps: int, max_grasps: int):
        set_torch_threads(1)          # as every Ray worker: the same records for any --workers
        self.resolved = resolved
        self.sim = SimulatedCell(seed=0, backend=clay)
        self.options = (max_grasps, observation, starts, replan_each_grasp, min_grasps)
        self.predictors, self.goals = {}, {}

    def __call__(self, job) -> dict:
        shape, name, run = job
        spec = self.resolved[(shape, name)]
        if spec not in self.predictors:
            self.predictors[spec] = self.make(spec)
        if shape not in self.goals:
            self.goals[shape] = load_goal(shape)
        return run_episode(self.sim, self.predictors[spec], self.goals[shape],
                           episode_seed(run), *self.options)


    def make(self, spec: str):
        kind, _, shape = spec.partition(":")
        if kind == "expert":
            stage = self.sim.cell.stage
            return ScriptedExpert(shape, stage.centre, stage.top_z)
        return make_predictor(spec)


def saved_seeds(results: dict, shape: str, name: str) -> set:
    return {r.get("seed") for r in results.get(shape, {}).get(name, [])}


def add_record(results: dict, shape: str, name: str, record: dict) -> None:
    """A record into its policy's list, which stays in seed order (records of a running cell,
    seedless, in the order they came)."""
    records = results.setdefault(shape, {}).setdefault(name, [])
    records.append(record)
    if record.get("seed") is not None:
        records.sort(key=lambda r: (r.get("seed") is None, r.get("seed") or 0))


def save_results(results: dict, results_path: Path) -> None:
    tmp = results_path.with_suffix(".tmp")
    tmp.write_text(json.dumps(results))
    tmp.replace(results_path)


def save_record(results: dict, results_path: Path, shape: str, name: str, record: dict) -> None:
    """Add an episode and save them all at once: an evaluation resumes from any episode."""
    add_record(results, shape, name, record)
    save_results(results, results_path)


def merge_results(results: dict, other: dict, wanted: dict, source) -> int:
    """The episodes of ``other`` (another worker's or machine's results.json) that
    ``results`` lacks (by shape, policy and seed); the number added. Episodes of other
    settings are refused, as resuming refuses them."""
    saved = settings_mismatch(other, wanted)
    if saved is not None:
        raise SystemExit(f"sculpt-eval: {source} holds episodes run with {saved}, not "
                         f"{wanted}: not merged")
    added = 0
    for shape, policies in other.items():
        for name, records in policies.items():
            for record in records:
                if record.get("seed") is None or \
                        record["seed"] not in saved_seeds(results, shape, name):
                    add_record(results, shape, name, record)
                    added += 1
    return added


def summary_rows(results: dict, specs: dict, shape: str, goal, demos, runs: int | None) -> dict:
    """Each policy's summary (its first ``runs`` records; None: all, void ones included to be
    counted) and the demonstrations' row, when there are demonstrations of the shape."""
    rows = {n: summarise(results[shape][n][:runs]) for n in specs
            if results.get(shape, {}).get(n)}
    demo_runs = [{**all_metrics(d.states[-1], goal), "n_grasps": len(d.actions),
                  "inference_time": 0.0} for d in demos if d.shape == SHAPE_DIRS.get(shape)]
    if demo_runs:
        rows["demo (expert)"] = summarise(demo_runs)
    return rows


def write_outputs(args, results: dict, summary: dict, noise: dict, goals: dict) -> str:
    """tables.md, summary.json (with the noise floor when measured), cd_curves.png and
    final_shapes.png in ``args.out``; the tables' markdown."""
    compared = {**goals, **{g: load_goal(g) for g in args.confusion_goals}}
    matrix = confusion({s: results.get(s, {}) for s in args.shapes}, compared, args.runs)
    tables = markdown_tables(summary, noise, matrix) + "\n" + comparison_markdown(summary)
    (args.out / "tables.md").write_text(tables)
    doc = {"summary": summary, **({"noise": noise} if noise else {}), "confusion": matrix}
    (args.out / "summary.json").write_text(json.dumps(doc, indent=2))
    cd_curves_png({s: results.get(s, {}) for s in args.shapes}, args.out / "cd_curves.png",
                  args.runs)
    final_shapes_png({s: results.get(s, {}) for s in args.shapes}, goals,
                     args.out / "final_shapes.png")
    return tables


def cell_protocol(args, specs: dict, results: dict, results_path: Path, goals: dict) -> None:
    """``--runs`` kept episodes per goal and policy on a running cell; a voided one is kept in
    the records (and the table counts it) and run again. Resumable per episode."""
    from .cell_protocol import CellEpisodes

    def kept(shape, name):
        return [r for r in results.get(shape, {}).get(name, []) if not r.get("void")]

    with CellEpisodes(args.operator_timeout) as cell:
        for shape in args.shapes:
            for name, served in specs.items():
                while len(kept(shape, name)) < args.runs:
                    record = cell.run(served, shape, len(kept(shape, name)), args.max_grasps)
                    save_record(results, results_path, shape, name, record)
    demos = read_demos(args.data) if args.data else []
    summary = {shape: summary_rows(results, specs, shape, goals[shape], demos, None)
               for shape in args.shapes}
    print(write_outputs(args, results, summary, {}, goals))
    print(f"wrote {args.out}/tables.md, results.json, final_shapes.png, cd_curves.png")


if __name__ == "__main__":
    main()
