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

from sculpt_core.cell_config import (BasePlaneConfig, Camera, CellConfig, CropConfig,
                                        DownsampleConfig, OutlierConfig, load_cell)
from sculpt_core.realsense import valid_depth
from sculpt_core.transforms import apply

from .colour import ColourRule

log = logging.getLogger(__name__)


class FusionError(ValueError):
    """The cameras' clouds do not give a usable clay cloud (the message says why)."""


@dataclass
class FusionConfig:
    """What the pipeline needs, built from the cell config (cameras + ``fusion`` section)."""

    base_frame: str = "base_link"
    cameras: tuple = ()                 # sculpt_core.cell_config.Camera
    crop: CropConfig = field(default_factory=CropConfig)
    colour: ColourRule = field(default_factory=ColourRule)
    outliers: OutlierConfig = field(default_factory=OutlierConfig)
    base_plane: BasePlaneConfig = field(default_factory=BasePlaneConfig)
    downsample: DownsampleConfig = field(default_factory=DownsampleConfig)
    min_clay_points: int = 64

    @classmethod
    def from_cell(cls, cell: CellConfig) -> "FusionConfig":
        f = cell.fusion
        return cls(base_frame=cell.base_frame, cameras=cell.cameras, crop=f.crop,
                   colour=ColourRule(f.colour.space, dict(f.colour.ranges)),
                   outliers=f.outliers, base_plane=f.base_plane, downsample=f.downsample,
                   min_clay_points=f.min_clay_points)

    def camera(self, name: str) -> Camera:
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


def crop_camera(xyz_cam: np.ndarray, rgb: np.ndarray | None, camera: Camera,
                crop: CropConfig, stamp_ns: int = 0) -> CameraPoints:
    """Step 1 for one camera: sphere crop in the camera frame, then transform to base.

    NaN points fail every comparison and so drop out here without a separate pass; so do
    realsense-ros' (0, 0, 0) holes, the optical centre lying outside the stage sphere.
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
        if centre @ centre < crop.sphere_radius ** 2:      # a camera inside its own crop
            keep &= valid_depth(xyz_cam)
    else:
        keep = valid_depth(xyz_cam)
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
    """Mask of inliers by local density on a grid.

    Points are counted on a grid of ``cell`` metres, each point's density is the count in its
    3x3x3 cells, and a density below ``min_density`` or below ``relative_density`` x the
    median is an outlier. O(N), about a millisecond for 40k points. Isolated flying pixels,
    the outliers of a stereo depth camera, have a density of a few points, while the clay's
    edges keep about half the median, so edges survive (a mean - k*std rule on density cuts
    them). The ``knn`` method (open3d's rule) costs ~20 ms per 5k points here.
    """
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
    """FusionConfig of a cell config (config/cell.yaml by default); ``extrinsics_file``
    (written by ``sculpt-calibrate refine --output``) overrides the cameras it names."""
    return FusionConfig.from_cell(load_cell(path, extrinsics_file))
