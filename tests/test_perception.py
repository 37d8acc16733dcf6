"""Fusion pipeline on synthetic scenes with known clay, the synchroniser and calibration."""
import copy

import numpy as np
import pytest

from sculpt_core.cell_config import (CellConfig, load_cell, load_cell_dict, load_extrinsics,
                                        save_extrinsics)
from sculpt_msgs_py.point_cloud2 import decode_points
from sculpt_core.transforms import make_transform
from sculpt_perception_tools.bench import render_messages
from sculpt_perception_tools.calibration import refine
from sculpt_perception.colour import ColourRule, rgb_to_hsv, rgb_to_lab
from sculpt_perception.fusion import (FusionConfig, FusionError, crop_camera, fuse,
                                      grid_density_inliers, knn_inliers)
from sculpt_perception.sync import CloudSynchronizer
from sculpt_perception.virtual_camera import Box, cameras_from_cell, stage_box


@pytest.fixture(scope="module")
def cell():
    return load_cell()


@pytest.fixture(scope="module")
def scene(cell):
    """Four rendered camera clouds (green block, grey stage, wooden floor, dark fingers)."""
    return [decode_points(m) for m in render_messages(cell)]


def _fuse(cell, scene, cams=None, **fusion_overrides):
    raw = copy.deepcopy(load_cell_dict())
    for key, value in fusion_overrides.items():
        raw["fusion"][key] = {**raw["fusion"].get(key, {}), **value}
    cfg = FusionConfig.from_cell(CellConfig.from_dict(raw))
    parts = [crop_camera(xyz, rgb, cam, cfg.crop, i)
             for i, ((xyz, rgb), cam) in enumerate(zip(scene, cfg.cameras))
             if cams is None or cam.name in cams]
    return fuse(parts, cfg, np.random.default_rng(0)), cfg


def test_fused_cloud_is_exactly_n_clay_points_with_a_base(cell, scene):
    fused, cfg = _fuse(cell, scene)
    assert fused.xyz.shape == (2048, 3) and fused.xyz.dtype == np.float32
    assert len(np.unique(fused.xyz, axis=0)) == 2048          # FPS: no duplicates
    centre = np.array([*cell.stage.centre, cell.stage.top_z])
    half = np.array(cell.clay.size) / 2
    rel = fused.xyz - centre
    # Everything within the block (+ depth noise), nothing from floor, stage sides or fingers.
    tol = 0.004
    assert (np.abs(rel[fused.visible, :2]) <= half[:2] + tol).all()
    assert (rel[:, 2] >= -1e-6).all() and (rel[:, 2] <= 2 * half[2] + tol).all()
    # The synthesised base lies at stage height, under the clay only, and covers it.
    base = fused.xyz[~fused.visible]
    assert len(base) > 100
    np.testing.assert_allclose(base[:, 2], cell.stage.top_z, atol=1e-6)
    assert (np.abs(base[:, :2] - centre[:2]) <= half[:2] + 0.006).all()
    assert np.abs(base[:, :2] - centre[:2]).max(axis=0).min() > half[0] - 0.008
    # The top of the block is seen.
    assert (fused.xyz[fused.visible][:, 2] > centre[2] + 2 * half[2] - 0.004).sum() > 300


def test_uniform_downsampling_without_replacement_is_seeded(cell, scene):
    a, _ = _fuse(cell, scene, downsample={"method": "uniform", "seed": 3})
    b, _ = _fuse(cell, scene, downsample={"method": "uniform", "seed": 3})
    np.testing.assert_array_equal(a.xyz, b.xyz)
    assert len(np.unique(a.xyz, axis=0)) == 2048


def test_fewer_points_than_n_upsample_with_warning_or_refuse(cell, scene, caplog):
    fused, _ = _fuse(cell, scene, downsample={"points": 200000})
    assert fused.upsampled and len(fused.xyz) == 200000
    assert "repeating points" in caplog.text
    with pytest.raises(FusionError, match="only .* clay points"):
        _fuse(cell, scene, downsample={"points": 200000, "when_too_few": "refuse"})


def test_no_clay_after_the_colour_step_is_a_clear_error(cell, scene):
    with pytest.raises(FusionError, match="clay-coloured points"):
        _fuse(cell, scene, colour={"space": "lab", "ranges": {"a": [40.0, None]}})


def test_missing_camera_still_fuses_from_the_others(cell, scene):
    fused, _ = _fuse(cell, scene, cams={"cam1", "cam3"})
    assert fused.xyz.shape == (2048, 3)
    with pytest.raises(FusionError, match="no camera clouds"):
        _fuse(cell, scene, cams=set())


def test_cloud_without_colour_is_rejected(cell):
    cfg = FusionConfig.from_cell(cell)
    with pytest.raises(FusionError, match="no rgb"):
        crop_camera(np.zeros((4, 3), np.float32), None, cfg.cameras[0], cfg.crop)


def test_hsv_rule_finds_the_same_clay(cell, scene):
    lab, _ = _fuse(cell, scene)
    hsv, _ = _fuse(cell, scene, colour={"space": "hsv",
                                        "ranges": {"h": [80.0, 160.0], "s": [0.25, 1.0]}})
    assert abs(int(lab.clay_points) - int(hsv.clay_points)) < 0.05 * lab.clay_points


def test_colour_conversions_on_known_colours():
    rgb = np.array([[255, 255, 255], [0, 0, 0], [0, 255, 0], [255, 0, 0]], np.uint8)
    lab = rgb_to_lab(rgb)
    np.testing.assert_allclose(lab[0], [100, 0, 0], atol=0.05)
    np.testing.assert_allclose(lab[1], [0, 0, 0], atol=0.05)
    np.testing.assert_allclose(lab[2], [87.73, -86.18, 83.18], atol=0.05)
    hsv = rgb_to_hsv(rgb)
    np.testing.assert_allclose(hsv[2], [120, 1, 1]) and np.testing.assert_allclose(hsv[3],
                                                                                   [0, 1, 1])
    assert ColourRule().mask(rgb).tolist() == [False, False, True, False]
    with pytest.raises(ValueError, match="channel"):
        ColourRule(space="hsv", ranges={"a": [0, 1]})


@pytest.mark.parametrize("inliers", [
    lambda x: grid_density_inliers(x, 0.004, 8, 0.1),
    lambda x: knn_inliers(x, 20, 2.0)])
def test_outlier_removal_drops_flying_pixels(inliers):
    rng = np.random.default_rng(0)
    surface = rng.uniform(0, 0.05, (20000, 3)) * [1, 1, 0.02]
    flying = rng.uniform(-0.1, 0.15, (50, 3))
    mask = inliers(np.concatenate([surface, flying]).astype(np.float32))
    assert mask[:20000].mean() > 0.95 and mask[20000:].mean() < 0.1


def test_synchroniser_groups_within_slop_and_handles_dead_cameras():
    sync = CloudSynchronizer(["a", "b"], slop_ns=50, max_age_ns=1000)
    assert sync.group(now_ns=0) is None
    sync.add("a", 100, "a1", received_ns=100)
    assert sync.group(now_ns=100) is None
    sync.add("b", 300, "b1", received_ns=300)
    assert sync.group(now_ns=300) is None                # 200 ns apart > slop
    sync.add("a", 320, "a2", received_ns=320)
    g = sync.group(now_ns=320)
    assert g.members == {"a": "a2", "b": "b1"} and g.newest_stamp_ns == 320
    assert sync.group(now_ns=320, not_before_ns=310) is None
    # b goes silent: after max_age it is dead and a fuses alone when allowed.
    sync.add("a", 1200, "a3", received_ns=1200)
    assert sync.group(now_ns=1200, allow_missing=True) is None     # b not dead yet
    g = sync.group(now_ns=1400, allow_missing=True)
    assert g.members == {"a": "a3"} and g.missing == ["b"] and sync.dead(1400) == ["b"]
    assert sync.group(now_ns=1400, allow_missing=False) is None


def test_icp_refines_a_perturbed_camera(cell, tmp_path):
    cfg = FusionConfig.from_cell(cell)
    # A scene with faces in many directions (boxes at several yaws), so ICP is well posed.
    cams = cameras_from_cell(cell)
    colour = np.array([200, 50, 50], np.float32)
    boxes = [stage_box(cell)] + [
        Box(np.array([0.6 + dx, dy, 0.13]), np.array([0.02, 0.012, 0.03]), yaw, colour)
        for dx, dy, yaw in [(-0.03, -0.02, 0.3), (0.03, 0.02, 1.1), (0.0, 0.035, -0.6)]]
    src = cams[1].render(boxes, rng=np.random.default_rng(1))[0]
    dst = cams[0].render(boxes, rng=np.random.default_rng(2))[0]
    true_t = cfg.cameras[1].base_from_camera
    # A calibration error: 4 mm and 1.1 degrees about the stage centre.
    centre = np.asarray(cfg.crop.sphere_centre)
    about_stage = make_transform(centre, [0, 0, 0, 1]) @ make_transform(
        [0.004, -0.003, 0.002], [0.0, 0.0, np.sin(0.01), np.cos(0.01)]) @ \
        make_transform(-centre, [0, 0, 0, 1])
    wrong = about_stage @ true_t
    refined, fitness, rmse = refine(src, dst, wrong, cfg.cameras[0].base_from_camera,
                                    cfg.crop.sphere_centre, cfg.crop.sphere_radius)
    probe = np.linalg.inv(true_t)[:3, :3] @ (centre[:, None] + np.random.default_rng(0).uniform(
        -0.04, 0.04, (3, 100))) + np.linalg.inv(true_t)[:3, 3:]      # points near the clay

    def error(t):
        return np.linalg.norm((t - true_t)[:3, :3] @ probe + (t - true_t)[:3, 3:], axis=0).mean()
    assert fitness > 0.5 and rmse < 0.004
    assert error(refined) < error(wrong) / 3, (error(wrong), error(refined))
    path = tmp_path / "extrinsics.yaml"
    save_extrinsics(path, {"cam2": refined})
    np.testing.assert_allclose(load_extrinsics(path)["cam2"], refined, atol=1e-5)


def test_virtual_camera_depth_is_a_full_ray_cast_and_z_buffer(cell):
    """The camera casts only the pixels around a box and z-buffers without sorting; noise-free,
    its depth equals every ray cast against the floor and the boxes plus the nearest of the
    splatted clay samples over each pixel (an oracle written out here)."""
    import dataclasses

    from sculpt_perception.virtual_camera import VirtualCamera, box_surface_samples
    model = dataclasses.replace(cell.camera_model, noise_at_1m=0.0)
    c = cell.cameras[0]
    cam = VirtualCamera(c.name, c.frame_id, c.base_from_camera, model)
    clay_centre = np.array([*cell.stage.centre, cell.stage.top_z + 0.025])
    pts, normals = box_surface_samples(clay_centre, [0.08, 0.08, 0.05], spacing=0.002)
    boxes = [stage_box(cell), Box(clay_centre + [0.05, 0.0, 0.03], np.array([0.01, 0.02, 0.06]),
                                  0.4, np.array([50, 50, 50], np.float32))]
    xyz, _ = cam.render(boxes, pts, normals, np.array([0, 200, 0], np.float32),
                        np.random.default_rng(0))

    depth = np.where(cam.rays_base[:, 2] < 0, -cam.origin[2] / cam.rays_base[:, 2], np.inf)
    for box in boxes:                                   # slab test on every ray
        rot = np.array([[np.cos(box.yaw), -np.sin(box.yaw), 0],
                        [np.sin(box.yaw), np.cos(box.yaw), 0], [0, 0, 1]])
        o, d = (cam.origin - box.centre) @ rot, cam.rays_base @ rot
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (-box.half - o) / d, (box.half - o) / d
        near = np.nanmax(np.minimum(t1, t2), axis=1)
        far = np.nanmin(np.maximum(t1, t2), axis=1)
        hit = (near <= far) & (near > 0)
        depth[hit] = np.minimum(depth[hit], near[hit])
    p = pts @ cam.camera_from_base[:3, :3].T + cam.camera_from_base[:3, 3]
    u = np.round(p[:, 0] / p[:, 2] * model.fx + model.cx).astype(int)
    v = np.round(p[:, 1] / p[:, 2] * model.fy + model.cy).astype(int)
    for du in (-1, 0, 1):                               # 3x3 splat, nearest wins
        for dv in (-1, 0, 1):
            uu, vv = u + du, v + dv
            ok = (uu >= 0) & (uu < model.width) & (vv >= 0) & (vv < model.height)
            order = np.argsort(-p[ok, 2])               # farthest first, nearest written last
            pix = (vv[ok] * model.width + uu[ok])[order]
            for i, z in zip(pix, p[ok, 2][order]):
                depth[i] = min(depth[i], z)
    seen = np.isfinite(xyz[:, 2])
    assert seen.sum() > 0.9 * len(seen)
    assert np.abs(xyz[seen, 2] - depth[seen]).max() < 1e-5
    clay_pixels = np.isclose(xyz[:, 2], depth) & (depth < 0.9 * np.nanmax(xyz[:, 2]))
    assert clay_pixels.sum() > 1000
