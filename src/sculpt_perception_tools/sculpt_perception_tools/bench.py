"""Benchmark: four 640x480 realsense-layout PointCloud2 messages -> the 2048-point clay cloud.

Ours (decode of the four messages included) against, in the same run and on the same input, a
reference written with open3d after the published pipeline's steps: create cloud, transform,
combine, crop (z above the stage, sphere), statistical outliers (20, 2.0), CIELAB threshold,
outliers again, base grid inside the footprint polygon, 2048 random points with replacement.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from sculpt_core.cell_config import CellConfig, load_cell
from sculpt_msgs_py.point_cloud2 import cloud_to_arrays, decode_points, realsense_cloud

from sculpt_perception.colour import rgb_to_lab
from sculpt_perception.fusion import FusionConfig, crop_camera, fuse
from sculpt_perception.virtual_camera import box_surface_samples, cameras_from_cell, finger_boxes, stage_box


def render_messages(cell: CellConfig, seed: int = 0, invalid: str = "zero"):
    """Four organised 640x480 clouds of a green block on the stage, floor behind, fingers
    parked beside the clay (in view: they must be cropped or colour-rejected), laid out as
    realsense-ros publishes them (point_step 20, invalid depth as zeros)."""
    rng = np.random.default_rng(seed)
    stage = stage_box(cell)
    top = cell.stage.top_z
    size = np.array(cell.clay.size)
    cx, cy = cell.stage.centre
    pts, normals = box_surface_samples([cx, cy, top + size[2] / 2], size)
    fingers = finger_boxes(cell.gripper, [cx + 0.09, cy, top + 0.05, 0.0],
                           cell.gripper.max_opening)
    colour = np.array(cell.clay.colour, np.float32)
    msgs = []
    for i, cam in enumerate(cameras_from_cell(cell)):
        xyz, rgb = cam.render([stage, *fingers], pts, normals, colour, rng)
        msgs.append(realsense_cloud(xyz, rgb, cam.frame_id, 1_000_000 + i,
                                    width=cam.model.width, invalid=invalid))
    return msgs


def ours(msgs, cfg: FusionConfig, rng):
    parts = []
    for msg, cam in zip(msgs, cfg.cameras):
        xyz, rgb = decode_points(msg)
        parts.append(crop_camera(xyz, rgb, cam, cfg.crop, 0))
    return fuse(parts, cfg, rng).xyz


def open3d_reference(msgs, cfg: FusionConfig, rng):
    import open3d as o3d
    from matplotlib.path import Path
    combined = o3d.geometry.PointCloud()
    for msg, cam in zip(msgs, cfg.cameras):
        arrays = cloud_to_arrays(msg)
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(arrays.xyz.astype(np.float64)))
        pc.colors = o3d.utility.Vector3dVector(arrays.rgb.astype(np.float64) / 255.0)
        pc.transform(cam.base_from_camera)
        combined += pc
    pts = np.asarray(combined.points)
    keep = (pts[:, 2] > cfg.crop.z_above + cfg.crop.z_margin) & (
        np.linalg.norm(pts - np.asarray(cfg.crop.sphere_centre), axis=1) < cfg.crop.sphere_radius)
    combined = combined.select_by_index(np.flatnonzero(keep))
    combined, _ = combined.remove_statistical_outlier(nb_neighbors=20, std_ratio=2.0)
    lab = rgb_to_lab((np.asarray(combined.colors) * 255).astype(np.uint8))
    clay = combined.select_by_index(np.flatnonzero((lab[:, 1] < -5) & (lab[:, 2] > -5)))
    clay, _ = clay.remove_statistical_outlier(nb_neighbors=20, std_ratio=2.0)
    clay_pts = np.asarray(clay.points)
    # Base: grid at stage height inside the polygon of the lowest clay points, in the
    # (unordered) order they come in, as the reference does.
    low = clay_pts[clay_pts[:, 2] < clay_pts[:, 2].min() + 0.004][:, :2]
    lo, hi = clay_pts[:, :2].min(0), clay_pts[:, :2].max(0)
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], 0.003), np.arange(lo[1], hi[1], 0.003))
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    inside = Path(low).contains_points(grid)
    base = np.column_stack([grid[inside], np.full(inside.sum(), cfg.crop.z_above)])
    allpts = np.concatenate([clay_pts, base])
    return allpts[rng.choice(len(allpts), 2048, replace=True)]


def timed(fn, runs):
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    ms = np.array(times) * 1e3
    return float(np.median(ms)), float(np.percentile(ms, 90))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=30)
    parser.add_argument("--cell", default="cell.yaml")
    args = parser.parse_args(argv)
    cell = load_cell(args.cell)
    cfg = FusionConfig.from_cell(cell)
    msgs = render_messages(cell)
    print(f"input: {len(msgs)} PointCloud2 of {msgs[0].width}x{msgs[0].height} points "
          f"(point_step {msgs[0].point_step})")
    rng = np.random.default_rng(0)
    ours(msgs, cfg, rng), open3d_reference(msgs, cfg, rng)     # warm-up
    p50, p90 = timed(lambda: ours(msgs, cfg, rng), args.runs)
    r50, r90 = timed(lambda: open3d_reference(msgs, cfg, rng), args.runs)
    print(f"ours (decode + fusion):   p50 {p50:7.1f} ms   p90 {p90:7.1f} ms   ({args.runs} runs)")
    print(f"open3d reference:         p50 {r50:7.1f} ms   p90 {r90:7.1f} ms   ({args.runs} runs)")
    print(f"speed-up (reference p50 / ours p50): {r50 / p50:.1f}x")


if __name__ == "__main__":
    main()
