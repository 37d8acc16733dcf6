"""Soak: many predictions and fusions in one process; resident memory growth after warm-up.

    sculpt-soak [--predict 1000] [--fusions 1000] [--warmup 100] [--policy models/compact]

Predictions go through the codec as the service sees them (clouds encoded to PointCloud2 and
decoded) into the policy; fusions decode four 640x480 camera messages and fuse them. RSS is
sampled after the warm-up calls of each kind and at the end; the growth between the two is
the figure (goal: < 5 %). Prints the figures, nothing asserted; --json writes them.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import psutil

from sculpt_core.cell_config import load_cell
from sculpt_msgs_py.point_cloud2 import arrays_to_cloud, cloud_to_arrays, decode_points
from sculpt_perception_tools.bench import render_messages
from sculpt_perception.fusion import FusionConfig, crop_camera, fuse
from sculpt_policy.registry import make_predictor
from sculpt_policy.synthetic import synthetic_clouds


def rss_mb() -> float:
    return psutil.Process().memory_info().rss / 2**20


def soak(n_predict: int, n_fusions: int, warmup: int, policy: str,
         report=print) -> dict:
    cell = load_cell()
    predictor = make_predictor(policy, cell=cell)
    cfg = FusionConfig.from_cell(cell)
    messages = render_messages(cell)
    state, goal = synthetic_clouds(0, cell)
    rng = np.random.default_rng(0)

    def predict(i):
        s = cloud_to_arrays(arrays_to_cloud(state, cell.base_frame, i), False).xyz
        g = cloud_to_arrays(arrays_to_cloud(goal, cell.base_frame, i), False).xyz
        previous = None if i % 2 else np.array([0.6, 0.0, 0.13, 0.2, 0.03])
        predictor.predict(s, g, previous, seed=i)

    def fusion(i):
        parts = []
        for msg, cam in zip(messages, cfg.cameras):
            xyz, rgb = decode_points(msg)
            parts.append(crop_camera(xyz, rgb, cam, cfg.crop, i))
        fuse(parts, cfg, rng)

    total = max(n_predict, n_fusions)
    t0 = time.perf_counter()
    baseline = None
    samples = []
    for i in range(total):
        if i < n_predict:
            predict(i)
        if i < n_fusions:
            fusion(i)
        if i + 1 == min(warmup, total):
            baseline = rss_mb()
            report(f"after warm-up ({i + 1} of each): RSS {baseline:.1f} MB")
        if (i + 1) % 100 == 0 or i + 1 == total:
            samples.append((i + 1, rss_mb()))
            report(f"{i + 1:5d}: RSS {samples[-1][1]:.1f} MB  ({time.perf_counter() - t0:.0f} s)")
    final = rss_mb()
    baseline = baseline or samples[0][1]
    return {"predict_calls": n_predict, "fusions": n_fusions, "warmup": warmup,
            "policy": policy, "rss_after_warmup_mb": baseline, "rss_final_mb": final,
            "rss_peak_sampled_mb": max(v for _, v in samples),
            "growth_percent": 100.0 * (final - baseline) / baseline,
            "seconds": time.perf_counter() - t0, "samples": samples}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--predict", type=int, default=1000)
    parser.add_argument("--fusions", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=100)
    parser.add_argument("--policy", default="models/compact", help="a policy_server spec")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    res = soak(args.predict, args.fusions, args.warmup, args.policy)
    print(f"soak: {args.predict} predictions ({args.policy}) + {args.fusions} fusions in "
          f"{res['seconds']:.0f} s; RSS {res['rss_after_warmup_mb']:.1f} MB after warm-up -> "
          f"{res['rss_final_mb']:.1f} MB at the end: growth {res['growth_percent']:+.2f} %")
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
