"""The paper's final-shape CDs (SculptDiff, Tables I and II: real robot, real clay, 5 runs) and
our rows beside them, each as a ratio to its own diffusion (S) row (ours also to our
diffusion (M), the reference of the multi-goal baselines).

The paper's baselines in Table II are single-goal (ACT (S), VINN (S)); Table I, X only, also
has the image-based rows. Our ACT and VINN rows are the multi-goal models; a row of ours is
matched to the paper's by its kind (diffusion / ACT / VINN / heuristic / demo), single (S) or
multi (M) goal for diffusion, and ``image`` in its name.
"""
from __future__ import annotations

from sculpt_core.demo_files import SHAPE_DIRS

PAPER_CD = {
    "x": {"diffusion (S)": 0.0073, "diffusion (M)": 0.0077, "ACT": 0.0077, "VINN": 0.0156,
          "heuristic": 0.0087, "diffusion (image)": 0.0088, "ACT (image)": 0.0084,
          "VINN (image)": 0.0140, "demo": 0.0075},
    "line": {"diffusion (S)": 0.0045, "diffusion (M)": 0.0064, "ACT": 0.0159, "VINN": 0.0109,
             "heuristic": 0.0071, "demo": 0.0064},
    "cone": {"diffusion (S)": 0.0060, "diffusion (M)": 0.0059, "ACT": 0.0070, "VINN": 0.0096,
             "heuristic": 0.0074, "demo": 0.0057},
}
REFERENCE, MULTI = "diffusion (S)", "diffusion (M)"


def paper_key(name: str) -> str | None:
    """The paper's row a row of ours corresponds to (None: none)."""
    low = name.lower()
    image = "image" in low
    for kind, key in (("diffusion", "diffusion"), ("act", "ACT"), ("vinn", "VINN")):
        if low.startswith(kind):
            if image:
                return f"{key} (image)"
            if kind == "diffusion":
                return "diffusion (S)" if "(s" in low else "diffusion (M)"
            return key
    if low.startswith("heuristic"):
        return "heuristic"
    if low.startswith(("demo", "expert")):
        return "demo"
    return None


def comparison_markdown(summary: dict) -> str:
    """Per shape the paper reports: our CD and ratios to our diffusion (S) and (M) beside the
    paper's CD and ratio to its Diff. (S) (R. Demo for the demonstrations)."""
    lines = []
    for shape, rows in summary.items():
        paper = PAPER_CD.get(shape)
        if not paper or REFERENCE not in rows:
            continue
        single = rows[REFERENCE]["chamfer"][0]
        multi = rows[MULTI]["chamfer"][0] if MULTI in rows else None
        lines += [f"#### {SHAPE_DIRS.get(shape, shape)}", "",
                  "| policy | CD (ours) | / diffusion (S) | / diffusion (M) | CD (paper) | "
                  "/ Diff. (S) (paper) |", "| --- | --- | --- | --- | --- | --- |"]
        for name, s in rows.items():
            key = paper_key(name)
            cd = s["chamfer"][0]
            theirs = paper.get(key) if key else None
            lines.append(f"| {name} | {cd:.4f} | {cd / single:.2f} | "
                         + (f"{cd / multi:.2f} | " if multi else "- | ")
                         + (f"{theirs:.4f} | {theirs / paper[REFERENCE]:.2f} |"
                            if theirs is not None else "- | - |"))
        lines.append("")
    if not lines:                # no shape the paper reports
        return ""
    return "\n".join(["### Beside the paper (final CD, and its ratio to diffusion)", "",
                      "The paper's rows: its Tables I and II, the real cell, 5 runs; its ACT "
                      "and VINN are single-goal on Line and Cone, ours multi-goal.", ""] + lines)
