"""Load test of a running policy_server: N client processes call PredictGrasps back to back.

    sculpt-load-policy [--clients 4] [--seconds 20] [--policy NAME] [--json FILE]

Each client is its own process (own DDS participant), starts at the same instant, and calls
as fast as answers come for ``--seconds``; a call fails on success=false or no answer within
``--call-timeout``. Prints calls, failures, p50/p99/max latency and throughput; exits 1 when
any call failed. Uses the environment's ROS_DOMAIN_ID (point it at the server's).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def worker(args) -> None:
    from sculpt_msgs.srv import PredictGrasps

    from sculpt_core.cell_config import load_cell
    from sculpt_msgs_py.point_cloud2 import arrays_to_cloud
    from sculpt_msgs_py.runtime import BackgroundNode, wait_future, wait_until_ready

    from .synthetic import synthetic_clouds

    ros = BackgroundNode(f"load_client_{os.getpid()}")
    client = ros.node.create_client(PredictGrasps, args.service)
    out = {"latencies": [], "failures": []}
    try:
        if not wait_until_ready(client, 60.0):
            out["failures"].append(f"{args.service} did not appear within 60 s")
            return
        cell = load_cell()
        state, goal = synthetic_clouds(os.getpid(), cell)
        req = PredictGrasps.Request(policy=args.policy)
        req.state = arrays_to_cloud(state, cell.base_frame, 1)
        req.goal = arrays_to_cloud(goal, cell.base_frame, 1)
        while time.time() < args.start_at:
            time.sleep(0.005)
        end = args.start_at + args.seconds
        seed = 0
        while time.time() < end:
            seed += 1
            req.seed = seed
            t0 = time.perf_counter()
            try:
                resp = wait_future(client.call_async(req), args.call_timeout, "predict")
                ok, why = resp.success, resp.message
            except TimeoutError as exc:
                ok, why = False, str(exc)
            out["latencies"].append(time.perf_counter() - t0)
            if not ok:
                out["failures"].append(why)
    finally:
        Path(args.out).write_text(json.dumps(out))
        ros.close()


def run_load(clients: int, seconds: float, policy: str = "",
             service: str = "/sculpt/predict_grasps", call_timeout: float = 30.0,
             start_delay: float = 8.0, env: dict | None = None) -> dict:
    """Run the clients; returns {'calls', 'failures', 'failure_messages', 'p50_ms', 'p99_ms',
    'max_ms', 'calls_per_s', 'clients'}."""
    start_at = time.time() + start_delay            # all clients discovered by then
    with tempfile.TemporaryDirectory() as tmp:
        procs, outs = [], []
        for i in range(clients):
            out = Path(tmp) / f"client{i}.json"
            outs.append(out)
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "sculpt_policy.load_test", "--worker", "--out", str(out),
                 "--start-at", str(start_at), "--seconds", str(seconds), "--policy", policy,
                 "--service", service, "--call-timeout", str(call_timeout)], env=env))
        for proc in procs:
            proc.wait(timeout=start_delay + seconds + call_timeout + 90)
        latencies, failures = [], []
        for i, out in enumerate(outs):
            if not out.is_file():
                failures.append(f"client {i} wrote no results (exit {procs[i].returncode})")
                continue
            data = json.loads(out.read_text())
            latencies += data["latencies"]
            failures += data["failures"]
    ms = np.asarray(latencies) * 1e3 if latencies else np.full(1, np.nan)
    return {"clients": clients, "seconds": seconds, "calls": len(latencies),
            "failures": len(failures), "failure_messages": sorted(set(failures))[:10],
            "p50_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(ms.max()), "calls_per_s": len(latencies) / seconds}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--clients", type=int, default=4)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--policy", default="", help="policy name ('' = server default)")
    parser.add_argument("--service", default="/sculpt/predict_grasps")
    parser.add_argument("--call-timeout", type=float, default=30.0)
    parser.add_argument("--json", type=Path, help="also write the figures here")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    parser.add_argument("--start-at", type=float, default=0.0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        worker(args)
        return
    res = run_load(args.clients, args.seconds, args.policy, args.service, args.call_timeout)
    print(f"{res['clients']} clients x {res['seconds']:.0f} s on {args.service}: "
          f"{res['calls']} calls, {res['failures']} failed; latency p50 {res['p50_ms']:.1f} ms, "
          f"p99 {res['p99_ms']:.1f} ms, max {res['max_ms']:.1f} ms; "
          f"{res['calls_per_s']:.1f} calls/s")
    for msg in res["failure_messages"]:
        print(f"  failure: {msg}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))
    raise SystemExit(1 if res["failures"] else 0)


if __name__ == "__main__":
    main()
