"""sculpt_msgs/Grasp <-> 5-vector, and the one definition of the gripper's yaw wrap.

A 5-vector is ``[x, y, z, yaw, width]`` in metres and radians (REP 103). A parallel gripper is
symmetric under a half turn about z, so yaw is wrapped to [-pi/2, pi/2).
"""
from __future__ import annotations

import math

import numpy as np
from sculpt_msgs.msg import Grasp

GRASP_DIMS = ("x", "y", "z", "yaw", "width")


def wrap_yaw(yaw):
    """Wrap yaw (scalar or array, radians) to [-pi/2, pi/2) using the gripper's symmetry."""
    wrapped = (np.asarray(yaw, dtype=np.float64) + math.pi / 2) % math.pi - math.pi / 2
    return float(wrapped) if wrapped.ndim == 0 else wrapped


def grasp_to_vector(grasp: Grasp) -> np.ndarray:
    return np.array([grasp.x, grasp.y, grasp.z, grasp.yaw, grasp.width], dtype=np.float64)


def vector_to_grasp(vector) -> Grasp:
    """5-vector -> Grasp; yaw is wrapped, every value must be finite."""
    v = np.asarray(vector, dtype=np.float64).reshape(-1)
    if v.size != 5:
        raise ValueError(f"a grasp vector has 5 values (x, y, z, yaw, width), got {v.size}")
    if not np.isfinite(v).all():
        raise ValueError(f"grasp vector has non-finite values: {v.tolist()}")
    return Grasp(x=float(v[0]), y=float(v[1]), z=float(v[2]), yaw=wrap_yaw(float(v[3])),
                 width=float(v[4]))


def grasps_to_array(grasps) -> np.ndarray:
    """Sequence of Grasp messages -> (K, 5) array."""
    return np.array([grasp_to_vector(g) for g in grasps], dtype=np.float64).reshape(-1, 5)


def format_grasp(v) -> str:
    v = np.asarray(v, dtype=np.float64)
    return (f"x={v[0]:+.4f} y={v[1]:+.4f} z={v[2]:+.4f} m yaw={math.degrees(v[3]):+6.1f} deg "
            f"width={v[4] * 1000:5.1f} mm")
