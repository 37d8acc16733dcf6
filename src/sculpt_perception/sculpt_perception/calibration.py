"""Camera extrinsics: refinement of one camera against another with open3d ICP.

    sculpt-calibrate refine --camera cam2 --reference cam1 --source cam2.npy --target cam1.npy \
        [--cell cell.yaml] [--output config/extrinsics.yaml]

``--source``/``--target`` are (N, 3) .npy clouds in each camera's optical frame (e.g. saved from
the cameras' topics); both are moved to the base frame with the current extrinsics, cropped to
the stage sphere, and ICP aligns the camera's cloud to the reference's. Prints fitness/RMSE.
The extrinsics file format is sculpt_msgs_py.cell_config's (save_extrinsics / load_extrinsics).
"""
from __future__ import annotations

import argparse

import numpy as np

from sculpt_msgs_py.cell_config import save_extrinsics
from sculpt_msgs_py.transforms import apply

from .fusion import load_fusion_config


def refine(source_cam: np.ndarray, target_cam: np.ndarray, source_T: np.ndarray,
           target_T: np.ndarray, centre, radius: float, max_distance: float = 0.01):
    """ICP of the source camera's cloud onto the target's, both cropped to the stage sphere.

    Returns (refined base <- source transform, fitness, inlier RMSE).
    """
    import open3d as o3d

    def cropped(points, t):
        p = apply(t, points[np.isfinite(points).all(axis=1)].astype(np.float64))
        return p[np.linalg.norm(p - np.asarray(centre), axis=1) < radius]

    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cropped(source_cam, source_T)))
    dst = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cropped(target_cam, target_T)))
    dst.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.01, max_nn=30))
    reg = o3d.pipelines.registration
    current = np.eye(4)
    # Coarse to fine, with a robust kernel: faces that only one camera sees must not pull the
    # fit towards the nearest other face.
    for distance in (max_distance, max_distance / 2, max_distance / 4):
        loss = reg.TukeyLoss(k=distance)
        result = reg.registration_icp(src, dst, distance, current,
                                      reg.TransformationEstimationPointToPlane(loss),
                                      reg.ICPConvergenceCriteria(max_iteration=50))
        current = np.asarray(result.transformation)
    return current @ source_T, result.fitness, result.inlier_rmse


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Refine camera extrinsics with ICP.")
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("refine")
    r.add_argument("--cell", default="cell.yaml")
    r.add_argument("--camera", required=True)
    r.add_argument("--reference", required=True)
    r.add_argument("--source", required=True, help=".npy (N, 3) cloud of --camera")
    r.add_argument("--target", required=True, help=".npy (N, 3) cloud of --reference")
    r.add_argument("--max-distance", type=float, default=0.01)
    r.add_argument("--output", help="write all cameras' extrinsics here (YAML)")
    args = parser.parse_args(argv)
    cfg = load_fusion_config(args.cell)
    cam, ref = cfg.camera(args.camera), cfg.camera(args.reference)
    refined, fitness, rmse = refine(np.load(args.source), np.load(args.target),
                                    cam.base_from_camera, ref.base_from_camera,
                                    cfg.crop.sphere_centre, cfg.crop.sphere_radius,
                                    args.max_distance)
    delta = np.linalg.inv(cam.base_from_camera) @ refined
    angle = np.degrees(np.arccos(np.clip((np.trace(delta[:3, :3]) - 1) / 2, -1, 1)))
    print(f"ICP {args.camera} -> {args.reference}: fitness {fitness:.3f}, "
          f"inlier RMSE {rmse * 1000:.2f} mm; correction {np.linalg.norm(delta[:3, 3]) * 1000:.1f}"
          f" mm, {angle:.2f} deg")
    if args.output:
        extr = {c.name: c.base_from_camera for c in cfg.cameras}
        extr[args.camera] = refined
        save_extrinsics(args.output, extr)
        print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
