"""Benchmark: cloud_fusion at camera rate. Four 640x480 organised realsense-layout clouds
(point_step 20, invalid depth as zeros, the four cameras stamped alike) are published from a
separate process at each given rate; the real cloud_fusion executable fuses them.

    sculpt-bench-ingest [--rates 5 15 30] [--duration 20] [--capture-period 1.0] [--free-running]

Printed per rate: the perception process's CPU (cores, user + system over the window) and, as
the reference measured in the same run, the CPU of a bare subscriber that only takes every
frame (what subscribing to the four streams costs before any processing),
/sculpt/clay_cloud's rate and largest gap, captures (requested with not_before = now: how
many came from all four cameras, latency p50/p90 after not_before), and the frames cloud_fusion
counted (published, taken, fused, skipped, superseded, malformed; from /diagnostics). Timings are figures,
never assertions; CI runs ``--rates 15 --duration 4`` to check it still runs.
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

PUBLISHER_MODULE = "sculpt_perception_tools.bench_ingest"


# --- the camera publisher (its own process) --------------------------------------------------
def publish(rate: float, cell_file: str, free_running: bool = False) -> None:
    """The four cameras at ``rate``: in perfect sync (one stamp for all), or free running
    (camera i a quarter period after camera i-1, each stamped when it publishes)."""
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import PointCloud2

    from sculpt_core.cell_config import load_cell

    from .bench import render_messages
    cell = load_cell(cell_file)
    msgs = render_messages(cell)
    rclpy.init()
    node = rclpy.create_node("bench_camera_publisher")
    pubs = [node.create_publisher(PointCloud2, c.topic, qos_profile_sensor_data)
            for c in cell.cameras]
    print("publishing", flush=True)
    phases = [i / (len(pubs) * rate) if free_running else 0.0 for i in range(len(pubs))]
    start, k = time.monotonic(), 0
    try:
        while rclpy.ok():
            stamp = node.get_clock().now().to_msg()
            for pub, msg, phase in zip(pubs, msgs, phases):
                if free_running:
                    time.sleep(max(0.0, start + k / rate + phase - time.monotonic()))
                    stamp = node.get_clock().now().to_msg()
                msg.header.stamp = stamp
                pub.publish(msg)
            k += 1
            time.sleep(max(0.0, start + k / rate - time.monotonic()))
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


# --- the reference: a bare subscriber (its own process) --------------------------------------
def subscribe_only(cell_file: str) -> None:
    """Take every frame of every camera in a callback that does nothing (sensor-data QoS)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import PointCloud2

    from sculpt_core.cell_config import load_cell
    rclpy.init()
    node = rclpy.create_node("bench_bare_subscriber")
    for cam in load_cell(cell_file).cameras:
        node.create_subscription(PointCloud2, cam.topic, lambda msg: None,
                                 qos_profile_sensor_data)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, Exception):
        pass


def _publisher(rate: float, cell_file: str, free_running: bool, env: dict):
    return subprocess.Popen(
        [sys.executable, "-m", PUBLISHER_MODULE, "--publish", str(rate), "--cell", cell_file]
        + (["--free-running"] if free_running else []), env=env, stdout=subprocess.DEVNULL,
        stderr=subprocess.STDOUT)


def reference_cpu(rate: float, duration: float, env: dict, cell_file: str,
                  free_running: bool = False) -> float:
    """CPU (cores) of the bare subscriber over ``duration`` at ``rate``."""
    procs = [_publisher(rate, cell_file, free_running, env),
             subprocess.Popen([sys.executable, "-m", PUBLISHER_MODULE, "--subscribe-only", "1",
                               "--cell", cell_file], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        time.sleep(8.0)               # the publisher renders its scene, discovery settles
        cpu0, t0 = _cpu_seconds(procs[1].pid), time.monotonic()
        time.sleep(duration)
        return (_cpu_seconds(procs[1].pid) - cpu0) / (time.monotonic() - t0)
    finally:
        _stop(procs)


# --- the measurement ---------------------------------------------------------------------
def _cpu_seconds(pid: int) -> float:
    import psutil
    t = psutil.Process(pid).cpu_times()
    return t.user + t.system


def _stop(procs) -> None:
    """SIGINT to every process, SIGKILL to those still running 10 s later."""
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(2)
    for proc in procs:
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()


def _percentile(values, q):
    return float(np.percentile(values, q)) if len(values) else float("nan")


def measure(rate: float, duration: float, capture_period: float, env: dict, cell_file: str,
            fusion_args: list[str], free_running: bool = False) -> dict:
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import PointCloud2
    from sculpt_msgs.srv import CaptureCloud

    from sculpt_msgs_py.diagnostics_ros import from_diagnostic_array
    from sculpt_core.paths import config_path
    from sculpt_msgs_py.point_cloud2 import ns_to_stamp
    from sculpt_msgs_py.runtime import BackgroundNode, wait_future, wait_until_ready

    procs = []
    log = open(Path(env["ROS_LOG_DIR"]) / f"cloud_fusion_{rate:g}hz.log", "wb")
    try:
        procs.append(_publisher(rate, cell_file, free_running, env))
        fusion = subprocess.Popen(
            [str(Path(sys.executable).parent / "cloud_fusion"), "--ros-args", "--params-file",
             str(config_path("cloud_fusion.yaml")), "-p", f"cell_config:={cell_file}",
             *fusion_args], env=env, stdout=log, stderr=subprocess.STDOUT)
        procs.append(fusion)
        client_node = BackgroundNode("bench_ingest")
        node = client_node.node
        arrivals, diagnostics = [], {}
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(PointCloud2, "/sculpt/clay_cloud",
                                 lambda m: arrivals.append(time.monotonic()), latched)

        def on_diagnostics(msg):
            for status in from_diagnostic_array(msg):
                diagnostics[status.name] = status.values
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
        capture = node.create_client(CaptureCloud, "/sculpt/capture")
        if not wait_until_ready(capture, 60.0):
            raise RuntimeError("cloud_fusion did not come up")
        # Warm-up: until a first capture from all cameras succeeds (publisher rendering).
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            req = CaptureCloud.Request(not_before=ns_to_stamp(node.get_clock().now().nanoseconds),
                                       timeout=2.0)
            if wait_future(capture.call_async(req), 30, "capture").success:
                break
        cpu0, t0 = _cpu_seconds(fusion.pid), time.monotonic()
        totals0 = dict(diagnostics)
        arrivals.clear()
        latencies, complete, failed, partial = [], 0, [], 0
        while time.monotonic() - t0 < duration:
            not_before = node.get_clock().now().nanoseconds
            req = CaptureCloud.Request(not_before=ns_to_stamp(not_before), timeout=5.0)
            resp = wait_future(capture.call_async(req), 30, "capture")
            answered = node.get_clock().now().nanoseconds
            if not resp.success:
                failed.append(resp.message)
            elif "missing" in resp.message:
                partial += 1
            else:
                complete += 1
                latencies.append((answered - not_before) / 1e9)
            time.sleep(max(0.0, capture_period - (answered - not_before) / 1e9))
        wall = time.monotonic() - t0
        cpu = (_cpu_seconds(fusion.pid) - cpu0) / wall
        time.sleep(1.2)                       # one more diagnostics period
        frames = {}
        for key in ("published", "taken", "used", "skipped", "superseded", "malformed"):
            frames[key] = sum(int(v.get(key, 0)) - int(totals0.get(name, {}).get(key, 0))
                              for name, v in diagnostics.items() if "topic" in v)
        gaps = np.diff(arrivals) if len(arrivals) > 1 else np.array([float("nan")])
        client_node.close()
        return {"rate": rate, "cpu": cpu, "wall": wall,
                "published_hz": max(len(arrivals) - 1, 0) / wall, "max_gap": float(gaps.max()),
                "captures": complete + partial + len(failed), "complete": complete,
                "partial": partial, "failed": failed, "p50": _percentile(latencies, 50),
                "p90": _percentile(latencies, 90), "frames": frames}
    finally:
        _stop(procs)
        log.close()


def report(r: dict) -> str:
    f = r["frames"]
    lines = [f"{r['rate']:>5.1f} Hz x 4 cameras: cloud_fusion CPU {r['cpu']:.2f} cores "
             f"({r['cpu'] / r['reference_cpu']:.2f}x a bare subscriber's "
             f"{r['reference_cpu']:.2f}) | "
             f"/sculpt/clay_cloud {r['published_hz']:.1f} Hz (max gap {r['max_gap']:.2f} s) | "
             f"captures {r['complete']}/{r['captures']} from all 4 cameras, p50 "
             f"{r['p50'] * 1e3:.0f} ms, p90 {r['p90'] * 1e3:.0f} ms after not_before"
             + (f", {r['partial']} partial" if r["partial"] else ""),
             f"      frames: {f['published']} published, {f['taken']} taken, {f['used']} fused; "
             f"dropped: {f['skipped']} never taken (keep-latest or lost), {f['superseded']} "
             f"taken but superseded, {f['malformed']} malformed"]
    for message in r["failed"][:3]:
        lines.append(f"      failed capture: {message}")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rates", type=float, nargs="+", default=[5.0, 15.0, 30.0])
    parser.add_argument("--duration", type=float, default=20.0, help="s measured per rate")
    parser.add_argument("--capture-period", type=float, default=1.0)
    parser.add_argument("--cell", default="cell.yaml")
    parser.add_argument("--publish", type=float, help=argparse.SUPPRESS)   # the publisher
    parser.add_argument("--subscribe-only", type=float, help=argparse.SUPPRESS)
    parser.add_argument("--free-running", action="store_true",
                        help="cameras not synchronised: each a quarter period after the last")
    parser.add_argument("-p", "--fusion-param", action="append", default=[],
                        metavar="NAME:=VALUE", help="a cloud_fusion parameter")
    args = parser.parse_args(argv)
    if args.publish:
        publish(args.publish, args.cell, args.free_running)
        return
    if args.subscribe_only:
        subscribe_only(args.cell)
        return
    from sculpt_core.paths import config_path
    fusion_args = [a for p in args.fusion_param for a in ("-p", p)]
    with tempfile.TemporaryDirectory() as logs:
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_LOG_DIR=logs,
                   OMP_NUM_THREADS="1", OMP_WAIT_POLICY="PASSIVE",
                   FASTRTPS_DEFAULT_PROFILES_FILE=str(config_path("fastdds_large_data.xml")))
        env.setdefault("ROS_DOMAIN_ID", str(90 + os.getpid() % 10))
        os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                               "FASTRTPS_DEFAULT_PROFILES_FILE")})
        print(f"cloud_fusion ingest, 4 x 640x480 organised point_step-20 clouds "
              f"({'free running' if args.free_running else 'in sync'}), "
              f"{args.duration:.0f} s per rate, a capture every {args.capture_period} s",
              flush=True)
        for rate in args.rates:
            result = measure(rate, args.duration, args.capture_period, env, args.cell,
                             fusion_args, args.free_running)
            result["reference_cpu"] = reference_cpu(rate, args.duration, env, args.cell,
                                                    args.free_running)
            print(report(result), flush=True)


if __name__ == "__main__":
    main()
