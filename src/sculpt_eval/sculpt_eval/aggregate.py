"""Figures of a set of episode records: the CD curve and overshoot of an episode, the mean
and spread of each metric, and the confusion matrix (which goal each final shape is nearest)."""
from __future__ import annotations

import numpy as np

from sculpt_core.metrics import chamfer

STOP_AT_BEST = 0.0005      # m: an episode "stops at its best" if its final CD is this close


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
    """Mean and spread of the kept runs; a run an operator marked void (``void``: its reason)
    is counted, with its reason, and left out of every figure."""
    keys = ("chamfer", "emd", "hausdorff", "n_grasps", "inference_time")
    voided = [r for r in runs if r.get("void")]
    runs = [r for r in runs if not r.get("void")]
    out = {k: (float(np.mean([r[k] for r in runs])), float(np.std([r[k] for r in runs])))
           if runs else (float("nan"), float("nan")) for k in keys}
    out["runs"], out["failed"] = len(runs), sum(bool(r.get("failed")) for r in runs)
    if voided:
        out["void"] = len(voided)
        out["void_reasons"] = [r["void"] for r in voided]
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
            for r in [r for r in records if not r.get("void")][:runs]:
                final = np.asarray(r["final_state"])
                closest = min(goals, key=lambda g: chamfer(final, goals[g]))
                row[closest] += 1
    return out
