"""Locating a camera in the robot base frame from a calibration target of known geometry.

The target is a stack of boxes (config/calibration_target.yaml) placed at a known pose on the
stage, so its model in the base frame is known exactly. For one camera:

 1. its cloud goes to the base frame with the current guess of the extrinsics and is cropped
    to a sphere around the target, generous enough for a guess several centimetres and degrees
    off (a rotation about the optical centre moves the target by range x angle);
 2. a start: open3d's global registration (RANSAC on FPFH feature matches), refined by
    point-to-plane ICP against the model with the stage top around its foot;
 3. the target is segmented in its own frame (inside its bounding box, above its base: the
    stage top and sides touch the model's lower edges and would pull them) and ICP runs coarse
    to fine with a robust kernel on those points;
 4. if that fit is poor (fitness, RMSE), steps 2-3 again from the guess itself (enough for a
    guess a few millimetres off: re-calibration);
 5. the correction found, applied to the guess, is base <- camera optical frame.

No ROS here: sculpt-calibrate (calibration.py) wires files and topics to it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from sculpt_core import schema
from sculpt_core.paths import config_path
from sculpt_core.schema import RGB, Numbers, Vec3, setting  # noqa: F401 (annotations)
from sculpt_core.realsense import valid_depth
from sculpt_core.transforms import apply

from sculpt_perception.virtual_camera import Box

# Faces closer than this count as touching (an upper box's bottom on a lower box's top).
_CONTACT_TOLERANCE = 1e-6


class TargetConfigError(schema.ConfigError):
    """The calibration target file is malformed; the message names the file and the key."""


@dataclass(frozen=True)
class TargetBox:
    """One box of the target, in the target frame (z up from the stage top)."""

    size: Vec3 = setting(description="x, y, z extent", unit="m")
    bottom_centre: Vec3 = setting(description="centre of its bottom face", unit="m")
    yaw: float = setting(0.0, unit="rad", description="about z")

    def corners_xy(self) -> np.ndarray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        hx, hy = self.size[0] / 2, self.size[1] / 2
        local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
        return local @ np.array([[c, s], [-s, c]]) + np.asarray(self.bottom_centre[:2])

    def contains_xy(self, xy: np.ndarray, tolerance: float = 0.0) -> np.ndarray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        d = np.asarray(xy, float) - np.asarray(self.bottom_centre[:2])
        u, v = d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c
        return (np.abs(u) <= self.size[0] / 2 + tolerance) & \
            (np.abs(v) <= self.size[1] / 2 + tolerance)

    @property
    def top_z(self) -> float:
        return self.bottom_centre[2] + self.size[2]


@dataclass(frozen=True)
class RegistrationSettings:
    """How a camera's cloud is matched to the model (all lengths in metres)."""

    support_ring: float = 0.02          # stage top around the target, in the coarse model
    search_margin: float = 0.10         # crop: target radius + this (guess off by ~3 cm, 5 deg)
    voxel: float = 0.004                # global registration's resolution
    feature_neighbours: int = 3         # model features matched to each scene feature
    ransac_iterations: int = 200000
    ransac_confidence: float = 0.9995
    coarse_distances: Numbers = (0.015, 0.008)         # ICP from each start (coarse)
    fine_distances: Numbers = (0.005, 0.0025, 0.0015)  # ICP on the segmented target
    segment_margin: float = 0.006       # kept around the target's bounding box
    base_margin: float = 0.004          # points this close to the stage top are left out
    model_spacing: float = 0.001        # model surface samples
    fine_voxel: float = 0.0015          # the camera's target points, thinned for ICP
    min_fitness: float = 0.8            # of the segmented target points, within the last distance
    max_rmse: float = 0.0015            # inlier RMSE above this: a bad fit (D415 noise ~0.7 mm)
    seed: int = 0                       # open3d's RANSAC is random; seeded for repeatability

    def check(self, key: str) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            values = v if isinstance(v, tuple) else (v,)
            if f.name != "seed" and not all(x > 0 for x in values):
                raise TargetConfigError(f"{key}.{f.name}: must be > 0, got {v}")
        if not 0 < self.ransac_confidence < 1 or not 0 < self.min_fitness <= 1:
            raise TargetConfigError(f"{key}: ransac_confidence in (0, 1), min_fitness in (0, 1]")


@dataclass(frozen=True, eq=False)
class CalibrationTarget:
    name: str
    boxes: tuple                              # of TargetBox, the first one on the stage
    position: tuple                           # base frame: the target frame's origin (m)
    yaw: float                                # base frame: about z (rad)
    registration: RegistrationSettings = field(default_factory=RegistrationSettings)
    colour: tuple = (200, 200, 200)           # for rendering (any matte colour will do)
    source: str = "calibration target"

    @property
    def base_from_target(self) -> np.ndarray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        t = np.eye(4)
        t[:2, :2] = [[c, -s], [s, c]]
        t[:3, 3] = self.position
        return t

    @property
    def height(self) -> float:
        return max(b.top_z for b in self.boxes)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds in the target frame."""
        xy = np.concatenate([b.corners_xy() for b in self.boxes])
        return (np.array([*xy.min(axis=0), 0.0]), np.array([*xy.max(axis=0), self.height]))

    def centre_and_radius(self) -> tuple[np.ndarray, float]:
        """Centre of the bounding box in the base frame and the radius of its sphere."""
        lo, hi = self.bounds()
        centre = apply(self.base_from_target, ((lo + hi) / 2)[None])[0]
        return centre, float(np.linalg.norm(hi - lo) / 2)

    def render_boxes(self, colour=None) -> list[Box]:
        """The boxes in the base frame, for sculpt_perception.virtual_camera."""
        rgb = np.array(colour if colour is not None else self.colour, np.float32)
        out = []
        for b in self.boxes:
            centre = apply(self.base_from_target,
                           np.array([[*b.bottom_centre[:2], b.bottom_centre[2] + b.size[2] / 2]]))
            out.append(Box(centre=centre[0], half=np.asarray(b.size, float) / 2,
                           yaw=self.yaw + b.yaw, colour=rgb))
        return out

    def surface_samples(self, spacing: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Points and outward normals on the target's visible surface, in the base frame:
        every box face except where it touches another box or rests on the stage."""
        spacing = spacing or self.registration.model_spacing
        pts, normals = [], []
        for i, b in enumerate(self.boxes):
            p, n = _box_faces(np.asarray(b.size, float), spacing)
            rot = _yaw_matrix(b.yaw)
            p = p @ rot.T + np.array([*b.bottom_centre[:2], b.bottom_centre[2] + b.size[2] / 2])
            n = n @ rot.T
            keep = p[:, 2] > _CONTACT_TOLERANCE                  # not on the stage
            for j, other in enumerate(self.boxes):
                if j != i:
                    keep &= ~_inside_box(other, p, _CONTACT_TOLERANCE)
            pts.append(p[keep])
            normals.append(n[keep])
        t = self.base_from_target
        return apply(t, np.concatenate(pts)), np.concatenate(normals) @ t[:3, :3].T

    def support_samples(self, ring: float, spacing: float, stage_bounds=None):
        """Points (normals up) on the stage top around the target, out to ``ring`` beyond its
        footprint and within ``stage_bounds`` ((xy min, xy max) in the base frame) if given:
        the stage the target stands on is in every camera's view, and the concave edge at
        the target's foot is a feature the camera sees."""
        lo, hi = self.bounds()
        g = np.arange(-ring, 0, spacing)
        gx = np.concatenate([g + lo[0], np.arange(lo[0], hi[0], spacing), hi[0] - g])
        gy = np.concatenate([g + lo[1], np.arange(lo[1], hi[1], spacing), hi[1] - g])
        grid = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)
        grid = grid[~self.boxes[0].contains_xy(grid)]
        p = apply(self.base_from_target, np.column_stack([grid, np.zeros(len(grid))]))
        if stage_bounds is not None:
            smin, smax = (np.asarray(b, float) for b in stage_bounds)
            p = p[np.all((p[:, :2] >= smin) & (p[:, :2] <= smax), axis=1)]
        return p, np.broadcast_to(self.base_from_target[:3, 2], p.shape).copy()

    def check(self) -> None:
        key = self.source
        if not self.boxes:
            raise TargetConfigError(f"{key}: boxes: at least one box")
        for i, b in enumerate(self.boxes):
            if any(s <= 0 for s in b.size):
                raise TargetConfigError(f"{key}: boxes[{i}].size: must be > 0, got {list(b.size)}")
            if i == 0:
                if abs(b.bottom_centre[2]) > _CONTACT_TOLERANCE:
                    raise TargetConfigError(f"{key}: boxes[0] rests on the stage: its "
                                          f"bottom_centre z must be 0, got {b.bottom_centre[2]}")
                continue
            # A box the lab can build: resting, wholly, on the top of a box below it.
            below = [o for o in self.boxes[:i]
                     if abs(o.top_z - b.bottom_centre[2]) <= _CONTACT_TOLERANCE]
            if not any(o.contains_xy(b.corners_xy(), 1e-6).all() for o in below):
                raise TargetConfigError(f"{key}: boxes[{i}] must rest wholly on the top face of "
                                      "a box listed before it (check its bottom_centre and yaw)")


def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _inside_box(b: TargetBox, p: np.ndarray, tolerance: float) -> np.ndarray:
    """Points (target frame) inside the closed box, with a tolerance: faces in contact go."""
    z_ok = (p[:, 2] >= b.bottom_centre[2] - tolerance) & (p[:, 2] <= b.top_z + tolerance)
    return z_ok & b.contains_xy(p[:, :2], tolerance)


def _box_faces(size: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Grid samples and outward normals on the six faces of a box centred at the origin."""
    half = size / 2
    pts, normals = [], []
    for axis in range(3):
        a, b = [i for i in range(3) if i != axis]
        ga = np.arange(-half[a] + spacing / 2, half[a], spacing)
        gb = np.arange(-half[b] + spacing / 2, half[b], spacing)
        grid = np.stack(np.meshgrid(ga, gb, indexing="ij"), -1).reshape(-1, 2)
        for sign in (-1.0, 1.0):
            face = np.empty((len(grid), 3))
            face[:, a], face[:, b], face[:, axis] = grid[:, 0], grid[:, 1], sign * half[axis]
            n = np.zeros_like(face)
            n[:, axis] = sign
            pts.append(face)
            normals.append(n)
    return np.concatenate(pts), np.concatenate(normals)


# --- the config file ---------------------------------------------------------------------------
@dataclass(frozen=True)
class TargetPose:
    """Where the lab puts the target: base <- target frame."""

    position: Vec3 = setting(description="the target frame's origin (the first box's bottom "
                             "centre) in the base frame", unit="m")
    yaw: float = setting(0.0, unit="rad", description="about z")


@dataclass(frozen=True)
class TargetFile:
    """config/calibration_target.yaml, as written."""

    pose: TargetPose = setting(description="base <- target")
    boxes: tuple[TargetBox, ...] = setting(description="the first one on the stage, each "
                                           "wholly on one listed before it")
    name: str = setting("target", description="the target's name")
    registration: RegistrationSettings = setting(default_factory=RegistrationSettings,
                                                 description="how clouds are matched to it")
    colour: RGB = setting((200, 200, 200), description="for rendering")


def target_from_dict(raw, source: str = "calibration target") -> CalibrationTarget:
    """The target of a parsed file; TargetConfigError naming the file and the key."""
    try:
        spec = schema.build(TargetFile, raw, "", TargetConfigError)
    except TargetConfigError as exc:
        raise TargetConfigError(f"{source}: {exc}") from None
    target = CalibrationTarget(name=spec.name, boxes=spec.boxes, position=spec.pose.position,
                               yaw=spec.pose.yaw, registration=spec.registration,
                               colour=tuple(float(c) for c in spec.colour), source=source)
    target.check()
    return target


def load_target(path="calibration_target.yaml") -> CalibrationTarget:
    """The target of a YAML file (relative paths: the working directory, then config/)."""
    import yaml
    resolved = config_path(path)
    try:
        raw = yaml.safe_load(Path(resolved).read_text())
    except FileNotFoundError:
        raise TargetConfigError(f"no calibration target at {resolved}") from None
    except yaml.YAMLError as exc:
        raise TargetConfigError(f"{resolved}: not valid YAML: {exc}") from None
    return target_from_dict(raw, source=Path(resolved).name)


# --- registration ------------------------------------------------------------------------------
@dataclass
class CameraFit:
    """One camera located from the target."""

    base_from_camera: np.ndarray     # 4x4, base <- camera optical frame
    fitness: float                   # segmented target points within the last ICP distance
    rmse: float                      # their RMSE (m)
    target_points: int               # camera points on the target
    start: str                       # which start won: "guess" or "global"


class TargetNotFound(ValueError):
    """The target could not be found or fitted in a camera's cloud (the message says why)."""


def pose_change(before: np.ndarray, after: np.ndarray) -> tuple[float, float]:
    """(translation in m, rotation in rad) between two poses of the same frame."""
    delta = np.linalg.inv(before) @ after
    angle = math.acos(float(np.clip((np.trace(delta[:3, :3]) - 1) / 2, -1.0, 1.0)))
    return float(np.linalg.norm(after[:3, 3] - before[:3, 3])), angle


class TargetModel:
    """The target's open3d clouds, built once for every camera: dense samples with exact
    normals for ICP, and a voxel-thinned copy with FPFH features for global registration."""

    def __init__(self, target: CalibrationTarget, stage_bounds=None):
        import open3d as o3d
        from scipy.spatial import cKDTree
        self.target = target
        s = target.registration
        pts, normals = target.surface_samples(s.model_spacing)
        self.dense = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        self.dense.normals = o3d.utility.Vector3dVector(normals)
        self.points, self.normals = pts, normals
        self.tree = cKDTree(pts)
        ring, ring_normals = target.support_samples(s.support_ring, s.model_spacing,
                                                    stage_bounds)
        self.with_support = o3d.geometry.PointCloud(
            o3d.utility.Vector3dVector(np.concatenate([pts, ring])))
        self.with_support.normals = o3d.utility.Vector3dVector(
            np.concatenate([normals, ring_normals]))
        self.coarse, self.features = _features(self.with_support, s.voxel, outward=True)
        self.centre, self.radius = target.centre_and_radius()
        self.target_from_base = np.linalg.inv(target.base_from_target)
        self.bounds = target.bounds()


def _features(pcd, voxel: float, outward: bool = False, viewpoint=None):
    """Voxel-thinned cloud with normals (estimated the same way for model and scene, so the
    features compare) and its FPFH features."""
    import open3d as o3d
    down = pcd.voxel_down_sample(voxel)
    reference = np.asarray(down.normals).copy() if outward else None
    down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.5 * voxel, max_nn=30))
    n = np.asarray(down.normals)
    if outward:          # flip to the model's outward side (averaged exact normals)
        flip = (n * reference).sum(axis=1) < 0
    else:                # a camera sees the side that faces it
        flip = ((np.asarray(viewpoint) - np.asarray(down.points)) * n).sum(axis=1) < 0
    n[flip] *= -1
    down.normals = o3d.utility.Vector3dVector(n)
    feats = o3d.pipelines.registration.compute_fpfh_feature(
        down, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100))
    return down, feats


def _icp(source, target, distances, init, max_iteration: int = 40):
    """Point-to-plane ICP, coarse to fine, each stage with a Tukey kernel of its distance."""
    import open3d as o3d
    reg = o3d.pipelines.registration
    current = np.asarray(init, float)
    result = None
    for d in distances:
        result = reg.registration_icp(
            source, target, d, current,
            reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=d)),
            reg.ICPConvergenceCriteria(relative_fitness=1e-7, relative_rmse=1e-7,
                                       max_iteration=max_iteration))
        current = np.asarray(result.transformation)
    return current, result


def locate_camera(xyz_camera: np.ndarray, base_from_camera_guess: np.ndarray,
                  model: TargetModel, name: str = "camera") -> CameraFit:
    """base <- camera optical frame from the camera's cloud (any (N, 3) in its optical frame,
    NaN or (0, 0, 0) where there is no depth) and a guess of it."""
    import open3d as o3d
    s = model.target.registration
    xyz = np.asarray(xyz_camera, np.float64).reshape(-1, 3)
    valid = valid_depth(xyz)
    guess = np.asarray(base_from_camera_guess, float)
    pts = apply(guess, xyz[valid])
    near = np.linalg.norm(pts - model.centre, axis=1) < model.radius + s.search_margin
    scene = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts[near]))
    if len(scene.points) < 500:
        raise TargetNotFound(f"{name}: {len(scene.points)} points within "
                             f"{model.radius + s.search_margin:.2f} m of the target (is it in "
                             "view, and the guess of the extrinsics roughly right?)")
    viewpoint = guess[:3, 3]
    scene_coarse, scene_features = _features(scene, s.voxel, viewpoint=viewpoint)

    starts = {"global": lambda: _global_registration(scene_coarse, scene_features, model),
              "guess": lambda: np.eye(4)}
    # Each start refined against the model, judged on the segmented target; the first good
    # one is kept (global registration nearly always is; the guess is the fallback).
    scene_fine = scene.voxel_down_sample(s.fine_voxel)
    fits = []
    for start, make_init in starts.items():
        init = make_init()
        if init is None:
            continue
        correction, _ = _icp(scene_coarse, model.with_support, s.coarse_distances, init)
        correction, quality = _fine(scene_fine, model, correction)
        if quality is None:
            continue
        fitness, rmse, n_points = quality
        fits.append(CameraFit(base_from_camera=correction @ guess, fitness=fitness, rmse=rmse,
                              target_points=n_points, start=start))
        if fitness >= s.min_fitness and rmse <= s.max_rmse:
            return fits[-1]
    if not fits:
        raise TargetNotFound(f"{name}: too few points on the target in any fit")
    best = max(fits, key=lambda f: (f.fitness, -f.rmse))
    raise TargetNotFound(f"{name}: poor fit of the target (best: fitness {best.fitness:.3f}, "
                         f"minimum {s.min_fitness}; RMSE {best.rmse * 1000:.2f} mm, maximum "
                         f"{s.max_rmse * 1000:.2f} mm): is the target at its pose, and the "
                         "guess of the extrinsics within a few centimetres and degrees?")


def _global_registration(scene, scene_features, model: TargetModel) -> np.ndarray | None:
    """RANSAC on FPFH matches, each scene point to its nearest model features, keeping only
    the matches that lie within search_margin of each other in the guessed base frame: a
    guess that far off at most, so matches across the target (which let RANSAC settle on a
    flipped pose, seen here with the stage's box corners in view) are not candidates."""
    import open3d as o3d
    from scipy.spatial import cKDTree
    s = model.target.registration
    reg = o3d.pipelines.registration
    scene_f = np.asarray(scene_features.data).T
    model_f = np.asarray(model.features.data).T
    _, nearest = cKDTree(model_f).query(scene_f, k=s.feature_neighbours)
    src = np.repeat(np.arange(len(scene_f)), s.feature_neighbours)
    dst = nearest.reshape(-1)
    gap = np.linalg.norm(np.asarray(scene.points)[src] - np.asarray(model.coarse.points)[dst],
                         axis=1)
    keep = gap < s.search_margin
    matches = o3d.utility.Vector2iVector(np.column_stack([src[keep], dst[keep]]).astype(np.int32))
    o3d.utility.random.seed(s.seed)
    dist = 1.5 * s.voxel
    result = reg.registration_ransac_based_on_correspondence(
        scene, model.coarse, matches, dist, reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
         reg.CorrespondenceCheckerBasedOnDistance(dist)],
        reg.RANSACConvergenceCriteria(s.ransac_iterations, s.ransac_confidence))
    if len(result.correspondence_set) == 0:     # no hypothesis passed the checkers
        return None
    return np.asarray(result.transformation)


def segment_target(points_base: np.ndarray, model: TargetModel, margin: float,
                   base_margin: float) -> np.ndarray:
    """Mask of the points that lie on the target: inside its bounding box (+ margin) in its
    own frame, and above the stage top by base_margin."""
    p = apply(model.target_from_base, points_base)
    lo, hi = model.bounds
    inside = np.all((p[:, :2] >= lo[:2] - margin) & (p[:, :2] <= hi[:2] + margin), axis=1)
    return inside & (p[:, 2] > base_margin) & (p[:, 2] < hi[2] + margin)


def _fine(scene_fine, model: TargetModel, correction: np.ndarray):
    """ICP on the target's own points; (correction, (fitness, rmse, points)) or None."""
    import open3d as o3d
    s = model.target.registration
    pts = np.asarray(scene_fine.points)
    for _ in range(2):      # segment, fit, segment again with the better pose
        on_target = segment_target(apply(correction, pts), model, s.segment_margin,
                                   s.base_margin)
        if on_target.sum() < 200:
            return correction, None
        part = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts[on_target]))
        correction, _ = _icp(part, model.dense, s.fine_distances, correction)
    fitness, rmse = _surface_distance(apply(correction, pts[on_target]), model,
                                      s.fine_distances[-1])
    return correction, (fitness, rmse, int(on_target.sum()))


def _surface_distance(points: np.ndarray, model: TargetModel, distance: float):
    """(share of points within ``distance`` of the model, RMSE of their distance to its
    surface). Along the model's normal: open3d's inlier RMSE is to the nearest sample and
    so carries the samples' spacing (0.4 mm RMS for 1 mm), not only the camera's noise."""
    gap, nearest = model.tree.query(points, distance_upper_bound=distance)
    inlier = np.isfinite(gap)
    if not inlier.any():
        return 0.0, math.inf
    q = nearest[inlier]
    off_surface = ((points[inlier] - model.points[q]) * model.normals[q]).sum(axis=1)
    return float(inlier.mean()), float(np.sqrt(np.mean(off_surface ** 2)))
