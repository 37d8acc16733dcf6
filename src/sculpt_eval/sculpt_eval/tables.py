"""The evaluation's tables in markdown, like the paper's Tables I/II."""
from __future__ import annotations

from sculpt_core.demo_files import SHAPE_DIRS

from .aggregate import STOP_AT_BEST


def markdown_tables(summary: dict, noise: dict, matrix: dict | None = None) -> str:
    lines = []
    for shape, rows in summary.items():
        lines += [f"### {SHAPE_DIRS.get(shape, shape.upper())}", "",
                  "| policy | CD | EMD | Hausdorff | # grasps | inference (s) | runs (failed) |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        for name, s in rows.items():
            lines.append(f"| {name} | {s['chamfer'][0]:.4f} ± {s['chamfer'][1]:.4f} | "
                         f"{s['emd'][0]:.4f} ± {s['emd'][1]:.4f} | "
                         f"{s['hausdorff'][0]:.4f} ± {s['hausdorff'][1]:.4f} | "
                         f"{s['n_grasps'][0]:.1f} ± {s['n_grasps'][1]:.1f} | "
                         f"{s['inference_time'][0]:.3f} ± {s['inference_time'][1]:.3f} | "
                         f"{s['runs']} ({s['failed']}"
                         + (f"; {s['void']} void: {'; '.join(s['void_reasons'])}"
                            if s.get("void") else "") + ") |")
        n = noise.get(shape)
        if n is not None:
            lines += ["", f"Noise floor (two samplings of one surface): CD {n['chamfer']:.4f},"
                      f" EMD {n['emd']:.4f}, Hausdorff {n['hausdorff']:.4f} (m).", ""]
        else:
            lines += [""]
        stops = [(name, s["overshoot"]) for name, s in rows.items() if "overshoot" in s]
        if stops:
            lines += ["| policy | final - best CD, mean (mm) | max (mm) | "
                      f"stops within {STOP_AT_BEST * 1000:.1f} mm of its best |",
                      "| --- | --- | --- | --- |"]
            lines += [f"| {name} | {o['mean'] * 1000:.2f} | {o['max'] * 1000:.2f} | "
                      f"{o['stops_at_best'] * 100:.0f} % |" for name, o in stops]
            lines.append("")
    for name, rows in (matrix or {}).items():
        goals = list(next(iter(rows.values()))) if rows else []
        if len(goals) < 2:          # one goal compared: nothing to confuse it with
            continue
        hits = sum(rows[g][g] for g in rows)
        total = sum(sum(r.values()) for r in rows.values())
        lines += [f"### Final shape closest to which goal: {name} ({hits}/{total} on the "
                  "goal it was given)", "", "| given \\ closest | " + " | ".join(goals) + " |",
                  "| --- |" + " --- |" * len(goals)]
        lines += [f"| {given} | " + " | ".join(str(row[g]) for g in goals) + " |"
                  for given, row in rows.items()]
        lines.append("")
    return "\n".join(lines)
