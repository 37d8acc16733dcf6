"""Benchmarks of the policy (figures printed, nothing asserted).

    sculpt-bench-policy [--runs 30] [--reference-runs 30] [--no-service] [--no-train]

- inference per answer (resample + encode state and goal + denoise), p50/p90: compact at its
  default (config.json's sampler and consensus: K chunks in one batch) and with one sample,
  paper at its DDIM-8, and in the same run the reference path (paper preset, 100 DDPM steps,
  fp32); the ratio paper-DDIM vs reference;
- through the ROS service from a client process, the server on one torch thread: compact's
  default beside DDPM-100 x 8 (the default before), DDIM-8 x 8 (what checks the default's
  stops), its distilled consistency net's one pass x 16 unrefined (when it has one) and its
  single pass (``?steps=1&consensus=1``), as ratios;
- training throughput (samples/s) of both presets on this CPU.
Weights: models/compact if present, else random (timing does not depend on them).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from sculpt_core.cell_config import load_cell
from sculpt_core.paths import model_path

from .checkpoint import save_checkpoint
from .checkpoint_predictor import CheckpointPredictor
from .normalizer import MinMaxNormalizer
from .policies import build_policy, config_from_dict
from .synthetic import synthetic_clouds
from .train_config import load_config


def stats(times) -> str:
    ms = np.asarray(times) * 1e3
    return f"p50 {np.median(ms):7.1f} ms  p90 {np.percentile(ms, 90):7.1f} ms  (n={len(ms)})"


def random_checkpoint(preset: str, root: Path) -> Path:
    """A checkpoint of the preset with random weights, its normaliser spanning the workspace."""
    cfg = load_config(f"policy/{preset}.yaml")
    w = load_cell().workspace
    norm = MinMaxNormalizer([w.x[0], w.y[0], w.z[0], w.yaw[0], w.width[0], -1],
                            [w.x[1], w.y[1], w.z[1], w.yaw[1], w.width[1], 1])
    return save_checkpoint(root / preset, build_policy(config_from_dict(cfg["policy"]), norm))


def time_predictor(pred, runs):
    state, goal = synthetic_clouds()
    pred.predict(state, goal, None, seed=1)          # warm-up
    times = []
    for i in range(runs):
        t0 = time.perf_counter()
        pred.predict(state, goal, None, seed=i + 1)
        times.append(time.perf_counter() - t0)
    return times


def train_throughput(preset: str, batch: int, steps: int = 3) -> float:
    cfg = load_config(f"policy/{preset}.yaml")
    policy = build_policy(config_from_dict(cfg["policy"]),
                          MinMaxNormalizer(-np.ones(6), np.ones(6)))
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-4)
    n = policy.cfg.num_points
    s, g = torch.rand(batch, n, 3) * 0.1, torch.rand(batch, n, 3) * 0.1
    prev, chunk = torch.zeros(batch, 6), torch.rand(batch, policy.cfg.horizon, 6) * 2 - 1
    times = []
    for i in range(steps + 1):
        t0 = time.perf_counter()
        loss = policy(s, g, prev, chunk)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i:
            times.append(time.perf_counter() - t0)
    return batch / float(np.median(times)), float(np.median(times))


# Untimed calls of each policy before any is timed. The timed calls then take the policies in
# turn, call by call: timed one policy after another, the first one timed answered 1.2-1.5x
# slower than the same spec timed later in the same server (not in process; not traced).
SERVICE_WARMUP = 3


def service_latency(served: dict[str, str], runs: int, threads: int = 1
                    ) -> dict[str, tuple[list[float], list[float]]]:
    """policy_server in its own process (``torch_threads`` = threads) serving ``served``
    (name -> spec), called from this one, the policies in turn: per name, the round trips and
    the server's own inference times (the response's inference_time), in seconds."""
    import rclpy
    from sculpt_msgs.srv import PredictGrasps

    from sculpt_msgs_py.runtime import wait_until_ready
    from sculpt_msgs_py.point_cloud2 import arrays_to_cloud
    from sculpt_core.paths import config_dir
    ros = {"ROS_DOMAIN_ID": str(90 + os.getpid() % 10),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_LOG_DIR": tempfile.mkdtemp(),
           "FASTRTPS_DEFAULT_PROFILES_FILE": str(config_dir() / "fastdds_large_data.xml")}
    os.environ.update(ros)            # this process is the client: same discovery settings
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    exe = Path(sys.executable).parent / "policy_server"
    policies = "[" + ",".join(f"'{name}={spec}'" for name, spec in served.items()) + "]"
    server = subprocess.Popen([str(exe), "--ros-args", "-p", f"policies:={policies}",
                               "-p", f"torch_threads:={threads}"], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        rclpy.init(domain_id=int(env["ROS_DOMAIN_ID"]))
        node = rclpy.create_node("bench_client")
        client = node.create_client(PredictGrasps, "/sculpt/predict_grasps")
        if not wait_until_ready(client, 120):
            raise RuntimeError("policy_server did not come up")
        state, goal = synthetic_clouds()
        req = PredictGrasps.Request()
        frame = load_cell().base_frame
        req.state = arrays_to_cloud(state, frame, 1)
        req.goal = arrays_to_cloud(goal, frame, 1)

        def call(seed: int):
            req.seed = seed
            t0 = time.perf_counter()
            fut = client.call_async(req)
            while not fut.done():
                rclpy.spin_once(node, timeout_sec=0.001)
            assert fut.result().success, fut.result().message
            return time.perf_counter() - t0, fut.result().inference_time

        for name in served:
            req.policy = name
            for i in range(SERVICE_WARMUP):
                call(i + 1)
        figures = {name: ([], []) for name in served}
        for i in range(runs):
            for name, (times, inference) in figures.items():
                req.policy = name
                round_trip, inside = call(i + 1)
                times.append(round_trip)
                inference.append(inside)
        node.destroy_node()
        rclpy.try_shutdown()
        return figures
    finally:
        server.terminate()
        server.wait(30)


def service_comparison(checkpoint: Path, runs: int) -> None:
    """The checkpoint's default beside DDPM-100 x 8 (the paper's sampler with consensus),
    DDIM-8 x 8, the consistency net's one pass x 16 unrefined (a distilled checkpoint) and its
    single pass (``steps=1&consensus=1``), through the service on one torch thread. The
    synthetic clouds are no finished shape: a default that checks its stops answers them
    without the check, which costs what its sampler's row does."""
    default = CheckpointPredictor(checkpoint)
    served = {"default": str(checkpoint),
              # the paper's sampler with consensus, compact's default before: K resamplings
              "ddpm-100 x8": f"{checkpoint}?sampler=ddpm&consensus=8&resample=each",
              # the few-step DDIM nearest DDPM-100's closed-loop CD (levers.md)
              "ddim-8 x8": f"{checkpoint}?sampler=ddim&steps=8&consensus=8&resample=each",
              "single pass": f"{checkpoint}?steps=1&consensus=1"}
    if default.policy.cfg.consistency:
        served["consistency-1 x16"] = \
            f"{checkpoint}?sampler=consistency&steps=1&consensus=16&resample=once"
    figures = service_latency(served, runs, threads=1)
    single = np.median(figures["single pass"][0])
    name = default.sampling
    for key, (times, inside) in figures.items():
        label = f"default ({name.name}, x{name.consensus})" if key == "default" else key
        print(f"{checkpoint.name} via /sculpt/predict_grasps, 1 torch thread, {label:28s}: "
              f"{stats(times)}; {np.median(times) / single:5.1f}x the single pass; in the "
              f"server {np.median(inside) * 1e3:.1f} ms")


def sampler_quality(checkpoint: Path, data: Path, step_counts=(4, 6, 8, 10, 16, 20),
                    samples: int = 4) -> None:
    """Error of the first predicted grasp against the demonstrated one on held-out (Test)
    demos, for DDIM at several step counts and for DDPM-100 (the reference sampler)."""
    from sculpt_core.demo_files import read_demos
    demos = read_demos(data, splits=("Test",))   # an error if there is no Test split
    loaded = CheckpointPredictor(checkpoint)
    configs = [("ddim", k) for k in step_counts] + [("ddpm", None)]
    for sampler, steps in configs:
        pred = loaded.with_sampling(sampler=sampler, steps=steps)
        pos, width, yaw, t = [], [], [], []
        for d in demos:
            for j in range(len(d.actions)):
                prev = d.actions[j - 1] if j else None
                for k in range(samples):
                    out = pred.predict(d.states[j], d.goal, prev, seed=1 + k)
                    a = out.chunk[0]
                    pos.append(np.linalg.norm(a[:3] - d.actions[j, :3]))
                    width.append(abs(a[4] - d.actions[j, 4]))
                    yaw.append(abs(np.sin(a[3] - d.actions[j, 3])))    # half-turn symmetric
                    t.append(out.inference_time)
        print(f"{pred.sampler_name.upper():8s}: first-grasp error on {len(demos)} held-out demos:"
              f" position {np.mean(pos) * 1000:5.1f} mm, width {np.mean(width) * 1000:4.1f} mm,"
              f" |sin dyaw| {np.mean(yaw):.3f}; {np.median(t) * 1000:6.1f} ms per answer")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Policy benchmarks.")
    parser.add_argument("--runs", type=int, default=30)
    parser.add_argument("--reference-runs", type=int, default=30)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--no-service", action="store_true")
    parser.add_argument("--no-train", action="store_true")
    parser.add_argument("--quality", type=Path, metavar="DATA_DIR",
                        help="only compare DDIM step counts with DDPM-100 on held-out demos")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.quality:
        sampler_quality(model_path("models/compact"), args.quality)
        return
    tmp = Path(tempfile.mkdtemp())
    shipped = model_path("models/compact")
    compact_ckpt = shipped if (shipped / "config.json").exists() else random_checkpoint(
        "compact", tmp)
    paper_ckpt = random_checkpoint("paper", tmp)
    compact = CheckpointPredictor(compact_ckpt)
    paper = CheckpointPredictor(paper_ckpt)
    print(f"torch {torch.__version__}, {args.threads} threads; compact weights: {compact_ckpt}")
    c = time_predictor(compact, args.runs)
    print(f"compact  {compact.sampler_name.upper():8s} fp32: {stats(c)} (its default)")
    if compact.consensus > 1:      # the shipped default: K chunks in one batch
        one = time_predictor(compact.with_sampling(consensus=1), args.runs)
        print(f"compact  {compact.sampler_name.upper():8s} one sample (consensus=1): "
              f"{stats(one)}; the default consensus={compact.consensus} costs "
              f"{np.median(c) / np.median(one):.1f}x one sample (p50)")
    p = time_predictor(paper, args.runs)
    print(f"paper    {paper.sampler_name.upper():8s} fp32: {stats(p)}")
    r = time_predictor(paper.with_sampling(sampler="ddpm"), args.reference_runs)
    print(f"reference paper DDPM-100 fp32: {stats(r)}")
    print(f"paper DDIM vs reference DDPM-100: {np.median(r) / np.median(p):.1f}x faster (p50)")
    if not args.no_service:
        service_comparison(compact_ckpt, args.runs)
    if not args.no_train:
        for preset, batch in (("compact", 64), ("paper", 8)):
            sps, step = train_throughput(preset, batch)
            print(f"training {preset:7s}: {sps:6.1f} samples/s ({step:.2f} s per step of "
                  f"batch {batch})")


if __name__ == "__main__":
    main()
