"""Rigid transforms as 4x4 matrices (e.g. base <- camera), from config in either form (numpy only)."""
from __future__ import annotations

import numpy as np


def quaternion_to_matrix(q_xyzw) -> np.ndarray:
    q = np.asarray(q_xyzw, dtype=np.float64)
    if q.shape != (4,) or not np.isfinite(q).all() or np.linalg.norm(q) < 1e-9:
        raise ValueError(f"a quaternion is 4 finite values (x, y, z, w), not all zero; got "
                         f"{q.tolist()}")
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quaternion(rot: np.ndarray) -> np.ndarray:
    """3x3 rotation -> (x, y, z, w) with w >= 0, from the largest of the four candidates
    (Shepperd's method: exact for half turns, where w = 0 and the off-diagonal signs matter)."""
    m = np.asarray(rot, dtype=np.float64)
    t = np.trace(m)
    if t > max(m[0, 0], m[1, 1], m[2, 2]):
        w = np.sqrt(1 + t) / 2
        q = np.array([(m[2, 1] - m[1, 2]) / (4 * w), (m[0, 2] - m[2, 0]) / (4 * w),
                      (m[1, 0] - m[0, 1]) / (4 * w), w])
    else:
        i = int(np.argmax([m[0, 0], m[1, 1], m[2, 2]]))
        j, k = (i + 1) % 3, (i + 2) % 3
        v = np.sqrt(max(0.0, 1 + m[i, i] - m[j, j] - m[k, k])) / 2
        q = np.empty(4)
        q[i] = v
        q[j] = (m[j, i] + m[i, j]) / (4 * v)
        q[k] = (m[k, i] + m[i, k]) / (4 * v)
        q[3] = (m[k, j] - m[j, k]) / (4 * v)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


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
        if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-4) or np.linalg.det(rot) < 0:
            raise ValueError("extrinsics matrix rotation part is not a rotation (orthonormal, "
                             "determinant +1)")
        return t
    if "position" in entry and "orientation" in entry:
        return make_transform(entry["position"], entry["orientation"])
    raise ValueError("extrinsics need 'matrix' (4x4) or 'position' + 'orientation' (xyzw)")


def apply(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Transform (N, 3) points; keeps float32 in and out."""
    rot = transform[:3, :3].astype(points.dtype)
    return points @ rot.T + transform[:3, 3].astype(points.dtype)
