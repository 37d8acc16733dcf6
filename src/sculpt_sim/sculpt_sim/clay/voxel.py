"""Voxel clay: an occupancy grid that parallel-gripper squeezes deform, conserving volume exactly.

A squeeze (grasp x, y, z, yaw, width; closing axis u = (cos yaw, sin yaw), finger plane v):
  1. the fingers sweep from the full opening to ``width``: every clay voxel in the swept slabs
     (|v| <= pad_width/2, width/2 < |u| <= max_opening/2, above the pad bottom) is displaced;
  2. displaced voxels are placed, in rounds, on the free cells that touch the clay and lie
     closest to the fingers (outside the swept slabs), with a small bias against height: the
     clay flows sideways out of the pads along the finger plane and rises between them;
  3. gravity: each column settles onto the stage (no floating voxels).
Every step moves voxels, never makes or deletes them, so the voxel count (the volume) is
exactly conserved. Placement ties are broken by a seeded jitter, so runs are deterministic.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from sculpt_core.cell_config import CellConfig, Gripper

_SIX = ndimage.generate_binary_structure(3, 1)


@dataclass
class VoxelConfig:
    voxel: float = 0.002          # edge of a voxel (m)
    half_extent: float = 0.09     # grid covers stage centre +- this in x and y (m)
    height: float = 0.12          # grid covers the stage top .. + this in z (m)
    height_bias: float = 0.3      # placement cost per metre of height, relative to flow distance
    closing_axis_cost: float = 6.0  # cost per metre of flow along the closing axis (vs 1 along the fingers)
    max_rounds: int = 200


class VoxelClay:
    """The clay state; world coordinates in the base frame (metres)."""

    def __init__(self, cell: CellConfig, config: VoxelConfig | None = None, seed: int = 0):
        self.cell = cell
        self.cfg = config or VoxelConfig()
        self.gripper: Gripper = cell.gripper
        h = self.cfg.voxel
        n_xy = int(round(2 * self.cfg.half_extent / h))
        n_z = int(round(self.cfg.height / h))
        self.shape = (n_xy, n_xy, n_z)
        cx, cy = cell.stage.centre
        self.origin = np.array([cx - self.cfg.half_extent, cy - self.cfg.half_extent,
                                cell.stage.top_z])
        self.seed = seed
        self.reset(seed)

    # --- state -------------------------------------------------------------------------
    def reset(self, seed: int | None = None, size=None, jitter: float = 0.0,
              yaw: float = 0.0) -> None:
        """A fresh block on the stage; ``jitter`` (m) varies its size at random (seeded),
        ``yaw`` (rad) turns it about z."""
        self.rng = np.random.default_rng(self.seed if seed is None else seed)
        size = np.asarray(size if size is not None else self.cell.clay.size, dtype=float)
        if jitter > 0:
            size = size + self.rng.uniform(-jitter, jitter, 3)
        ax, ay, az = self.cell_centres_axes()
        cx, cy = self.cell.stage.centre
        dx, dy = ax[:, None] - cx, ay[None, :] - cy
        c, s = np.cos(yaw), np.sin(yaw)
        footprint = (np.abs(c * dx + s * dy) < size[0] / 2) & \
            (np.abs(-s * dx + c * dy) < size[1] / 2)
        self.occ = footprint[:, :, None] & (az - self.origin[2] < size[2])[None, None, :]
        h = self.cfg.voxel
        self.voxel_volume = h ** 3

    def cell_centres_axes(self):
        h = self.cfg.voxel
        return [self.origin[i] + (np.arange(self.shape[i]) + 0.5) * h for i in range(3)]

    @property
    def volume(self) -> float:
        return float(self.occ.sum()) * self.voxel_volume

    @property
    def voxel_count(self) -> int:
        return int(self.occ.sum())

    def occupied_centres(self) -> np.ndarray:
        ijk = np.argwhere(self.occ)
        return self.origin + (ijk + 0.5) * self.cfg.voxel

    # --- the squeeze -------------------------------------------------------------------
    def _local(self, grasp):
        """u (closing axis), v (finger plane), z of every cell centre relative to the grasp."""
        x, y, z, yaw = grasp[:4]
        ax, ay, az = self.cell_centres_axes()
        dx = ax[:, None] - x
        dy = ay[None, :] - y
        c, s = np.cos(yaw), np.sin(yaw)
        u = dx * c + dy * s
        v = -dx * s + dy * c
        return u, v, az - z

    def swept_mask(self, grasp) -> np.ndarray:
        """Cells the fingers pass through while closing from full opening to the width."""
        g = self.gripper
        u, v, dz = self._local(grasp)
        width = float(grasp[4])
        h2 = self.cfg.voxel / 2
        in_plane = (np.abs(v) <= g.pad_width / 2 + h2) & \
            (np.abs(u) > width / 2) & (np.abs(u) <= g.max_opening / 2 + h2)
        above_pad_bottom = dz >= -g.pad_height / 2
        return in_plane[:, :, None] & above_pad_bottom[None, None, :]

    def grasp(self, grasp) -> dict:
        """Apply one squeeze; returns counts for diagnostics."""
        grasp = np.asarray(grasp, dtype=float)
        g = self.gripper
        swept = self.swept_mask(grasp)
        displaced = self.occ & swept
        n = int(displaced.sum())
        self.occ &= ~displaced
        # Where the displaced clay may go: not into the finger band outside the gap (the
        # fingers are there), so it rises between them and flows out along the finger plane.
        u, v, dz = self._local(grasp)
        h2 = self.cfg.voxel / 2
        band = (np.abs(v) <= g.pad_width / 2 + h2) & (np.abs(u) > float(grasp[4]) / 2)
        forbidden = band[:, :, None] & (dz >= -g.pad_height / 2)[None, None, :]
        # Cost of a cell: how far the clay must flow to get there from between the fingers,
        # mostly along the finger plane (v); flowing along the closing axis is harder.
        flow = self.cfg.closing_axis_cost * np.maximum(np.abs(u) - float(grasp[4]) / 2, 0) + \
            np.maximum(np.abs(v) - g.pad_width / 2, 0)
        cost = flow[:, :, None] + self.cfg.height_bias * np.maximum(dz, 0)[None, None, :]
        placed = self._place(n, forbidden, cost)
        self._settle()
        return {"displaced": n, "placed": placed}

    def _place(self, n: int, forbidden: np.ndarray, cost: np.ndarray) -> int:
        if n == 0:
            return 0
        cost = cost + self.rng.uniform(0, 1e-6, self.shape)   # seeded tie-break
        remaining = n
        for _ in range(self.cfg.max_rounds):
            if remaining == 0:
                break
            candidates = ndimage.binary_dilation(self.occ, _SIX) & ~self.occ & ~forbidden
            # Only cells resting on clay or the stage, so nothing is left hanging.
            below = np.zeros_like(self.occ)
            below[:, :, 1:] = self.occ[:, :, :-1]
            below[:, :, 0] = True
            candidates &= below
            idx = np.flatnonzero(candidates)
            if idx.size == 0:
                break
            # Each round adds at most one layer to the clay, so placement grows outwards.
            take = idx[np.argsort(cost.ravel()[idx], kind="stable")[:remaining]]
            self.occ.ravel()[take] = True
            remaining -= take.size
        if remaining:
            raise RuntimeError(f"voxel grid too small: {remaining} voxels could not be placed")
        return n

    def _settle(self) -> None:
        """Gravity: every column's voxels rest on the stage (count per column unchanged)."""
        counts = self.occ.sum(axis=2)
        self.occ = np.arange(self.shape[2])[None, None, :] < counts[:, :, None]

    # --- observation -------------------------------------------------------------------
    def surface(self, samples_per_face: int = 2):
        """Points and outward normals on the exposed voxel faces (the stage face excluded)."""
        return exposed_faces(self.occ, self.origin, self.cfg.voxel, samples_per_face)

    def surface_cloud(self, n: int = 2048, seed: int = 0, with_base: bool = True) -> np.ndarray:
        """Ground-truth observation: n points sampled on the clay's surface (+ its base)."""
        return sample_surface(self.occ, self.origin, self.cfg.voxel, n, seed, with_base)


def exposed_faces(occ: np.ndarray, origin, h: float, samples_per_face: int = 2):
    """Points and outward normals on the exposed faces of an occupancy grid whose bottom layer
    rests on the stage (bottom faces hidden). ``samples_per_face`` = s: s x s points a face."""
    pad = np.pad(occ, 1, constant_values=False)
    pad[:, :, 0] = True       # the stage under the bottom layer hides the bottom faces
    offsets = (np.arange(samples_per_face) + 0.5) / samples_per_face - 0.5
    uu, vv = np.meshgrid(offsets, offsets, indexing="ij")
    uu, vv = uu.ravel(), vv.ravel()
    pts, normals = [], []
    for axis in range(3):
        for sign in (-1, 1):
            shifted = np.roll(pad, -sign, axis=axis)[1:-1, 1:-1, 1:-1]
            ijk = np.argwhere(occ & ~shifted)
            if ijk.size == 0:
                continue
            centre = origin + (ijk + 0.5) * h
            centre[:, axis] += sign * h / 2
            others = [a for a in range(3) if a != axis]
            face = np.repeat(centre, uu.size, axis=0)
            face[:, others[0]] += np.tile(uu, len(ijk)) * h
            face[:, others[1]] += np.tile(vv, len(ijk)) * h
            normal = np.zeros((len(face), 3))
            normal[:, axis] = sign
            pts.append(face)
            normals.append(normal)
    return np.concatenate(pts).astype(np.float32), np.concatenate(normals).astype(np.float32)


def sample_surface(occ, origin, h: float, n: int, seed: int = 0, with_base: bool = True
                   ) -> np.ndarray:
    """n points on the exposed faces (+ the footprint at stage height)."""
    rng = np.random.default_rng(seed)
    pts, _ = exposed_faces(occ, origin, h, samples_per_face=2)
    if with_base:
        ij = np.argwhere(occ[:, :, 0])
        base = np.column_stack([origin[0] + (ij[:, 0] + 0.5) * h, origin[1] + (ij[:, 1] + 0.5) * h,
                                np.full(len(ij), origin[2])])
        pts = np.concatenate([pts, base.astype(np.float32)])
    return pts[rng.choice(len(pts), n, replace=len(pts) < n)]
