"""Camera calibration from a known target, in the simulated cell: the target's model, the
averaging of captured frames, `sculpt-calibrate target` recovering perturbed extrinsics of every
camera (and the fused clay cloud with them), and `sculpt-calibrate capture` over real ROS."""
import contextlib
import io
import math
import re
import subprocess
import time

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from helpers.ros_harness import node_command
from sculpt_core.cell_config import CellConfigError, load_cell, load_extrinsics, save_extrinsics
from sculpt_core.paths import config_path
from sculpt_core.transforms import make_transform
from sculpt_perception_tools.calibration import main as calibrate
from sculpt_perception_tools.calibration_capture import CaptureError, CloudAverager
from sculpt_core.schema import ConfigError
from sculpt_perception_tools.calibration_target import (TargetConfigError, TargetModel,
                                                        load_target, locate_camera, pose_change,
                                                        target_from_dict)
from sculpt_perception.fusion import FusionConfig, crop_camera, fuse
from sculpt_perception.virtual_camera import box_surface_samples, cameras_from_cell, stage_box
from sculpt_core.metrics import chamfer

MAX_SHIFT, MAX_TURN = 0.03, math.radians(5.0)          # how far off the starting guess is
TOLERANCE_M, TOLERANCE_RAD = 0.002, math.radians(0.3)  # what recovered means


@pytest.fixture(scope="module")
def cell():
    return load_cell()


@pytest.fixture(scope="module")
def target():
    return load_target("calibration_target.yaml")


@pytest.fixture(scope="module")
def target_clouds(cell, target):
    """What each virtual D415 sees of the target on the stage from its TRUE pose: (xyz, rgb)
    per camera, 640x480 in the optical frame, NaN without depth."""
    rng = np.random.default_rng(12)
    scene = [stage_box(cell), *target.render_boxes()]
    return {cam.name: cam.render(scene, rng=rng) for cam in cameras_from_cell(cell)}


def perturbed(t: np.ndarray, rng) -> np.ndarray:
    """t moved by MAX_SHIFT and turned by MAX_TURN about its optical centre, random directions
    (a camera knocked on its mount)."""
    axis, shift = (v / np.linalg.norm(v) for v in rng.normal(size=(2, 3)))
    delta = np.eye(4)
    delta[:3, :3] = Rotation.from_rotvec(axis * MAX_TURN).as_matrix()
    delta[:3, 3] = shift * MAX_SHIFT
    return t @ delta


@pytest.fixture(scope="module")
def recovery(cell, target_clouds, tmp_path_factory):
    """`sculpt-calibrate target` on saved clouds, started from perturbed extrinsics."""
    directory = tmp_path_factory.mktemp("capture")
    for name, (xyz, _) in target_clouds.items():
        np.save(directory / f"{name}.npy", xyz)
    rng = np.random.default_rng(2024)
    guess = {c.name: perturbed(c.base_from_camera, rng) for c in cell.cameras}
    save_extrinsics(directory / "guess.yaml", guess)
    output = directory / "extrinsics.yaml"
    printed = io.StringIO()
    started = time.monotonic()
    with contextlib.redirect_stdout(printed):
        calibrate(["target", str(directory), "--target", "calibration_target.yaml",
                   "--extrinsics", str(directory / "guess.yaml"), "--output", str(output)])
    return {"guess": guess, "found": load_extrinsics(output), "printed": printed.getvalue(),
            "seconds": time.monotonic() - started}


# --- the target --------------------------------------------------------------------------------
def test_target_config_names_what_is_wrong():
    raw = yaml.safe_load(config_path("calibration_target.yaml").read_text())
    floating = {**raw, "boxes": [*raw["boxes"][:2], {**raw["boxes"][2],
                                                     "bottom_centre": [0.03, 0.02, 0.055]}]}
    # Its own error type, from the validator every config of the cell uses (sculpt_core.schema).
    with pytest.raises(TargetConfigError, match=r"boxes\[2\] must rest wholly on the top face"):
        target_from_dict(floating)
    with pytest.raises(TargetConfigError, match=r"registration\.voxels: unknown key"):
        target_from_dict({**raw, "registration": {"voxels": 0.004}})
    with pytest.raises(TargetConfigError, match=r"boxes\[0\]\.size: must be > 0"):
        target_from_dict({**raw, "boxes": [{**raw["boxes"][0], "size": [0.09, 0.0, 0.03]}]})
    with pytest.raises(TargetConfigError, match=r"boxes\[1\]\.size: expected a list of 3"):
        target_from_dict({**raw, "boxes": [raw["boxes"][0], {**raw["boxes"][1], "size": [1]}]})
    with pytest.raises(TargetConfigError, match=r"pose: missing"):
        target_from_dict({k: v for k, v in raw.items() if k != "pose"})
    assert issubclass(TargetConfigError, ConfigError) and \
        not issubclass(TargetConfigError, CellConfigError)


def test_target_model_is_the_visible_surface_of_the_stacked_boxes(target):
    spacing = 0.0005
    pts, normals = target.surface_samples(spacing)
    local = (pts - target.position) @ target.base_from_target[:3, :3]
    boxes = target.boxes
    # Nothing on the stage, nothing inside a box (contact faces are hidden from every camera).
    assert local[:, 2].min() > 0
    for b in boxes:
        c, s = math.cos(b.yaw), math.sin(b.yaw)
        d = local[:, :2] - b.bottom_centre[:2]
        u, v = d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c
        inside = (np.abs(u) < b.size[0] / 2 - 1e-4) & (np.abs(v) < b.size[1] / 2 - 1e-4) & \
            (local[:, 2] > b.bottom_centre[2] + 1e-4) & (local[:, 2] < b.top_z - 1e-4)
        assert not inside.any()
    # Area: every face, less each box's bottom and the top area that the box above covers.
    faces = sum(2 * (x * y + x * z + y * z) for x, y, z in (b.size for b in boxes))
    hidden = sum(b.size[0] * b.size[1] for b in boxes) + \
        sum(b.size[0] * b.size[1] for b in boxes[1:])
    assert len(pts) * spacing ** 2 == pytest.approx(faces - hidden, rel=0.01)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)


# --- averaging captured frames --------------------------------------------------------------
def test_averager_takes_the_per_pixel_mean_of_the_frames_with_depth():
    frames = np.array([[[1, 2, 3], [4, 4, 4], [1, 1, 1], [9, 9, 9]],
                       [[3, 2, 1], [0, 0, 0], [np.nan, np.nan, np.nan], [np.nan, 1, 1]],
                       [[2, 2, 2], [6, 6, 6], [0, 0, 0], [np.nan, np.nan, np.nan]]], np.float32)
    avg = CloudAverager()
    for i, f in enumerate(frames):
        avg.add(f, height=2, width=2, stamp_ns=i)
    mean = avg.result()
    np.testing.assert_allclose(mean[0], [2, 2, 2])
    np.testing.assert_allclose(mean[1], [5, 5, 5])        # (0, 0, 0) is no depth
    assert np.isnan(mean[2]).all() and np.isnan(mean[3]).all()   # depth in 1 of 3 frames
    assert avg.frames == 3 and avg.stamps_ns == [0, 1, 2]
    with pytest.raises(CaptureError, match="cloud size changed from 2x2 to 1x4"):
        avg.add(frames[0], height=4, width=1)
    with pytest.raises(CaptureError, match="between organised and unorganised"):
        avg.add(frames[0], height=1, width=4)
    unordered = CloudAverager()
    unordered.add(frames[0], height=1, width=4)
    unordered.add(frames[2], height=1, width=4)
    assert len(unordered.result()) == 4 + 2              # the valid points of both


# --- sculpt-calibrate target ---------------------------------------------------------------------
def test_target_recovers_every_camera_from_perturbed_extrinsics(cell, recovery):
    rows, errors = [], {}
    for cam in cell.cameras:
        metres, radians = pose_change(cam.base_from_camera, recovery["found"][cam.name])
        start_m, start_rad = pose_change(cam.base_from_camera, recovery["guess"][cam.name])
        assert start_m == pytest.approx(MAX_SHIFT, abs=1e-9)    # the camera centre moved
        assert start_rad == pytest.approx(MAX_TURN, abs=1e-9)
        errors[cam.name] = (metres, radians)
        rows.append(f"{cam.name}: {metres * 1000:.2f} mm, {math.degrees(radians):.3f} deg")
    report = "; ".join(rows) + f"\n{recovery['printed']}target took {recovery['seconds']:.1f} s"
    print(report)
    for name, (metres, radians) in errors.items():
        assert metres < TOLERANCE_M and radians < TOLERANCE_RAD, report
    # What the lab reads, per camera: fitness, RMSE, and the change from the guess.
    for cam in cell.cameras:
        line = re.search(rf"{cam.name}: fitness ([\d.]+), inlier RMSE ([\d.]+) mm .*change "
                         r"from previous: ([\d.]+) mm, ([\d.]+) deg", recovery["printed"])
        assert line, recovery["printed"]
        fitness, rmse_mm, change_mm, change_deg = map(float, line.groups())
        assert fitness > 0.95 and 0.1 < rmse_mm < 0.6       # the noise across the faces: ~0.3 mm
        metres, radians = pose_change(recovery["guess"][cam.name], recovery["found"][cam.name])
        assert change_mm == pytest.approx(metres * 1000, abs=0.051)
        assert change_deg == pytest.approx(math.degrees(radians), abs=0.0051)


def test_fused_clay_with_the_recovered_extrinsics_is_as_good_as_with_the_true_ones(cell,
                                                                                  recovery):
    size = np.asarray(cell.clay.size)
    (cx, cy), top = cell.stage.centre, cell.stage.top_z
    pts, normals = box_surface_samples([cx, cy, top + size[2] / 2], size)
    # Truth: the five faces the cameras can see and the bottom the pipeline synthesises.
    gx = np.arange(cx - size[0] / 2 + 0.0005, cx + size[0] / 2, 0.001)
    gy = np.arange(cy - size[1] / 2 + 0.0005, cy + size[1] / 2, 0.001)
    bottom = np.stack(np.meshgrid(gx, gy), -1).reshape(-1, 2)
    truth = np.concatenate([pts, np.column_stack([bottom, np.full(len(bottom), top)])])
    rng = np.random.default_rng(5)
    colour = np.array(cell.clay.colour, np.float32)
    seen = [cam.render([stage_box(cell)], pts, normals, colour, rng)
            for cam in cameras_from_cell(cell)]

    def chamfer_with(extrinsics):
        cfg = FusionConfig.from_cell(cell.with_extrinsics(extrinsics))
        parts = [crop_camera(xyz, rgb, cam, cfg.crop) for (xyz, rgb), cam in
                 zip(seen, cfg.cameras)]
        return chamfer(fuse(parts, cfg, np.random.default_rng(0)).xyz, truth)

    true_cd = chamfer_with({c.name: c.base_from_camera for c in cell.cameras})
    found_cd = chamfer_with(recovery["found"])
    guess_cd = chamfer_with(recovery["guess"])
    print(f"Chamfer to the true block: true extrinsics {true_cd * 1000:.2f} mm, recovered "
          f"{found_cd * 1000:.2f} mm, perturbed start {guess_cd * 1000:.2f} mm")
    assert guess_cd > true_cd + 0.005          # the perturbation matters to the clay cloud ...
    assert abs(found_cd - true_cd) < 0.0005    # ... and is undone


def test_a_close_guess_is_refined_when_global_registration_finds_nothing(cell, target_clouds):
    """Re-calibrating from a good previous calibration: the guess itself is the start."""
    raw = yaml.safe_load(config_path("calibration_target.yaml").read_text())
    no_global = target_from_dict({**raw, "registration": {**raw["registration"],
                                                          "ransac_iterations": 1}})
    st = cell.stage
    model = TargetModel(no_global, (st.centre_xy - st.half_size, st.centre_xy + st.half_size))
    cam = cell.cameras[2]
    close = cam.base_from_camera @ make_transform([0.004, -0.003, 0.002],
                                                  Rotation.from_euler("xyz", [0.3, -0.4, 0.5],
                                                                      degrees=True).as_quat())
    fit = locate_camera(target_clouds[cam.name][0], close, model, cam.name)
    metres, radians = pose_change(cam.base_from_camera, fit.base_from_camera)
    assert fit.start == "guess"
    assert metres < TOLERANCE_M and radians < TOLERANCE_RAD, (metres, math.degrees(radians))


def test_target_refuses_a_camera_that_does_not_see_the_target(cell, tmp_path, capsys):
    cam = cameras_from_cell(cell)[0]
    np.save(tmp_path / f"{cam.name}.npy",
            cam.render([stage_box(cell)], rng=np.random.default_rng(0))[0])
    cell_file = tmp_path / "cell.yaml"
    raw = yaml.safe_load(config_path("cell.yaml").read_text())
    cell_file.write_text(yaml.safe_dump({**raw, "cameras": raw["cameras"][:1]}))
    with pytest.raises(SystemExit) as exit_:
        calibrate(["target", str(tmp_path), "--cell", str(cell_file)])
    assert exit_.value.code == 1
    err = capsys.readouterr().err
    assert f"{cam.name}: poor fit of the target" in err, err
    assert not (tmp_path / "extrinsics.yaml").exists()
    # And a capture directory without a camera's cloud is named, not guessed around.
    (tmp_path / f"{cam.name}.npy").unlink()
    with pytest.raises(SystemExit):
        calibrate(["target", str(tmp_path), "--cell", str(cell_file)])
    assert f"no cloud for {cam.name}" in capsys.readouterr().err


# --- sculpt-calibrate capture over ROS -------------------------------------------------------
FRAMES_PER_CAMERA = 3          # distinct frames the publisher cycles through


@pytest.fixture(scope="module")
def camera_frames(cell, target_clouds):
    """Per camera, distinct noisy frames of the target scene with random pixels dropped."""
    rng = np.random.default_rng(3)
    frames = {}
    for cam in cell.cameras:
        xyz, rgb = target_clouds[cam.name]
        out = []
        for _ in range(FRAMES_PER_CAMERA):
            f = xyz * (1 + 0.002 * rng.normal(size=(len(xyz), 1))).astype(np.float32)
            f[rng.random(len(f)) < 0.3] = np.nan
            out.append(f)
        frames[cam.name] = (out, rgb)
    return frames


class CameraPublisher:
    """Publishes every camera's frames in the realsense-ros layout at a rate, from the test
    process, and remembers which frame went out with which stamp."""

    def __init__(self, ros_client, cell, camera_frames, rate_hz=5.0, frame_ids=None,
                 silent=()):
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import PointCloud2

        from sculpt_msgs_py.point_cloud2 import realsense_cloud
        self.sent = {c.name: {} for c in cell.cameras}      # stamp_ns -> frame index
        self.streams = []
        for i, cam in enumerate(cell.cameras):
            if cam.name in silent:
                continue
            frames, rgb = camera_frames[cam.name]
            frame_id = (frame_ids or {}).get(cam.name, cam.frame_id)
            invalid = "zero" if i % 2 == 0 else "nan"       # both ways an invalid pixel comes
            msgs = [realsense_cloud(f, rgb, frame_id, 0, width=cell.camera_model.width,
                                    invalid=invalid) for f in frames]
            pub = ros_client.node.create_publisher(PointCloud2, cam.topic,
                                                   qos_profile_sensor_data)
            self.streams.append((cam.name, pub, msgs))
        self.count = 0
        self.node = ros_client.node
        self.timer = ros_client.node.create_timer(1.0 / rate_hz, self.tick)

    def tick(self):
        stamp = self.node.get_clock().now()
        for name, pub, msgs in self.streams:
            k = self.count % len(msgs)
            msg = msgs[k]
            msg.header.stamp = stamp.to_msg()
            self.sent[name][stamp.nanoseconds] = k
            pub.publish(msg)
        self.count += 1


def run_capture(launch, out, *args, timeout=90):
    proc = launch(node_command("sculpt-calibrate", "capture", "--out", str(out), *args),
                  name="capture")
    try:
        code = proc.proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError(f"capture did not end: {proc.output()}") from None
    return code, proc.output()


def test_capture_saves_the_per_pixel_average_of_each_camera(cell, camera_frames, ros_client,
                                                            launch, tmp_path):
    publisher = CameraPublisher(ros_client, cell, camera_frames)
    out = tmp_path / "capture"
    code, output = run_capture(launch, out, "--frames", "4", "--timeout", "60")
    assert code == 0, output
    summary = yaml.safe_load((out / "capture.yaml").read_text())
    for cam in cell.cameras:
        info = summary["cameras"][cam.name]
        assert info["frame_id"] == cam.frame_id and info["topic"] == cam.topic
        assert info["frames"] == 4 and info["organised"]
        assert (info["width"], info["height"]) == (cell.camera_model.width,
                                                   cell.camera_model.height)
        # The expected average of exactly the frames it used (named by their stamps).
        frames = np.stack([camera_frames[cam.name][0][publisher.sent[cam.name][s]]
                           for s in info["stamps_ns"]])
        valid = np.isfinite(frames).all(axis=2)
        count = valid.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            want = np.where(valid[..., None], frames, 0).astype(np.float64).sum(axis=0) \
                / count[:, None]
        want[count < 2] = np.nan           # depth in fewer than half of the 4 frames
        got = np.load(out / f"{cam.name}.npy")
        assert got.dtype == np.float32 and got.shape == want.shape
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
        np.testing.assert_allclose(got, want, atol=1e-6)
        assert info["valid_points"] == int(np.isfinite(got).all(axis=1).sum())
        assert len(set(publisher.sent[cam.name][s] for s in info["stamps_ns"])) > 1


def test_capture_refuses_a_silent_camera_and_a_cloud_in_another_frame(cell, camera_frames,
                                                                     ros_client, launch,
                                                                     tmp_path):
    wrong, silent = cell.cameras[1], cell.cameras[3]
    CameraPublisher(ros_client, cell, camera_frames,
                    frame_ids={wrong.name: wrong.name + "_color_optical_frame"},
                    silent=[silent.name])
    out = tmp_path / "capture"
    code, output = run_capture(launch, out, "--frames", "2", "--timeout", "6")
    assert code == 1, output
    assert (f"{wrong.name}: clouds on {wrong.topic} are in frame "
            f"'{wrong.name}_color_optical_frame', the cell expects '{wrong.frame_id}'") in output
    assert f"no cloud within 6.0 s from: {silent.name} on {silent.topic} (0 publishers)" \
        in output
    assert not out.exists()
