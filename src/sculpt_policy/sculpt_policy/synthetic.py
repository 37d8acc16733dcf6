"""Synthetic request clouds (warm-up, benchmarks, load tests) of the size perception hands the
policy: the cell's clay block on its stage as the state, and a longer, narrower block of about
the same volume as the goal, with a little noise (no simulator needed)."""
from __future__ import annotations

import numpy as np

from sculpt_core.cell_config import CellConfig, load_cell


def block_cloud(size, centre_xy, bottom_z: float, n: int, rng, noise: float = 0.001
                ) -> np.ndarray:
    """n points on the surface of a box standing on z = bottom_z (top, sides and base)."""
    size = np.asarray(size, np.float64)
    faces = np.array([size[0] * size[1]] * 2 + [size[0] * size[2]] * 2 + [size[1] * size[2]] * 2)
    face = rng.choice(6, n, p=faces / faces.sum())
    p = rng.uniform(-0.5, 0.5, (n, 3)) * size
    normal_axis = np.array([2, 1, 0])[face // 2]        # faces: z-, z+, y-, y+, x-, x+
    p[np.arange(n), normal_axis] = np.where(face % 2, 0.5, -0.5) * size[normal_axis]
    p += [centre_xy[0], centre_xy[1], bottom_z + size[2] / 2]
    p += rng.normal(0, noise, p.shape)
    p[:, 2] = np.maximum(p[:, 2], bottom_z)            # nothing below the stage top
    return p.astype(np.float32)


def synthetic_clouds(seed: int = 0, cell: CellConfig | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(state, goal), each (fusion.downsample.points, 3) float32 in the base frame."""
    cell = cell or load_cell()
    n = cell.fusion.downsample.points
    rng = np.random.default_rng(seed)
    size = np.asarray(cell.clay.size, np.float64)
    top = cell.stage.top_z
    state = block_cloud(size, cell.stage.centre, top, n, rng)
    goal = block_cloud(size * [1.6, 0.6, 1.04], cell.stage.centre, top, n, rng)
    return state, goal
