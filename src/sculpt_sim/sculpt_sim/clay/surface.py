"""The surface of a particle clay: what cameras see of it and the ground-truth observation.

Particles sit ~one spacing apart, so a grid of cells they fall in is only partly filled (the
first MPM observation put 72 % of its points inside the clay). Here the clay is the solid the
particles fill: every cell within ``fill`` spacings of a particle (wide enough to bridge the
gaps of a stretched lattice), cavities filled, then eroded back so the faces lie where a fresh
block's faces are (OFFSET). The bottom rests on the stage and is never eroded.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from sculpt_core.cell_config import CellConfig

from .voxel import exposed_faces

CELL = 0.0015          # m, grid of the solid
FILL = 1.15            # spacings: the dilation that closes the gaps between particles
# Spacings from the outermost particles to the surface. Half a spacing on a perfect lattice;
# the fresh block's jittered particles (+-0.25 spacing) put it at 0.15 (measured: a block
# 80 x 80 x 50 mm comes out 79.5 x 79.5 x 49.5 mm; 0.5 spacing made it 82.5 x 82.5 x 51).
OFFSET = 0.15


@dataclass
class ParticleSurface:
    occ: np.ndarray        # (X, Y, Z) solid cells, bottom layer on the stage
    origin: np.ndarray     # corner of cell (0, 0, 0); origin z = stage top
    h: float

    def faces(self, samples_per_face: int = 2):
        """Points and outward normals on the exposed faces (the stage face excluded)."""
        return exposed_faces(self.occ, self.origin, self.h, samples_per_face)

    def cloud(self, cell: CellConfig, n: int, seed: int = 0, with_base: bool = True
              ) -> np.ndarray:
        """n points as perception makes them: the visible surface, the base plane it adds
        under the footprint, farthest-point sampled."""
        from sculpt_perception.fusion import FusionConfig, base_plane_points, downsample
        fusion = FusionConfig.from_cell(cell)
        pts, _ = self.faces(samples_per_face=2)
        if with_base and fusion.base_plane.enabled:
            z = fusion.base_plane.z if fusion.base_plane.z is not None else self.origin[2]
            pts = np.concatenate([pts, base_plane_points(pts, fusion.base_plane, z)])
        rng = np.random.default_rng(seed)
        idx, _ = downsample(pts, replace(fusion.downsample, points=n), rng)
        return pts[idx].astype(np.float32)


def particle_surface(positions: np.ndarray, spacing: float, stage_top: float,
                     h: float = CELL, fill: float = FILL, offset: float = OFFSET
                     ) -> ParticleSurface:
    positions = positions[positions[:, 2] >= stage_top]    # fusion crops under the top away
    r_fill, r_true = fill * spacing, offset * spacing
    margin = r_fill + 3 * h
    lo = positions.min(axis=0) - margin
    lo[2] = stage_top
    hi = positions.max(axis=0) + margin
    shape = tuple(int(k) for k in np.ceil((hi - lo) / h))
    ijk = np.clip(np.floor((positions - lo) / h).astype(int), 0, np.array(shape) - 1)
    marks = np.zeros(shape, bool)
    marks[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
    solid = ndimage.distance_transform_edt(~marks, sampling=h) <= r_fill
    solid = ndimage.binary_fill_holes(solid)
    # Erode from the sides and top only: the stage is solid below the bottom layer.
    below = np.concatenate([np.ones(shape[:2] + (1,), bool), solid], axis=2)
    depth = ndimage.distance_transform_edt(below, sampling=h)[:, :, 1:]
    return ParticleSurface(depth > r_fill - r_true, lo, h)
