"""The fusion pipeline: camera clouds -> one N-point clay cloud in the robot base frame.

Steps (each configurable in config/cell.yaml, section ``fusion``):
 1. per camera: crop to the sphere around the stage *in the camera frame* (a rigid transform
    keeps distances, so the base-frame sphere is the same sphere there) and only then
    transform the few survivors into the base frame;
 2. combine; crop to the base-frame box and to z above the stage top;
 3. statistical outlier removal (k neighbours, std ratio), optional;
 4. colour rule (CIELAB or HSV ranges) keeps the clay;
 5. statistical outlier removal again, optional;
 6. base plane: the stage under the clay is never seen, so a grid of points at stage height is
    added under the clay's footprint (occupancy of the projected clay on a grid, closed and
    hole-filled: robust where a polygon of unordered points is not);
 7. exactly N points: farthest-point sampling (fpsample) or uniform without replacement.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from .colour import ColourRule
from .transforms import apply, transform_from_config

log = logging.getLogger(__name__)


class FusionError(ValueError):
    """The cameras' clouds do not give a usable clay cloud (the message says why)."""


@dataclass
class CameraConfig:
    name: str
    topic: str
    frame_id: str
    base_from_camera: np.ndarray     # 4x4, base <- camera optical frame


@dataclass
class CropConfig:
    box_min: tuple = (-np.inf, -np.inf, -np.inf)
    box_max: tuple = (np.inf, np.inf, np.inf)
    sphere_centre: tuple | None = None
    sphere_radius: float | None = None
    z_above: float | None = None      # stage top: keep z > z_above + margin
    z_margin: float = 0.002


@dataclass
class OutlierConfig:
    """Statistical outlier removal.

    ``method: knn`` is the open3d / reference rule: mean distance to ``neighbours`` nearest
    points above mean + std_ratio * std is an outlier (a KD-tree; ~20 ms per 5k points here).
    ``method: grid`` (default) judges local density instead: points are counted on a grid of
    ``cell`` metres, each point's density is the count in its 3x3x3 cells, and a density below
    ``min_density`` or below ``relative_density`` x the median is an outlier. O(N), about a
    millisecond for 40k points. Isolated flying pixels, the outliers of a stereo depth
    camera, have a density of a few points, while the clay's edges keep about half the
    median, so edges survive (a mean - k*std rule on density cuts them).
    """

    before_colour: bool = False
    after_colour: bool = True
    method: str = "grid"
    neighbours: int = 20
    std_ratio: float = 2.0
    cell: float = 0.004
    min_density: int = 8
    relative_density: float = 0.1


@dataclass
class BasePlaneConfig:
    enabled: bool = True
    z: float | None = None            # default: crop.z_above (the stage top)
    spacing: float = 0.003            # grid spacing of the synthesised base (m)
    footprint_cell: float = 0.004     # occupancy grid cell for the clay footprint (m)
    closing_cells: int = 1            # morphological closing of the footprint, in cells


@dataclass
class DownsampleConfig:
    points: int = 2048
    method: str = "fps"               # "fps" (fpsample) or "uniform" (without replacement)
    seed: int = 0
    when_too_few: str = "upsample"    # "upsample": repeat points and warn; "refuse": raise
    # FPS runs over a uniform random subset of at most this many points: 4x oversampling
    # keeps FPS's even coverage and cuts its cost (13 ms -> 3 ms for 44k clay points here).
    fps_candidates: int = 8192


@dataclass
class FusionConfig:
    base_frame: str = "base_link"
    cameras: list = field(default_factory=list)
    crop: CropConfig = field(default_factory=CropConfig)
    colour: ColourRule = field(default_factory=ColourRule)
    outliers: OutlierConfig = field(default_factory=OutlierConfig)
    base_plane: BasePlaneConfig = field(default_factory=BasePlaneConfig)
    downsample: DownsampleConfig = field(default_factory=DownsampleConfig)
    min_clay_points: int = 64

    @classmethod
    def from_dict(cls, cell: dict) -> "FusionConfig":
        """Build from the parsed config/cell.yaml (keys ``base_frame``, ``cameras``, ``fusion``)."""
        fusion = dict(cell.get("fusion", {}))
        cameras = [CameraConfig(name=c["name"], topic=c["topic"], frame_id=c["frame_id"],
                                base_from_camera=transform_from_config(c["extrinsics"]))
                   for c in cell.get("cameras", [])]
        names = [c.name for c in cameras]
        if len(set(names)) != len(names):
            raise ValueError(f"camera names must be unique, got {names}")
        crop = CropConfig(**fusion.get("crop", {}))
        colour = ColourRule(**fusion.get("colour", {}))
        outliers = OutlierConfig(**fusion.get("outliers", {}))
        base = BasePlaneConfig(**fusion.get("base_plane", {}))
        down = DownsampleConfig(**fusion.get("downsample", {}))
        if down.method not in ("fps", "uniform"):
            raise ValueError(f"fusion.downsample.method must be 'fps' or 'uniform', "
                             f"got {down.method!r}")
        if outliers.method not in ("grid", "knn"):
            raise ValueError("fusion.outliers.method must be 'grid' or 'knn'")
        if down.when_too_few not in ("upsample", "refuse"):
            raise ValueError("fusion.downsample.when_too_few must be 'upsample' or 'refuse'")
        return cls(base_frame=cell.get("base_frame", "base_link"), cameras=cameras, crop=crop,
                   colour=colour, outliers=outliers, base_plane=base, downsample=down,
                   min_clay_points=int(fusion.get("min_clay_points", 64)))

    def camera(self, name: str) -> CameraConfig:
        for cam in self.cameras:
            if cam.name == name:
                return cam
        raise KeyError(f"no camera named {name!r} in the cell config")


@dataclass
class CameraPoints:
    """One camera's points after the sphere crop, already in the base frame."""

    xyz: np.ndarray       # (M, 3) float32
    rgb: np.ndarray       # (M, 3) uint8
    stamp_ns: int


@dataclass
class FusedCloud:
    xyz: np.ndarray        # (N, 3) float32, base frame
    rgb: np.ndarray        # (N, 3) uint8; base-plane points get the clay's mean colour
    visible: np.ndarray    # (N,) bool: True for seen points, False for the synthesised base
    stamp_ns: int          # newest input stamp
    clay_points: int       # clay points before downsampling
    upsampled: bool        # fewer points than N were available and some are repeated


def crop_camera(xyz_cam: np.ndarray, rgb: np.ndarray | None, camera: CameraConfig,
                crop: CropConfig, stamp_ns: int = 0) -> CameraPoints:
    """Step 1 for one camera: sphere crop in the camera frame, then transform to base.

    NaN points fail every comparison and so drop out here without a separate pass.
    """
    if rgb is None:
        raise FusionError(f"camera {camera.name}: cloud has no rgb field; the colour step "
                          "needs it")
    t = camera.base_from_camera
    if crop.sphere_centre is not None and crop.sphere_radius is not None:
        # Centre in the camera frame: R^T (c - t).
        centre = (t[:3, :3].T @ (np.asarray(crop.sphere_centre) - t[:3, 3])).astype(np.float32)
        # |p - c|^2 < r^2  as  |p|^2 - 2 p.c < r^2 - |c|^2  (no (N, 3) temporary)
        with np.errstate(invalid="ignore"):
            keep = np.einsum("ij,ij->i", xyz_cam, xyz_cam) - 2 * (xyz_cam @ centre) \
                < np.float32(crop.sphere_radius ** 2 - centre @ centre)
    else:
        with np.errstate(invalid="ignore"):
            keep = np.isfinite(xyz_cam[:, 0] + xyz_cam[:, 1] + xyz_cam[:, 2])
    idx = np.flatnonzero(keep)
    return CameraPoints(xyz=apply(t, xyz_cam[idx]), rgb=rgb[idx], stamp_ns=stamp_ns)


def knn_inliers(xyz: np.ndarray, neighbours: int, std_ratio: float) -> np.ndarray:
    """Mask of inliers: mean distance to k neighbours <= mean + std_ratio * std (open3d rule)."""
    if len(xyz) <= neighbours:
        return np.ones(len(xyz), dtype=bool)
    dist, _ = cKDTree(xyz).query(xyz, k=neighbours + 1, workers=1)
    mean_d = dist[:, 1:].mean(axis=1)
    return mean_d <= mean_d.mean() + std_ratio * mean_d.std()


def grid_density_inliers(xyz: np.ndarray, cell: float, min_density: int,
                         relative_density: float) -> np.ndarray:
    """Mask of inliers by local density on a grid (see OutlierConfig)."""
    if len(xyz) == 0:
        return np.ones(0, dtype=bool)
    ijk = np.floor((xyz - xyz.min(axis=0)) / cell).astype(np.int64) + 1
    shape = tuple(ijk.max(axis=0) + 2)
    flat = np.ravel_multi_index((ijk[:, 0], ijk[:, 1], ijk[:, 2]), shape)
    counts = np.bincount(flat, minlength=int(np.prod(shape))).astype(np.float32).reshape(shape)
    density = ndimage.uniform_filter(counts, size=3, mode="constant") * 27.0
    d = density[ijk[:, 0], ijk[:, 1], ijk[:, 2]]
    return d >= max(min_density, relative_density * np.median(d))


def remove_statistical_outliers(xyz: np.ndarray, cfg: OutlierConfig) -> np.ndarray:
    if cfg.method == "knn":
        return knn_inliers(xyz, cfg.neighbours, cfg.std_ratio)
    return grid_density_inliers(xyz, cfg.cell, cfg.min_density, cfg.relative_density)


def footprint_grid(xy: np.ndarray, cell: float, closing_cells: int):
    """Occupancy of the clay's xy projection, closed and hole-filled; (mask, origin)."""
    origin = xy.min(axis=0) - 2 * cell
    ij = np.floor((xy - origin) / cell).astype(np.int64)
    shape = ij.max(axis=0) + 3
    occ = np.zeros(shape, dtype=bool)
    occ[ij[:, 0], ij[:, 1]] = True
    if closing_cells > 0:
        occ = ndimage.binary_closing(occ, iterations=closing_cells)
    return ndimage.binary_fill_holes(occ), origin


def base_plane_points(clay_xyz: np.ndarray, cfg: BasePlaneConfig, z: float) -> np.ndarray:
    """Grid points at stage height under the clay footprint."""
    occ, origin = footprint_grid(clay_xyz[:, :2].astype(np.float64), cfg.footprint_cell,
                                 cfg.closing_cells)
    extent = origin + np.array(occ.shape) * cfg.footprint_cell
    gx = np.arange(origin[0] + cfg.spacing / 2, extent[0], cfg.spacing)
    gy = np.arange(origin[1] + cfg.spacing / 2, extent[1], cfg.spacing)
    grid = np.stack(np.meshgrid(gx, gy, indexing="ij"), axis=-1).reshape(-1, 2)
    ij = np.floor((grid - origin) / cfg.footprint_cell).astype(np.int64)
    inside = occ[ij[:, 0], ij[:, 1]]
    pts = grid[inside]
    return np.column_stack([pts, np.full(len(pts), z)]).astype(np.float32)


def downsample(xyz: np.ndarray, cfg: DownsampleConfig, rng: np.random.Generator
               ) -> tuple[np.ndarray, bool]:
    """Indices of exactly cfg.points points, and whether points had to be repeated."""
    n = cfg.points
    if len(xyz) < n:
        if cfg.when_too_few == "refuse":
            raise FusionError(f"only {len(xyz)} clay points; {n} needed "
                              "(fusion.downsample.when_too_few = refuse)")
        log.warning("only %d clay points for %d: repeating points at random", len(xyz), n)
        extra = rng.choice(len(xyz), n - len(xyz), replace=True)
        return np.concatenate([np.arange(len(xyz)), extra]), True
    if cfg.method == "uniform":
        return rng.choice(len(xyz), n, replace=False), False
    import fpsample
    pool = np.arange(len(xyz))
    if cfg.fps_candidates and len(xyz) > max(cfg.fps_candidates, n):
        pool = np.sort(rng.choice(len(xyz), cfg.fps_candidates, replace=False))
    start = int(rng.integers(len(pool)))
    idx = fpsample.bucket_fps_kdline_sampling(np.ascontiguousarray(xyz[pool], np.float32), n,
                                              h=5, start_idx=start)
    return pool[np.asarray(idx, dtype=np.int64)], False


def fuse(cameras: list[CameraPoints], cfg: FusionConfig,
         rng: np.random.Generator | None = None) -> FusedCloud:
    """Steps 2-7 on the cropped, base-frame points of each camera."""
    if not cameras:
        raise FusionError("no camera clouds to fuse")
    rng = rng if rng is not None else np.random.default_rng(cfg.downsample.seed)
    xyz = np.concatenate([c.xyz for c in cameras])
    rgb = np.concatenate([c.rgb for c in cameras])
    crop = cfg.crop
    keep = np.ones(len(xyz), dtype=bool)
    for axis in range(3):     # column by column: much faster than .all(axis=1) on (N, 3)
        column = xyz[:, axis]
        keep &= (column >= crop.box_min[axis]) & (column <= crop.box_max[axis])
    if crop.z_above is not None:
        keep &= xyz[:, 2] > crop.z_above + crop.z_margin
    xyz, rgb = xyz[keep], rgb[keep]
    if len(xyz) == 0:
        raise FusionError("no points inside the crop region (is the stage in view?)")
    out = cfg.outliers
    if out.before_colour:
        inl = remove_statistical_outliers(xyz, out)
        xyz, rgb = xyz[inl], rgb[inl]
    clay = cfg.colour.mask(rgb)
    xyz, rgb = xyz[clay], rgb[clay]
    if len(xyz) < cfg.min_clay_points:
        raise FusionError(f"{len(xyz)} clay-coloured points after the colour step "
                          f"(need {cfg.min_clay_points}): no clay in view, or the colour "
                          "rule does not match the lighting")
    if out.after_colour:
        inl = remove_statistical_outliers(xyz, out)
        xyz, rgb = xyz[inl], rgb[inl]
    visible = np.ones(len(xyz), dtype=bool)
    if cfg.base_plane.enabled:
        z = cfg.base_plane.z if cfg.base_plane.z is not None else crop.z_above
        if z is None:
            raise FusionError("base plane needs fusion.base_plane.z or fusion.crop.z_above")
        base = base_plane_points(xyz, cfg.base_plane, float(z))
        base_rgb = np.broadcast_to(rgb.mean(axis=0).astype(np.uint8), (len(base), 3))
        xyz = np.concatenate([xyz, base])
        rgb = np.concatenate([rgb, base_rgb])
        visible = np.concatenate([visible, np.zeros(len(base), dtype=bool)])
    clay_points = len(xyz)
    idx, upsampled = downsample(xyz, cfg.downsample, rng)
    return FusedCloud(xyz=xyz[idx], rgb=rgb[idx], visible=visible[idx],
                      stamp_ns=max(c.stamp_ns for c in cameras), clay_points=clay_points,
                      upsampled=upsampled)


def fuse_raw(clouds: dict, cfg: FusionConfig, rng=None) -> FusedCloud:
    """Convenience: ``{camera name: (xyz_camera_frame, rgb, stamp_ns)}`` -> FusedCloud."""
    missing = [c.name for c in cfg.cameras if c.name not in clouds]
    if missing and len(missing) == len(cfg.cameras):
        raise FusionError("no camera clouds to fuse")
    parts = [crop_camera(xyz, rgb, cfg.camera(name), cfg.crop, stamp)
             for name, (xyz, rgb, stamp) in clouds.items()]
    return fuse(parts, cfg, rng)


def load_fusion_config(path="cell.yaml", extrinsics_file: str = "") -> FusionConfig:
    """FusionConfig from a cell YAML (config/cell.yaml by default).

    ``extrinsics_file`` (written by ``sculpt-calibrate refine --output``) overrides the
    extrinsics of the cameras it names.
    """
    import yaml

    from sculpt_msgs_py.paths import config_path
    with open(config_path(path)) as f:
        cfg = FusionConfig.from_dict(yaml.safe_load(f))
    if extrinsics_file:
        from .calibration import load_extrinsics
        for name, t in load_extrinsics(extrinsics_file).items():
            cfg.camera(name).base_from_camera = t
    return cfg
