"""Camera extrinsics: clouds from the cameras, the cameras located from a known target, and
refinement of one camera against another (open3d). docs/calibration.md is the lab's guide.

    sculpt-calibrate capture --out DIR [--cell cell.yaml] [--frames 10] [--timeout 10]
    sculpt-calibrate target DIR [--target calibration_target.yaml] [--cell cell.yaml]
        [--extrinsics previous.yaml] [--output DIR/extrinsics.yaml]
    sculpt-calibrate refine --camera cam2 --reference cam1 --source cam2.npy --target cam1.npy \\
        [--cell cell.yaml] [--output config/extrinsics.yaml]

``capture`` saves one averaged cloud per camera from the topics (calibration_capture);
``target`` registers the target's model to each camera's cloud (calibration_target) and writes
base <- camera optical frame for every camera (it does not go on with ``refine`` across cameras:
measured in the simulated cell, that moved cameras from ~0.2 mm off to 0.7-7 mm off, since views
from opposite sides overlap in a few faces only); ``refine`` aligns one camera's cloud to
another's by ICP from the current extrinsics. Clouds are (N, 3) .npy in each camera's optical
frame. The extrinsics file format is sculpt_core.cell_config's (save_extrinsics /
load_extrinsics), what cloud_fusion loads with ``extrinsics_file:=``.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from sculpt_core.cell_config import CellConfigError, load_cell, save_extrinsics
from sculpt_core.transforms import apply

from sculpt_perception.fusion import load_fusion_config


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


def pose_change_text(before: np.ndarray, after: np.ndarray) -> str:
    from .calibration_target import pose_change
    metres, radians = pose_change(before, after)
    return f"{metres * 1000:.1f} mm, {math.degrees(radians):.2f} deg"


# --- sculpt-calibrate target ------------------------------------------------------------------
def load_capture(directory: Path, cell) -> dict:
    """{camera: (N, 3) cloud} of a capture directory, checked against the cell: every camera
    has its file, and capture.yaml (when there) names the cell's frames."""
    import yaml
    summary_path = directory / "capture.yaml"
    if summary_path.is_file():
        summary = yaml.safe_load(summary_path.read_text()) or {}
        for name, info in (summary.get("cameras") or {}).items():
            cam = next((c for c in cell.cameras if c.name == name), None)
            if cam is not None and info.get("frame_id") != cam.frame_id:
                raise CellConfigError(f"{summary_path}: {name} was captured in frame "
                                      f"'{info.get('frame_id')}', the cell has '{cam.frame_id}'")
    missing = [c.name for c in cell.cameras if not (directory / f"{c.name}.npy").is_file()]
    if missing:
        raise CellConfigError(f"{directory}: no cloud for {', '.join(missing)} "
                              "(sculpt-calibrate capture --out DIR writes <camera>.npy)")
    clouds = {c.name: np.load(directory / f"{c.name}.npy") for c in cell.cameras}
    for name, cloud in clouds.items():
        if cloud.ndim != 2 or cloud.shape[1] != 3:
            raise CellConfigError(f"{directory / (name + '.npy')}: expected (N, 3) points, "
                                  f"got shape {cloud.shape}")
    return clouds


def calibrate_from_target(clouds: dict, cell, target, log=print) -> dict:
    """{camera: CameraFit} for every camera of ``cell`` (its extrinsics are the guess).
    TargetNotFound naming every camera that failed."""
    from .calibration_target import TargetModel, TargetNotFound, locate_camera
    st = cell.stage
    if abs(target.position[2] - st.top_z) > 0.002:
        log(f"warning: the target's pose has z {target.position[2]:.3f} m, the stage top is at "
            f"{st.top_z:.3f} m: is the target's pose right?")
    stage_bounds = (st.centre_xy - st.half_size, st.centre_xy + st.half_size)
    model = TargetModel(target, stage_bounds)
    fits, errors = {}, []
    for cam in cell.cameras:
        try:
            fits[cam.name] = locate_camera(clouds[cam.name], cam.base_from_camera, model,
                                           cam.name)
        except TargetNotFound as exc:
            errors.append(str(exc))
    if errors:
        raise TargetNotFound("; ".join(errors))
    return fits


def run_target(args) -> int:
    from .calibration_target import load_target
    started = time.monotonic()
    cell = load_cell(args.cell, args.extrinsics or "")
    target = load_target(args.target)
    directory = Path(args.directory)
    clouds = load_capture(directory, cell)
    fits = calibrate_from_target(clouds, cell, target)
    previous = {c.name: c.base_from_camera for c in cell.cameras}
    found = {name: fit.base_from_camera for name, fit in fits.items()}
    print(f"target '{target.name}' located in {len(fits)} cameras:")
    for name, fit in fits.items():
        print(f"  {name}: fitness {fit.fitness:.3f}, inlier RMSE {fit.rmse * 1000:.2f} mm "
              f"({fit.target_points} points on the target, {fit.start} start); change from "
              f"previous: {pose_change_text(previous[name], found[name])}")
    output = Path(args.output) if args.output else directory / "extrinsics.yaml"
    save_extrinsics(output, found)
    print(f"wrote {output} in {time.monotonic() - started:.1f} s "
          f"(cloud_fusion: extrinsics_file:={output.resolve()})")
    return 0


# --- sculpt-calibrate refine ------------------------------------------------------------------
def run_refine(args) -> int:
    cfg = load_fusion_config(args.cell)
    cam, ref = cfg.camera(args.camera), cfg.camera(args.reference)
    refined, fitness, rmse = refine(np.load(args.source), np.load(args.target),
                                    cam.base_from_camera, ref.base_from_camera,
                                    cfg.crop.sphere_centre, cfg.crop.sphere_radius,
                                    args.max_distance)
    print(f"ICP {args.camera} -> {args.reference}: fitness {fitness:.3f}, "
          f"inlier RMSE {rmse * 1000:.2f} mm; correction "
          f"{pose_change_text(cam.base_from_camera, refined)}")
    if args.output:
        extr = {c.name: c.base_from_camera for c in cfg.cameras}
        extr[args.camera] = refined
        save_extrinsics(args.output, extr)
        print(f"wrote {args.output}")
    return 0


def run_capture(args, ros_args) -> int:
    from .calibration_capture import capture
    if args.frames < 1 or args.timeout <= 0:
        raise CellConfigError("--frames must be >= 1 and --timeout > 0")
    capture(load_cell(args.cell), Path(args.out), args.frames, args.timeout,
            ros_args=ros_args)
    print(f"wrote {args.out}/ (next: sculpt-calibrate target {args.out})")
    return 0


def main(argv=None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = None
    if "--ros-args" in argv:            # for capture's node (e.g. remappings)
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], ["sculpt-calibrate", *argv[i:]]
    parser = argparse.ArgumentParser(
        prog="sculpt-calibrate", description="Camera extrinsics in the robot base frame.")
    sub = parser.add_subparsers(dest="command", required=True)

    c = sub.add_parser("capture", help="save one averaged cloud per camera from the topics")
    c.add_argument("--out", required=True, help="directory for <camera>.npy and capture.yaml")
    c.add_argument("--cell", default="cell.yaml")
    c.add_argument("--frames", type=int, default=10, help="clouds averaged per camera")
    c.add_argument("--timeout", type=float, default=10.0, help="seconds for all the frames")

    t = sub.add_parser("target", help="locate every camera from the calibration target")
    t.add_argument("directory", help="a capture directory (<camera>.npy)")
    t.add_argument("--target", default="calibration_target.yaml")
    t.add_argument("--cell", default="cell.yaml")
    t.add_argument("--extrinsics", default="",
                   help="start from these extrinsics (default: the cell's)")
    t.add_argument("--output", help="extrinsics file to write (default: DIR/extrinsics.yaml)")

    r = sub.add_parser("refine", help="ICP of one camera's cloud onto another's")
    r.add_argument("--cell", default="cell.yaml")
    r.add_argument("--camera", required=True)
    r.add_argument("--reference", required=True)
    r.add_argument("--source", required=True, help=".npy (N, 3) cloud of --camera")
    r.add_argument("--target", required=True, help=".npy (N, 3) cloud of --reference")
    r.add_argument("--max-distance", type=float, default=0.01)
    r.add_argument("--output", help="write all cameras' extrinsics here (YAML)")
    args = parser.parse_args(argv)

    from .calibration_capture import CaptureError
    from .calibration_target import TargetNotFound
    try:
        if args.command == "capture":
            code = run_capture(args, ros_args)
        elif args.command == "target":
            code = run_target(args)
        else:
            code = run_refine(args)
    except (CellConfigError, CaptureError, TargetNotFound, KeyError, OSError,
            ValueError, AttributeError) as exc:     # unreadable or malformed inputs
        print(f"sculpt-calibrate {args.command}: error: {exc}", file=sys.stderr)
        code = 1
    if code:
        raise SystemExit(code)


if __name__ == "__main__":
    main()
