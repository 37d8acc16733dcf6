"""Clay simulators behind one interface: ``make_clay(backend, cell)``.

- ``mpm`` (default, the faithful clay): MLS-MPM elasto-plastic clay (taichi), ~1.5 s a grasp.
- ``voxel``: a smoke-test backend only. It conserves volume and is ~50x faster, but its clay
  does not behave like clay (displaced clay goes up and outward, never along the fingers; CD
  to the MPM clay 0.015-0.019 after each grasp of the X plan, more than the goals differ).
  Graph and plumbing tests use it; no figure about sculpting quality comes from it.

Both offer reset(seed, jitter=...), grasp(5-vector), volume, surface() and surface_cloud(n).
"""
from __future__ import annotations

from sculpt_core.cell_config import CellConfig

BACKENDS = ("mpm", "voxel")
DEFAULT_BACKEND = "mpm"


def make_clay(backend: str, cell: CellConfig, seed: int = 0, **options):
    if backend == "voxel":
        from .voxel import VoxelClay, VoxelConfig
        return VoxelClay(cell, VoxelConfig(**options), seed=seed)
    if backend == "mpm":
        from .mpm import MpmClay  # needs the optional dependency taichi
        return MpmClay(cell, seed=seed, **options)
    raise ValueError(f"unknown clay backend {backend!r} ({' or '.join(BACKENDS)})")
