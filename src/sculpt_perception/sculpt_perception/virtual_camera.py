"""Virtual RealSense D415s: render the cell into organised, realsense-layout point clouds.

Each camera ray-casts the analytic parts of the scene (floor, stage box, gripper fingers as
boxes) and z-buffers the clay's surface samples (splatted over 3x3 pixels so the sampled
surface is closed). Depth noise grows with the square of the range, as for an active-stereo
camera, and surfaces seen at grazing angles give no depth. Output per camera: 640x480 points in
the camera's optical frame (NaN where there is no depth) and rgb, ready for arrays_to_cloud.

It lives in perception, not in the simulator, because it is the camera model: perception's tests,
benchmark and calibration render synthetic scenes with it without depending on the simulated
cell (sculpt_sim), which renders its clay through it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sculpt_core.cell_config import CameraModel, CellConfig, Gripper

FLOOR_COLOUR = np.array([120, 95, 70], np.float32)     # wooden table
BACKGROUND_Z = 0.0


@dataclass
class Box:
    """An oriented box: centre, half sizes, yaw about z, colour."""

    centre: np.ndarray
    half: np.ndarray
    yaw: float
    colour: np.ndarray


class VirtualCamera:
    def __init__(self, name: str, frame_id: str, base_from_camera: np.ndarray,
                 model: CameraModel):
        self.name, self.frame_id = name, frame_id
        self.base_from_camera = base_from_camera
        self.camera_from_base = np.linalg.inv(base_from_camera)
        self.model = m = model
        u, v = np.meshgrid(np.arange(m.width), np.arange(m.height))
        rays = np.stack([(u - m.cx) / m.fx, (v - m.cy) / m.fy, np.ones_like(u, float)], -1)
        self.rays_cam = rays.reshape(-1, 3)                       # z-depth 1 per ray
        self.rays_base = self.rays_cam @ base_from_camera[:3, :3].T
        self.ray_dir = (self.rays_base / np.linalg.norm(self.rays_base, axis=1,
                                                       keepdims=True)).astype(np.float32)
        self.origin = base_from_camera[:3, 3]
        self.rays_cam32 = self.rays_cam.astype(np.float32)
        # The floor is fixed in the camera's view: the image of the floor alone, made once;
        # every render starts from a copy of it.
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (BACKGROUND_Z - self.origin[2]) / self.rays_base[:, 2]
        floor = t > 0
        self.floor_depth = np.where(floor, t, np.inf).astype(np.float32)
        self.floor_normal = np.zeros((len(t), 3), np.float32)
        self.floor_normal[floor] = (0, 0, 1)
        self.floor_colour = np.zeros((len(t), 3), np.float32)
        self.floor_colour[floor] = FLOOR_COLOUR

    # --- analytic surfaces: depth (along the optical axis), normal, colour per ray -------
    def _pixels_around(self, corners) -> np.ndarray | None:
        """Indices of the pixels in the image rectangle that holds the projection of
        ``corners`` (base frame), one pixel of margin; None when a corner is behind the camera
        (every pixel may see it)."""
        m = self.model
        p = corners @ self.camera_from_base[:3, :3].T + self.camera_from_base[:3, 3]
        if (p[:, 2] <= m.min_range).any():
            return None
        u, v = p[:, 0] / p[:, 2] * m.fx + m.cx, p[:, 1] / p[:, 2] * m.fy + m.cy
        u0, u1 = max(0, int(np.floor(u.min())) - 1), min(m.width, int(np.ceil(u.max())) + 2)
        v0, v1 = max(0, int(np.floor(v.min())) - 1), min(m.height, int(np.ceil(v.max())) + 2)
        if u0 >= u1 or v0 >= v1:
            return np.zeros(0, np.int64)
        return (np.arange(v0, v1)[:, None] * m.width + np.arange(u0, u1)).ravel()

    def _box(self, box: Box, depth, normal, colour):
        c, s = np.cos(box.yaw), np.sin(box.yaw)
        rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])     # base <- box
        signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
        rays = self._pixels_around(box.centre + (signs * box.half) @ rot.T)
        if rays is None:
            rays = np.arange(len(self.rays_base))
        if not len(rays):
            return
        o = (self.origin - box.centre) @ rot
        d = self.rays_base[rays] @ rot
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-box.half - o) / d
            t2 = (box.half - o) / d
        tmin = np.minimum(t1, t2)
        tmax = np.maximum(t1, t2)
        t_near = np.nanmax(tmin, axis=1)
        t_far = np.nanmin(tmax, axis=1)
        inside = (t_near <= t_far) & (t_near > 0) & (t_near < depth[rays])
        if not inside.any():
            return
        hit = rays[inside]
        axis = np.nanargmax(tmin[inside], axis=1)
        local_n = np.zeros((len(hit), 3))
        local_n[np.arange(len(axis)), axis] = -np.sign(d[inside][np.arange(len(axis)), axis])
        depth[hit] = t_near[inside]
        normal[hit] = local_n @ rot.T
        colour[hit] = box.colour

    def _splat(self, points, normals, point_colour, depth, normal, colour):
        """Z-buffer surface samples into the image, each over 3x3 pixels."""
        m = self.model
        p = points @ self.camera_from_base[:3, :3].T + self.camera_from_base[:3, 3]
        front = p[:, 2] > m.min_range
        p, nb = p[front], normals[front]
        u = np.round(p[:, 0] / p[:, 2] * m.fx + m.cx).astype(np.int32)
        v = np.round(p[:, 1] / p[:, 2] * m.fy + m.cy).astype(np.int32)
        z = p[:, 2].astype(np.float32)
        us = u[:, None] + np.array([-1, 0, 1, -1, 0, 1, -1, 0, 1], np.int32)
        vs = v[:, None] + np.array([-1, -1, -1, 0, 0, 0, 1, 1, 1], np.int32)
        ok = (us >= 0) & (us < m.width) & (vs >= 0) & (vs < m.height)
        pix = (vs * m.width + us)[ok]
        zs = np.broadcast_to(z[:, None], ok.shape)[ok]
        src = np.broadcast_to(np.arange(len(z), dtype=np.int32)[:, None], ok.shape)[ok]
        nearest = depth.copy()
        np.minimum.at(nearest, pix, zs)       # the z-buffer (no sort)
        won = zs == nearest[pix]              # each covered pixel's nearest sample(s)
        pix, zs, src = pix[won], zs[won], src[won]
        depth[pix] = zs
        normal[pix] = nb[src]
        colour[pix] = point_colour

    def render(self, boxes: list[Box], clay_points=None, clay_normals=None,
               clay_colour=None, rng: np.random.Generator | None = None):
        """(xyz (H*W, 3) float32 in the optical frame with NaN holes, rgb (H*W, 3) uint8)."""
        m = self.model
        rng = rng or np.random.default_rng()
        n = m.width * m.height
        depth = self.floor_depth.copy()
        normal = self.floor_normal.copy()
        colour = self.floor_colour.copy()
        for box in boxes:
            self._box(box, depth, normal, colour)
        if clay_points is not None and len(clay_points):
            self._splat(clay_points, clay_normals, clay_colour, depth, normal, colour)
        valid = np.isfinite(depth) & (depth > m.min_range) & (depth < m.max_range)
        # Grazing angles: no depth where the surface turns away from the ray.
        cos_incidence = -np.einsum("ij,ij->i", self.ray_dir, normal)
        valid &= cos_incidence > np.cos(np.radians(m.grazing_dropout_deg))
        noise = rng.standard_normal(n, dtype=np.float32)
        noisy = depth + noise * m.noise_at_1m * depth ** 2
        xyz = self.rays_cam32 * noisy[:, None]
        xyz[~valid] = np.nan
        shade = (0.75 + 0.25 * np.clip(cos_incidence, 0, 1)).astype(np.float32)
        rgb = colour * shade[:, None] + 4 * rng.standard_normal((n, 3), dtype=np.float32)
        rgb = np.clip(rgb, 0, 255, out=rgb).astype(np.uint8)
        rgb[~valid] = 0
        return xyz, rgb


def cameras_from_cell(cell: CellConfig) -> list[VirtualCamera]:
    return [VirtualCamera(c.name, c.frame_id, c.base_from_camera, cell.camera_model)
            for c in cell.cameras]


def stage_box(cell: CellConfig) -> Box:
    st = cell.stage
    return Box(centre=np.array([*st.centre, st.top_z / 2]),
               half=np.array([*st.half_size, st.top_z / 2]), yaw=0.0,
               colour=np.array(st.colour, np.float32))


def finger_boxes(gripper: Gripper, grasp, opening: float) -> list[Box]:
    """The two fingers at a grasp pose with the given fingertip distance (for occlusion)."""
    x, y, z, yaw = grasp[:4]
    axis = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    half = np.array([gripper.finger_thickness / 2, gripper.pad_width / 2, 0.06])
    colour = np.array(gripper.colour, np.float32)
    centre_z = z - gripper.pad_height / 2 + half[2]
    return [Box(centre=np.array([x, y, centre_z]) + side * (opening / 2 + half[0]) * axis,
                half=half, yaw=float(yaw), colour=colour) for side in (-1, 1)]


def box_surface_samples(centre, size, spacing: float = 0.001):
    """Points and outward normals on the five visible faces of an axis-aligned box on a table
    (no bottom face): a clay block of known shape for synthetic scenes."""
    centre, size = np.asarray(centre, float), np.asarray(size, float)
    lo, hi = centre - size / 2, centre + size / 2
    pts, normals = [], []
    for axis in range(3):
        for sign, plane in ((-1, lo[axis]), (1, hi[axis])):
            if axis == 2 and sign < 0:
                continue
            a, b = [i for i in range(3) if i != axis]
            ga = np.arange(lo[a] + spacing / 2, hi[a], spacing)
            gb = np.arange(lo[b] + spacing / 2, hi[b], spacing)
            mesh = np.stack(np.meshgrid(ga, gb, indexing="ij"), -1).reshape(-1, 2)
            face = np.empty((len(mesh), 3))
            face[:, a], face[:, b], face[:, axis] = mesh[:, 0], mesh[:, 1], plane
            n = np.zeros_like(face)
            n[:, axis] = sign
            pts.append(face)
            normals.append(n)
    return np.concatenate(pts).astype(np.float32), np.concatenate(normals).astype(np.float32)
