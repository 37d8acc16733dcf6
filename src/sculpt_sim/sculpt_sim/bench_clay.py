"""Benchmark: the MPM clay on the expert's canonical X plan, seconds per grasp and the shape's
Chamfer distance to the reference result after each grasp.

    sculpt-bench-clay [--profile fast] [--set NAME=VALUE ...] [--grasps 8]
                      [--against NAME=VALUE ...]   # also run these overrides: the ratio
    sculpt-bench-clay --write-reference      # rerun the reference profile and store it

The reference (``reference/mpm_x.npz``, in this package) holds the particles of the
``reference`` profile (the first MPM's schedule, 13-22 s a grasp) after each grasp of the
plan. Shapes are compared through the ground-truth observation (the particles' surface,
2048 points, farthest-point sampled); the noise floor printed beside it is two such samplings
of the reference's own surface. Last, the four virtual cameras on the final shape: a render
and an observation (render + fusion), seconds each.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import yaml

from sculpt_core.cell_config import load_cell

REFERENCE = Path(__file__).parent / "reference" / "mpm_x.npz"


def _offsets(cell):
    return np.array([*cell.stage.centre, cell.stage.top_z])


def save_reference(path: Path, states: list[np.ndarray], cell, spacing: float) -> None:
    # mm from the stage centre/top as float16: 0.06 mm resolution at 100 mm, half the size
    mm = [((s - _offsets(cell)) * 1000).astype(np.float16) for s in states]
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, spacing=spacing, **{f"state{j}": m for j, m in enumerate(mm)})


def load_reference(path: Path, cell) -> tuple[list[np.ndarray], float]:
    data = np.load(path)
    n = len([k for k in data.files if k.startswith("state")])
    return ([data[f"state{j}"].astype(np.float64) / 1000 + _offsets(cell) for j in range(n)],
            float(data["spacing"]))


def observe(positions, spacing, cell, seed=0):
    from .clay.surface import particle_surface
    return particle_surface(positions, spacing, cell.stage.top_z).cloud(cell, 2048, seed)


def run(profile: str, options: dict, grasps: int, reference: Path | None) -> dict:
    from sculpt_core.metrics import chamfer

    from .clay.mpm import MpmClay
    from .expert import demonstration
    cell = load_cell()
    clay = MpmClay(cell, profile=profile, **options)
    plan = demonstration("x", cell.stage.centre, cell.stage.top_z, None)[:grasps]
    ref = load_reference(reference, cell) if reference is not None else None
    clay.grasp([*cell.stage.centre, cell.stage.top_z + 0.3, 0.0, 0.08])   # compile: no contact
    clay.reset(0)
    states, rows = [clay.positions()], []
    for k, g in enumerate(plan):
        t0 = time.perf_counter()
        info = clay.grasp(g)
        seconds = time.perf_counter() - t0
        states.append(clay.positions())
        row = {"grasp": k + 1, "seconds": seconds, "substeps": info["substeps"],
               "phases": info["phases"], "volume_ratio": info["volume_ratio"]}
        if ref is not None:
            ref_states, ref_spacing = ref
            ours = observe(states[-1], clay.cfg.spacing, cell)
            theirs = observe(ref_states[k + 1], ref_spacing, cell)
            row["cd_to_reference"] = chamfer(ours, theirs)
            row["noise_floor"] = chamfer(theirs, observe(ref_states[k + 1], ref_spacing, cell, 1))
        rows.append(row)
        print(json.dumps({k: (round(v, 5) if isinstance(v, float) else v)
                          for k, v in row.items()}), flush=True)
    return {"profile": profile, "options": options, "particles": clay.n, "rows": rows,
            "states": states, "spacing": clay.cfg.spacing, "clay": clay}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--profile", default="fast", help="fast | reference")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="override one MpmConfig option (e.g. hold_steps=50)")
    parser.add_argument("--grasps", type=int, default=8)
    parser.add_argument("--reference", type=Path, default=REFERENCE)
    parser.add_argument("--write-reference", action="store_true")
    parser.add_argument("--against", action="append", default=[], metavar="NAME=VALUE",
                        help="run the same plan again with these overrides, after the first, "
                             "and print the ratio of their seconds a grasp "
                             "(e.g. polar_plasticity=false: the SVD return mapping)")
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args(argv)

    def overrides(items):
        options = {}
        for item in items:             # values as YAML reads them, as sculpt-train's --set
            name, sep, value = item.partition("=")
            if not sep:
                parser.error(f"{item!r} is not NAME=VALUE")
            options[name] = yaml.safe_load(value)
        return options

    options = overrides(args.set)
    if args.write_reference:
        result = run("reference", options, args.grasps, None)
        save_reference(args.reference, result["states"], load_cell(), result["spacing"])
        print(f"wrote {args.reference}")
        return
    runs = [run(args.profile, options, args.grasps, args.reference)]
    if args.against:
        runs.append(run(args.profile, {**options, **overrides(args.against)}, args.grasps,
                        args.reference))
    for result in runs:
        print(summary_line(args.profile, result))
    if len(runs) == 2:
        a, b = (np.mean([r["seconds"] for r in res["rows"]]) for res in runs)
        print(f"seconds a grasp, {runs[0]['options'] or args.profile} / "
              f"{runs[1]['options']}: {a / b:.2f}")
    cameras = camera_seconds(runs[0]["clay"])
    print(f"four cameras: render {cameras['render']:.3f} s ({cameras['render_with_fingers']:.3f}"
          f" s with the fingers drawn), observation (render + fusion) "
          f"{cameras['observe']:.3f} s")
    if args.json:
        summary = [{k: v for k, v in r.items() if k not in ("states", "clay")} for r in runs]
        args.json.write_text(json.dumps({"runs": summary, "cameras": cameras}, indent=2))


def summary_line(profile: str, result: dict) -> str:
    rows = result["rows"]
    seconds = np.array([r["seconds"] for r in rows])
    cd = np.array([r["cd_to_reference"] for r in rows])
    floor = np.array([r["noise_floor"] for r in rows])
    return (f"{profile} {result['options'] or ''}: {result['particles']} particles, "
            f"{seconds.mean():.2f} s per grasp (max {seconds.max():.2f}); CD to reference "
            f"final {cd[-1]:.4f}, max over grasps {cd.max():.4f}; noise floor {floor.mean():.4f}")


def camera_seconds(clay, repeats: int = 5) -> dict:
    """Median seconds, on the clay's shape, of the four virtual cameras' render (as the loop
    observes: fingers away), of one with the fingers drawn beside the clay (during a grasp),
    and of an observation (render + fusion)."""
    from .simulated_cell import SimulatedCell
    cell = clay.cell
    sim = SimulatedCell(cell, clay=clay)
    fingers = ([*cell.stage.centre, cell.stage.top_z + 0.02, 0.5], cell.gripper.max_opening)
    steps = {"render": sim.render, "render_with_fingers": lambda: sim.render(fingers),
             "observe": lambda: sim.observe("cameras")}
    times = {k: [] for k in steps}
    for _ in range(repeats):
        for key, step in steps.items():
            t0 = time.perf_counter()
            step()
            times[key].append(time.perf_counter() - t0)
    return {k: float(np.median(v)) for k, v in times.items()}


if __name__ == "__main__":
    main()
