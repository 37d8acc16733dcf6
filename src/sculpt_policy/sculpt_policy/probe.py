"""Offline probes of policies on held-out demonstrations (no simulator): what a policy does at
the states a demonstrator visited, in a minute instead of the hour an evaluation takes.

    sculpt-probe-policy SPEC [SPEC ...] --data DIR [--shapes x ...] [--samples 8] [--json FILE]

SPEC as policy_server and sculpt-eval take it (registry.py). Per goal shape, over the Test
demonstrations of DIR, ``--samples`` predictions (seeds 1..; the predictors take seed 0 as
unseeded) per state:

- ``yaw_off_deg``: at the fresh block, how far (deg, modulo the gripper's half turn) each grasp
  of the first chunk lies from the nearest yaw the Train demonstrations of that shape used.
  X's +-45 deg averaged to 0 is 45 off; Line's 90 hedged to 0 is 90 off.
- ``goal``: the first grasp at the fresh block asked with each shape's goal, classified as the
  shape whose Train grasps are nearest (``grasp_features``); ``follows`` is the share classified
  as the goal asked, ``confusion[asked][classified]`` the counts.
- ``next_grasp``: at every state before the finished one, the chunk's first grasp against the
  nearest (``grasp_features``) of the grasps the demonstrator still had to make from there (its
  order is a coin flip, so any of them is right): yaw off (deg, modulo the half turn), xy off
  and width off (mm), the means over all those states and ``yaw_off_by_step`` (index j of the
  state). X's later arm pinches at the wrong yaw show here and not in ``yaw_off_deg``.
- ``stops_now``: how often the policy's chunk starts with the stop token (done, no grasp) at
  the fresh block (should be 0), at the states in between (the demonstrator went on) and at the
  finished shape (should be 1); ``ends_early``: how often, at a state before the finished one,
  the chunk's stop token comes before the demonstrator's last grasp.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sculpt_core.demo_files import read_demos
from .registry import make_predictor

# yaw as (cos 2 yaw, sin 2 yaw) (the half-turn symmetry) times this length, next to metres
YAW_FEATURE_M = 0.01


def grasp_features(grasps) -> np.ndarray:
    g = np.atleast_2d(np.asarray(grasps, np.float64))
    return np.column_stack([g[:, :3], YAW_FEATURE_M * np.cos(2 * g[:, 3]),
                            YAW_FEATURE_M * np.sin(2 * g[:, 3]), g[:, 4]])


def yaw_off_deg(yaws, demonstrated) -> np.ndarray:
    """For each yaw (rad), the distance (deg, in [0, 90]) to the nearest demonstrated yaw,
    modulo a half turn."""
    d = np.subtract.outer(np.asarray(yaws, np.float64), np.asarray(demonstrated, np.float64))
    d = np.abs(np.remainder(np.degrees(d) + 90.0, 180.0) - 90.0)
    return d.min(axis=1)


class GraspClassifier:
    """The shape whose Train grasps lie nearest, each feature scaled by the Train range."""

    def __init__(self, grasps_by_shape: dict):
        self.sets = {s: grasp_features(g) for s, g in grasps_by_shape.items()}
        every = np.concatenate(list(self.sets.values()))
        self.span = np.maximum(every.max(0) - every.min(0), 1e-6)

    def __call__(self, grasp) -> str:
        f = grasp_features(grasp)[0]
        return min(self.sets, key=lambda s: np.min(np.linalg.norm((self.sets[s] - f) / self.span,
                                                                  axis=1)))


def next_grasp_error(grasp, remaining) -> tuple[float, float, float]:
    """(yaw off deg, xy off mm, width off mm) of ``grasp`` to the nearest of ``remaining``."""
    r = np.atleast_2d(np.asarray(remaining, np.float64))
    match = r[np.argmin(np.linalg.norm(grasp_features(r) - grasp_features(grasp), axis=1))]
    return (float(yaw_off_deg([grasp[3]], [match[3]])[0]),
            1e3 * float(np.linalg.norm(np.asarray(grasp[:2]) - match[:2])),
            1e3 * abs(float(grasp[4] - match[4])))


def goal_confusion(predictor, test, goals: dict, classify, samples: int) -> dict:
    """confusion[asked][classified]: every Test demo's fresh block, asked for each goal; its
    first grasp classified by shape."""
    confusion = {a: {c: 0 for c in goals} for a in goals}
    for d in test:
        for asked, goal in goals.items():
            for seed in range(1, samples + 1):
                p = predictor.predict(d.states[0], goal, None, seed=seed)
                if len(p.grasps):
                    confusion[asked][classify(p.grasps[0])] += 1
    return confusion


def probe(predictor, demos, samples: int = 8) -> dict:
    train = [d for d in demos if d.split == "Train"]
    test = [d for d in demos if d.split == "Test"]
    if not train or not test:
        raise ValueError("the probes need Train and Test demonstrations")
    shapes = sorted({d.shape for d in test})
    grasps = {s: np.concatenate([d.actions for d in train if d.shape == s]) for s in shapes}
    goals = {s: next(d.goal for d in test if d.shape == s) for s in shapes}
    confusion = goal_confusion(predictor, test, goals, GraspClassifier(grasps), samples)
    out = {}
    for shape in shapes:
        off, stops, early = [], {"fresh": [], "between": [], "finished": []}, []
        nxt, by_step, flags = [], {}, []
        for d in (d for d in test if d.shape == shape):
            last = len(d.actions)
            for seed in range(1, samples + 1):
                for j in range(last + 1):
                    p = predictor.predict(d.states[j], d.goal, d.actions[j - 1] if j else None,
                                          seed=seed)
                    if j == 0:
                        off.extend(yaw_off_deg(p.grasps[:, 3], grasps[shape][:, 3]))
                    flags.extend(p.chunk[:, 5])
                    where = "fresh" if j == 0 else "finished" if j == last else "between"
                    stops[where].append(p.done and not len(p.grasps))
                    if j < last:
                        early.append(p.done and j + len(p.grasps) < last)
                        if len(p.grasps):
                            e = next_grasp_error(p.grasps[0], d.actions[j:])
                            nxt.append(e)
                            by_step.setdefault(j, []).append(e[0])
        total = sum(confusion[shape].values())
        out[shape] = {"yaw_off_deg": float(np.mean(off)) if off else None,
                      "goal": {"confusion": confusion[shape],
                               "follows": confusion[shape][shape] / total if total else None},
                      "stops_now": {k: float(np.mean(v)) if v else None
                                    for k, v in stops.items()},
                      "ends_early": float(np.mean(early)) if early else None,
                      "stop_flag_unsure": float(np.mean(np.abs(flags) < 0.5)),
                      "next_grasp": {
                          **{k: float(v) for k, v in zip(
                              ("yaw_off_deg", "xy_off_mm", "width_off_mm"),
                              np.mean(nxt, axis=0) if nxt else (np.nan,) * 3)},
                          "yaw_off_by_step": [float(np.mean(by_step[j]))
                                              for j in sorted(by_step)]}}
    return out


def format_row(spec: str, result: dict) -> str:
    def pct(v):
        return "-" if v is None else f"{100 * v:3.0f}%"
    def deg(v):
        return "-" if v is None else f"{v:.1f}"
    cells = [f"{s}: yaw off {deg(r['yaw_off_deg'])} deg, follows {pct(r['goal']['follows'])}, "
             f"stops now fresh/between/finished {pct(r['stops_now']['fresh'])}/"
             f"{pct(r['stops_now']['between'])}/{pct(r['stops_now']['finished'])}, "
             f"ends early {pct(r['ends_early'])}, stop flags unsure "
             f"{pct(r['stop_flag_unsure'])}\n    next grasp off: yaw "
             f"{deg(r['next_grasp']['yaw_off_deg'])} deg, xy {r['next_grasp']['xy_off_mm']:.1f} "
             f"mm, width {r['next_grasp']['width_off_mm']:.1f} mm; yaw by step "
             + " ".join(f"{v:.0f}" for v in r['next_grasp']['yaw_off_by_step'])
             for s, r in result.items()]
    return f"{spec}\n  " + "\n  ".join(cells)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("policies", nargs="+", metavar="SPEC")
    ap.add_argument("--data", required=True, help="demonstrations (Train and Test splits)")
    ap.add_argument("--shapes", nargs="+", help="only these shapes (e.g. for a single-goal "
                    "policy; the goal classification then tells only these apart)")
    ap.add_argument("--samples", type=int, default=8, help="predictions per state (seeds 1..)")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args(argv)
    demos = read_demos(args.data, shapes=args.shapes)
    results = {}
    for spec in args.policies:
        results[spec] = probe(make_predictor(spec.replace("{data}", args.data)), demos,
                              args.samples)
        print(format_row(spec, results[spec]), flush=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
