"""sculpt-eval-scaling: a data-scaling table and curve from several sculpt-eval runs.

    sculpt-eval-scaling --point 10=docs/eval:"diffusion (M)" --point 20=out/eval20:NAME ...
        [--out docs/eval/data_scaling.md] [--png docs/eval/data_scaling.png]

Each point is N (demonstrations per shape the policy was trained on) = a sculpt-eval output
directory (its summary.json) : the policy's name in it. The table gives, per N, the final CD
and EMD on each shape, how many final shapes are closest to the goal they were given, and how
often the episode stopped at its best; the demonstrations' row is the first point's. What a lab
reads off it: what more demonstrations buy.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from sculpt_core.demo_files import SHAPE_DIRS

from .aggregate import STOP_AT_BEST

DEMO_ROW = "demo (expert)"


def parse_point(text: str) -> tuple[int, Path, str]:
    """'N=DIR:NAME' -> (N, DIR, NAME); NAME may hold ':' after the first one."""
    n, sep, rest = text.partition("=")
    directory, sep2, name = rest.partition(":")
    if not (sep and sep2 and n.strip().isdigit() and name):
        raise ValueError(f"point {text!r}: expected N=DIR:POLICY_NAME, e.g. "
                         "10=docs/eval:'diffusion (M)'")
    return int(n), Path(directory), name


def load_point(directory: Path, name: str) -> dict:
    """The policy's rows of DIR/summary.json: {summary: {shape: row}, confusion, demo}."""
    data = json.loads((directory / "summary.json").read_text())
    rows = {shape: policies[name] for shape, policies in data["summary"].items()
            if name in policies}
    if not rows:
        known = sorted({n for p in data["summary"].values() for n in p} - {DEMO_ROW})
        raise ValueError(f"{directory}/summary.json has no policy {name!r} (it has {known})")
    demo = {shape: policies[DEMO_ROW] for shape, policies in data["summary"].items()
            if DEMO_ROW in policies}
    return {"summary": rows, "confusion": data.get("confusion", {}).get(name, {}), "demo": demo}


def on_goal(confusion: dict) -> tuple[int, int]:
    """Final shapes closest to the goal they were given, out of all episodes counted."""
    hits = sum(row.get(given, 0) for given, row in confusion.items())
    return hits, sum(sum(row.values()) for row in confusion.values())


def scaling_table(points: dict[int, dict]) -> str:
    shapes = [s for s in SHAPE_DIRS if any(s in p["summary"] for p in points.values())]
    head = [f"CD {SHAPE_DIRS[s]}" for s in shapes] + [f"EMD {SHAPE_DIRS[s]}" for s in shapes]
    lines = ["| demonstrations per shape | " + " | ".join(head) + " | final shape on its goal | "
             f"stops within {STOP_AT_BEST * 1000:.1f} mm of its best | runs |",
             "| --- |" + " --- |" * (len(head) + 3)]

    def cells(rows: dict, key: str) -> list[str]:
        return [f"{rows[s][key][0]:.4f}" if s in rows else "" for s in shapes]

    for n in sorted(points):
        p = points[n]
        rows = p["summary"]
        hits, total = on_goal(p["confusion"])
        stops = " / ".join(f"{rows[s]['overshoot']['stops_at_best'] * 100:.0f}"
                           if "overshoot" in rows.get(s, {}) else "-" for s in shapes) + " %"
        runs = " / ".join(str(rows[s]["runs"]) if s in rows else "-" for s in shapes)
        lines.append(f"| {n} | " + " | ".join(cells(rows, "chamfer") + cells(rows, "emd")) +
                     f" | {hits}/{total} | {stops} | {runs} |")
    demo = points[min(points)]["demo"]
    if demo:
        lines.append("| demonstrations | " + " | ".join(cells(demo, "chamfer") +
                                                    cells(demo, "emd")) + " | | | |")
    return "\n".join(lines) + "\n"


def scaling_png(points: dict[int, dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ns = sorted(points)
    demo = points[ns[0]]["demo"]
    fig, ax = plt.subplots(figsize=(4.8, 3.4))
    for shape in (s for s in SHAPE_DIRS if s in points[ns[0]]["summary"]):
        have = [n for n in ns if shape in points[n]["summary"]]
        mean = [points[n]["summary"][shape]["chamfer"][0] * 1000 for n in have]
        std = [points[n]["summary"][shape]["chamfer"][1] * 1000 for n in have]
        line = ax.errorbar(have, mean, yerr=std, marker="o", capsize=3, label=SHAPE_DIRS[shape])
        if shape in demo:
            ax.axhline(demo[shape]["chamfer"][0] * 1000, ls="--", lw=0.8,
                       color=line[0].get_color())
    ax.set_xticks(ns)
    ax.set_xlabel("demonstrations per shape (80 % trained on)")
    ax.set_ylabel("final CD to the goal (mm)")
    ax.set_title("data scaling (dashed: the demonstrations)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0].split(": ", 1)[1])
    parser.add_argument("--point", action="append", required=True, metavar="N=DIR:NAME")
    parser.add_argument("--out", type=Path, default=Path("docs/eval/data_scaling.md"))
    parser.add_argument("--png", type=Path, default=None,
                        help="the CD curve (default: beside --out, .png)")
    args = parser.parse_args(argv)
    points = {}
    for text in args.point:
        try:
            n, directory, name = parse_point(text)
            points[n] = load_point(directory, name)
        except (ValueError, OSError, KeyError) as exc:
            parser.error(str(exc))
    table = scaling_table(points)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    sources = "\n".join(f"- {t}" for t in args.point)
    args.out.write_text(f"# Data scaling\n\nWritten by `sculpt-eval-scaling` from (N = "
                        f"demonstrations per shape = sculpt-eval output : policy):\n{sources}"
                        f"\n\n{table}")
    png = args.png or args.out.with_suffix(".png")
    scaling_png(points, png)
    print(table)
    print(f"wrote {args.out}, {png}")


if __name__ == "__main__":
    main()
