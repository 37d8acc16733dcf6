"""Rigid transforms as 4x4 matrices (e.g. base <- camera), from config in either form (numpy only)."""
from __future__ import annotations

import numpy as np


def quaternion_to_matrix(q_xyzw) -> np.ndarray:
    x, y, z, w = np.asarray(q_xyzw, dtype=np.float64) / np.linalg.norm(q_xyzw)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quaternion(rot: np.ndarray) -> np.ndarray:
    """3x3 rotation -> (x, y, z, w), w >= 0."""
    m = np.asarray(rot, dtype=np.float64)
    w = np.sqrt(max(0.0, 1 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = np.sqrt(max(0.0, 1 + m[0, 0] - m[1, 1] - m[2, 2])) / 2
    y = np.sqrt(max(0.0, 1 - m[0, 0] + m[1, 1] - m[2, 2])) / 2
    z = np.sqrt(max(0.0, 1 - m[0, 0] - m[1, 1] + m[2, 2])) / 2
    x = np.copysign(x, m[2, 1] - m[1, 2])
    y = np.copysign(y, m[0, 2] - m[2, 0])
    z = np.copysign(z, m[1, 0] - m[0, 1])
    return np.array([x, y, z, w])


def make_transform(position, quaternion_xyzw) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = quaternion_to_matrix(quaternion_xyzw)
    t[:3, 3] = position
    return t


def transform_from_config(entry: dict) -> np.ndarray:
    """``{matrix: 4x4}`` or ``{position: [x,y,z], orientation: [qx,qy,qz,qw]}`` -> 4x4."""
    if "matrix" in entry:
        t = np.asarray(entry["matrix"], dtype=np.float64)
        if t.shape != (4, 4) or not np.allclose(t[3], [0, 0, 0, 1]):
            raise ValueError(f"extrinsics matrix must be a 4x4 rigid transform, got {t.tolist()}")
        rot = t[:3, :3]
        if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-4):
            raise ValueError("extrinsics matrix rotation part is not orthonormal")
        return t
    if "position" in entry and "orientation" in entry:
        return make_transform(entry["position"], entry["orientation"])
    raise ValueError("extrinsics need 'matrix' (4x4) or 'position' + 'orientation' (xyzw)")


def apply(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Transform (N, 3) points; keeps float32 in and out."""
    rot = transform[:3, :3].astype(points.dtype)
    return points @ rot.T + transform[:3, 3].astype(points.dtype)
