"""Benchmark: decode a 640x480 realsense-layout PointCloud2 (307,200 points with rgb)."""
from __future__ import annotations

import argparse
import time

import numpy as np

from sculpt_msgs_py.point_cloud2 import arrays_to_cloud, cloud_to_arrays


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=50)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    n = 640 * 480
    xyz = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
    xyz[rng.random(n) < 0.1] = np.nan      # holes, as a depth camera has
    rgb = rng.integers(0, 256, (n, 3), dtype=np.uint8)
    msg = arrays_to_cloud(xyz, "camera_depth_optical_frame", 0, rgb=rgb, organized_width=640)
    times = []
    for _ in range(args.runs):
        t0 = time.perf_counter()
        cloud_to_arrays(msg)
        times.append(time.perf_counter() - t0)
    t_enc = []
    for _ in range(max(5, args.runs // 5)):
        t0 = time.perf_counter()
        arrays_to_cloud(xyz, "camera_depth_optical_frame", 0, rgb=rgb)
        t_enc.append(time.perf_counter() - t0)
    ms = np.array(times) * 1e3
    print(f"decode 307200-point xyz+rgb PointCloud2: p50 {np.median(ms):.2f} ms, "
          f"p90 {np.percentile(ms, 90):.2f} ms over {args.runs} runs")
    print(f"encode 307200-point xyz+rgb PointCloud2: p50 {np.median(t_enc) * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
