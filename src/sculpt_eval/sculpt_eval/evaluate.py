"""sculpt-eval: closed-loop evaluation in the simulated cell, tables like the paper's I/II.

    sculpt-eval --data DATA --out out/eval [--shapes x line cone] [--runs 5]
        [--policy NAME=SPEC ...] [--max-grasps 15] [--observation cameras|truth] [--ros]
        [--clay mpm|voxel] [--starts default|varied] [--replan-each-grasp] [--min-grasps K]

Each policy (spec as for policy_server: a checkpoint dir, heuristic[:mode], vinn:ckpt:data;
``{shape}`` in a spec is replaced by the shape, for single-goal policies) sculpts each shape
from a fresh block N times (seeds recorded) on the faithful MPM clay (``--clay voxel``: a fast
smoke test whose figures mean nothing about sculpting) through the loop library (sculpt_robot.loop; the
same loop the ROS node runs), or with ``--ros`` through the whole ROS graph (sim_cell launch file:
cameras -> cloud_fusion -> policy_server -> gripper_driver, sculpt_loop's action; slower).
Without --policy: the five policies of the paper's tables (DEFAULT_POLICIES). The demonstrations themselves are scored
as the "demo" row, and the noise floor (two samplings of one surface) is reported.
Outputs in --out: results.json (every run; the command resumes from it), tables.md,
final_shapes.png (final clouds per policy next to the goal), tsne.png (encoder embeddings
of demonstration states coloured by state index, the paper's Fig. 4).
"""
from __future__ import annotations

import argparse
import contextlib
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sculpt_msgs_py.cell_config import GraspRejected
from sculpt_msgs_py.goals import load_goal
from sculpt_msgs_py.paths import model_path
from sculpt_policy.demo_files import SHAPE_DIRS, read_demos
from sculpt_policy.metrics import all_metrics, chamfer
from sculpt_policy.registry import make_predictor
from sculpt_robot import loop
from sculpt_sim.clay import BACKENDS, DEFAULT_BACKEND
from sculpt_sim.expert import demonstration
from sculpt_sim.simulated_cell import SimulatedCell

DEFAULT_POLICIES = {"diffusion (S)": "models/single_{shape}", "diffusion (M)": "models/compact",
                    "ACT (M)": "models/act_compact", "VINN": "vinn:models/compact:{data}",
                    "heuristic": "heuristic:radial"}


def resolve_spec(spec: str, shape: str, data: Path) -> str:
    return spec.replace("{shape}", shape).replace("{data}", str(data))


STOP_AT_BEST = 0.0005      # m: an episode "stops at its best" if its final CD is this close


def start_block(seed: int, starts: str, cell) -> dict:
    """The start block of an episode: ``default`` the cell's, ``varied`` each side +-1 cm and
    turned about z (drawn from the seed, so a rerun gets the same block)."""
    if starts == "default":
        return {"size": None, "yaw": 0.0}
    if starts != "varied":
        raise ValueError(f"starts must be 'default' or 'varied', got {starts!r}")
    rng = np.random.default_rng([seed, 7])
    size = np.asarray(cell.clay.size) + rng.uniform(-0.01, 0.01, 3)
    return {"size": np.round(size, 5).tolist(), "yaw": float(rng.uniform(-np.pi / 2, np.pi / 2))}


def run_episode(sim, predictor, goal, seed, max_grasps, observation, starts="default",
                replan_each_grasp=False, min_grasps=0):
    """One closed-loop episode in the simulated cell; returns a JSON-able record.
    ``replan_each_grasp`` / ``min_grasps``: the loop's settings (sculpt_robot.loop)."""
    block = start_block(seed, starts, sim.cell)
    sim.reset(seed, size=block["size"], yaw=block["yaw"])
    clock = {"t": 0}
    workspace = sim.cell.workspace

    def capture(_not_before):
        return sim.observe(mode=observation)

    def execute(grasp):
        try:                        # what the driver would refuse, refused here too
            workspace.check_grasp(grasp)
        except GraspRejected as exc:
            raise loop.LoopAborted(f"grasp failed: rejected: {exc}") from None
        sim.grasp(grasp)
        clock["t"] += 1
        return clock["t"]

    times = []

    def predict(state, goal_, previous):
        p = predictor.predict(state.xyz, goal_.xyz, previous, seed=seed * 1000 + len(times) + 1)
        times.append(p.inference_time)
        return p

    try:
        out = loop.sculpt(goal, capture, predict, execute,
                          loop.LoopSettings(max_grasps=max_grasps, min_grasps=min_grasps,
                                            replan_each_grasp=replan_each_grasp))
        failed = False
    except loop.LoopAborted as exc:          # scored where it stopped, and counted as failed
        out, failed = exc.partial, True
        out.stop_reason = f"aborted: {exc}"
    goal_xyz = goal.xyz if isinstance(goal, loop.Observation) else np.asarray(goal)
    start_cd = None if out.initial_state is None else chamfer(out.initial_state, goal_xyz)
    return {"seed": seed, "start": block, "loop": loop_record(replan_each_grasp, min_grasps),
            "grasps": [r.grasp.tolist() for r in out.grasps],
            "start_chamfer": start_cd,
            "chamfer_per_grasp": [float(r.chamfer) for r in out.grasps],
            "n_grasps": len(out.grasps), "stop_reason": out.stop_reason, "failed": failed,
            "inference_time": float(np.mean(times)) if times else 0.0,
            "final_state": np.round(out.final_state, 5).tolist(), **out.metrics}


def loop_record(replan_each_grasp: bool, min_grasps: int) -> dict:
    return {"replan_each_grasp": bool(replan_each_grasp), "min_grasps": int(min_grasps)}


def episode_settings(record: dict) -> dict:
    """What an episode was run with, beyond its policy and seed: the start blocks ('default' or
    'varied') and the loop settings (records without them ran the defaults)."""
    varied = (record.get("start") or {}).get("size") is not None
    return {"starts": "varied" if varied else "default",
            "loop": record.get("loop") or loop_record(False, 0)}


def settings_mismatch(results: dict, wanted: dict) -> dict | None:
    """The settings (episode_settings) of the first saved episode that differ from ``wanted``,
    else None: resuming with other settings would mix two experiments in one table."""
    for policies in results.values():
        for records in policies.values():
            for r in records:
                saved = episode_settings(r)
                if saved != wanted:
                    return saved
    return None


def overshoot(run) -> float | None:
    """Final CD minus the best CD of the episode (start included), m; None if not recorded."""
    curve = cd_curve(run)
    return None if curve is None else float(curve[-1] - min(curve))


def cd_curve(run):
    """CD to the goal at the start and after each grasp (None for old records)."""
    if run.get("start_chamfer") is None:
        return None
    return np.array([run["start_chamfer"], *run.get("chamfer_per_grasp", [])])


def summarise(runs) -> dict:
    keys = ("chamfer", "emd", "hausdorff", "n_grasps", "inference_time")
    out = {k: (float(np.mean([r[k] for r in runs])), float(np.std([r[k] for r in runs])))
           for k in keys}
    out["runs"], out["failed"] = len(runs), sum(bool(r.get("failed")) for r in runs)
    gaps = [g for g in (overshoot(r) for r in runs) if g is not None]
    if gaps:
        out["overshoot"] = {"mean": float(np.mean(gaps)), "max": float(np.max(gaps)),
                            "stops_at_best": float(np.mean(np.array(gaps) <= STOP_AT_BEST))}
    return out


def confusion(results: dict, goals: dict, runs: int) -> dict:
    """{policy: {given goal: {closest goal: count}}}: which goal each final shape is closest
    to (CD), for the goals evaluated; the diagonal is a policy that follows its goal."""
    out = {}
    for given, policies in results.items():
        if given not in goals:
            continue
        for name, records in policies.items():
            row = out.setdefault(name, {}).setdefault(given, {g: 0 for g in goals})
            for r in records[:runs]:
                final = np.asarray(r["final_state"])
                closest = min(goals, key=lambda g: chamfer(final, goals[g]))
                row[closest] += 1
    return out


def markdown_tables(summary: dict, noise: dict, matrix: dict | None = None) -> str:
    lines = []
    for shape, rows in summary.items():
        lines += [f"### {SHAPE_DIRS[shape]}", "",
                  "| policy | CD | EMD | Hausdorff | # grasps | inference (s) | runs (failed) |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        for name, s in rows.items():
            lines.append(f"| {name} | {s['chamfer'][0]:.4f} ± {s['chamfer'][1]:.4f} | "
                         f"{s['emd'][0]:.4f} ± {s['emd'][1]:.4f} | "
                         f"{s['hausdorff'][0]:.4f} ± {s['hausdorff'][1]:.4f} | "
                         f"{s['n_grasps'][0]:.1f} ± {s['n_grasps'][1]:.1f} | "
                         f"{s['inference_time'][0]:.3f} ± {s['inference_time'][1]:.3f} | "
                         f"{s['runs']} ({s['failed']}) |")
        n = noise[shape]
        lines += ["", f"Noise floor (two samplings of one surface): CD {n['chamfer']:.4f},"
                  f" EMD {n['emd']:.4f}, Hausdorff {n['hausdorff']:.4f} (m).", ""]
        stops = [(name, s["overshoot"]) for name, s in rows.items() if "overshoot" in s]
        if stops:
            lines += ["| policy | final - best CD, mean (mm) | max (mm) | "
                      f"stops within {STOP_AT_BEST * 1000:.1f} mm of its best |",
                      "| --- | --- | --- | --- |"]
            lines += [f"| {name} | {o['mean'] * 1000:.2f} | {o['max'] * 1000:.2f} | "
                      f"{o['stops_at_best'] * 100:.0f} % |" for name, o in stops]
            lines.append("")
    for name, rows in (matrix or {}).items():
        if len(rows) < 2:
            continue
        goals = list(next(iter(rows.values())))
        hits = sum(rows[g][g] for g in rows)
        total = sum(sum(r.values()) for r in rows.values())
        lines += [f"### Final shape closest to which goal: {name} ({hits}/{total} on the "
                  "goal it was given)", "", "| given \\ closest | " + " | ".join(goals) + " |",
                  "| --- |" + " --- |" * len(goals)]
        lines += [f"| {given} | " + " | ".join(str(row[g]) for g in goals) + " |"
                  for given, row in rows.items()]
        lines.append("")
    return "\n".join(lines)


def cd_curves_png(results, path, runs: int) -> None:
    """Mean CD to the goal against grasps, per shape and policy (an episode that stopped keeps
    its final CD), so a policy that passes its best and goes on is visible."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    shapes = list(results)
    fig, axes = plt.subplots(1, len(shapes), figsize=(4 * len(shapes), 3.2), squeeze=False)
    for ax, shape in zip(axes[0], shapes):
        for name, records in sorted(results[shape].items()):
            curves = [c for c in (cd_curve(r) for r in records[:runs]) if c is not None]
            if not curves:
                continue
            length = max(len(c) for c in curves)
            padded = np.array([np.pad(c, (0, length - len(c)), mode="edge") for c in curves])
            ax.plot(np.arange(length), padded.mean(axis=0) * 1000, marker=".", label=name)
        ax.set_title(shape)
        ax.set_xlabel("grasps")
        ax.set_ylabel("CD to the goal (mm)")
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def final_shapes_png(results, goals, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    shapes = list(results)
    policies = sorted({p for s in shapes for p in results[s]})
    fig, axes = plt.subplots(len(shapes), len(policies) + 1,
                             figsize=(2.2 * (len(policies) + 1), 2.2 * len(shapes)),
                             squeeze=False)
    for i, shape in enumerate(shapes):
        clouds = [("goal", goals[shape])] + [
            (p, np.array(results[shape][p][0]["final_state"]) if results[shape].get(p)
             else None) for p in policies]
        for j, (name, c) in enumerate(clouds):
            ax = axes[i][j]
            ax.set_axis_off()
            if c is None:
                continue
            ax.scatter(c[:, 0], c[:, 1], c=c[:, 2], s=0.5, cmap="viridis")
            ax.set_aspect("equal")
            ax.set_title(f"{shape}: {name}", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def tsne_png(checkpoint, demos, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from sklearn.manifold import TSNE

    from sculpt_policy.checkpoint import load_checkpoint
    from sculpt_policy.conditioning import embed_clouds
    policy, _ = load_checkpoint(checkpoint)
    rng = np.random.default_rng(0)
    feats, index = [], []
    for d in demos:
        zs, _ = embed_clouds(policy, list(d.states),
                             [d.goal] * len(d.states), rng)
        feats.append(zs)
        index += list(range(len(d.states)))
    feats = np.concatenate(feats)
    emb = TSNE(perplexity=min(30, len(feats) - 1), random_state=0).fit_transform(feats)
    fig, ax = plt.subplots(figsize=(4.5, 4))
    sc = ax.scatter(emb[:, 0], emb[:, 1], c=index, cmap="viridis", s=12)
    fig.colorbar(sc, label="state index")
    ax.set_title("PointBERT embeddings of demo states")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Closed-loop evaluation in the simulated cell.")
    parser.add_argument("--data", type=Path, required=True, help="demonstrations (for 'demo')")
    parser.add_argument("--out", type=Path, default=Path("out/eval"))
    parser.add_argument("--shapes", nargs="+", default=list(SHAPE_DIRS))
    parser.add_argument("--runs", type=int, default=5)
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
    parser.add_argument("--tsne", default="models/compact", help="checkpoint for tsne.png")
    parser.add_argument("--ros", action="store_true",
                        help="run the episodes through the ROS graph (cameras observation)")
    args = parser.parse_args(argv)
    if args.ros and (args.starts != "default" or args.replan_each_grasp or args.min_grasps):
        parser.error("--starts varied, --replan-each-grasp and --min-grasps need the library "
                     "episodes (the ROS graph takes them from sculpt_loop's parameters)")
    specs = dict(p.split("=", 1) for p in args.policy) or dict(DEFAULT_POLICIES)
    args.out.mkdir(parents=True, exist_ok=True)
    results_path = args.out / "results.json"
    results = json.loads(results_path.read_text()) if results_path.exists() else {}
    wanted = {"starts": args.starts,
              "loop": loop_record(args.replan_each_grasp, args.min_grasps)}
    saved = settings_mismatch(results, wanted)
    if saved is not None:
        parser.error(f"{results_path} holds episodes run with {saved}, not {wanted}: resuming "
                     f"would mix them, use another --out")
    sim = SimulatedCell(seed=0, backend=args.clay)
    goals = {s: load_goal(s) for s in args.shapes}
    jobs = [(s, n, r) for s in args.shapes for n in specs for r in range(args.runs)]
    todo = [j for j in jobs if len(results.get(j[0], {}).get(j[1], [])) <= j[2]]
    resolved = {(s, n): resolve_spec(specs[n], s, args.data) for s, n, _ in todo}
    if args.ros:
        from .ros_episodes import RosEpisodes
        server_names = {spec: f"p{i}" for i, spec in enumerate(sorted(set(resolved.values())))}
        runner = RosEpisodes({v: k for k, v in server_names.items()}, args.out / "cell.log")
    else:
        runner = contextlib.nullcontext()
    predictors = {}
    with runner as ros:
        for shape, name, run in tqdm(todo, desc="episodes", unit="episode"):
            spec = resolved[(shape, name)]
            if ros is not None:
                record = ros.run(server_names[spec], shape, 1000 + run, args.max_grasps)
            else:
                if spec not in predictors:
                    predictors[spec] = make_predictor(spec)
                record = run_episode(sim, predictors[spec], goals[shape], 1000 + run,
                                     args.max_grasps, args.observation, args.starts,
                                     args.replan_each_grasp, args.min_grasps)
            results.setdefault(shape, {}).setdefault(name, []).append(record)
            tmp = results_path.with_suffix(".tmp")
            tmp.write_text(json.dumps(results))
            tmp.replace(results_path)              # resumable: every episode is saved
    demos = read_demos(args.data)
    summary, noise = {}, {}
    for shape in args.shapes:
        rows = {n: summarise(results[shape][n][: args.runs]) for n in specs
                if results.get(shape, {}).get(n)}
        shape_demos = [d for d in demos if d.shape == SHAPE_DIRS[shape]]
        demo_runs = [{**all_metrics(d.states[-1], goals[shape]), "n_grasps": len(d.actions),
                      "inference_time": 0.0} for d in shape_demos]
        if demo_runs:
            rows["demo (expert)"] = summarise(demo_runs)
        summary[shape] = rows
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
    matrix = confusion({s: results.get(s, {}) for s in args.shapes}, goals, args.runs)
    (args.out / "tables.md").write_text(markdown_tables(summary, noise, matrix))
    (args.out / "summary.json").write_text(json.dumps(
        {"summary": summary, "noise": noise, "confusion": matrix}, indent=2))
    cd_curves_png({s: results.get(s, {}) for s in args.shapes}, args.out / "cd_curves.png",
                  args.runs)
    final_shapes_png({s: results.get(s, {}) for s in args.shapes}, goals,
                     args.out / "final_shapes.png")
    try:
        tsne_png(model_path(args.tsne), [d for d in demos if d.shape == SHAPE_DIRS["x"]],
                 args.out / "tsne.png")
    except (FileNotFoundError, ValueError) as exc:
        print(f"no t-SNE: {exc}")
    print(markdown_tables(summary, noise, matrix))
    print(f"wrote {args.out}/tables.md, results.json, final_shapes.png, cd_curves.png, tsne.png")


if __name__ == "__main__":
    main()
