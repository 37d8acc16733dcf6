"""Clay simulators behind one interface: ``make_clay(backend, cell)``.

Both backends offer reset(seed), grasp(5-vector), volume, surface() and surface_cloud(n).
"""
from __future__ import annotations

from sculpt_msgs_py.cell_config import CellConfig


def make_clay(backend: str, cell: CellConfig, seed: int = 0, **options):
    if backend == "voxel":
        from .voxel import VoxelClay, VoxelConfig
        return VoxelClay(cell, VoxelConfig(**options), seed=seed)
    if backend == "mpm":
        from .mpm import MpmClay  # needs the optional dependency taichi
        return MpmClay(cell, seed=seed, **options)
    raise ValueError(f"unknown clay backend {backend!r} (voxel or mpm)")
