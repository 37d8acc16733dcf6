"""sculpt_msgs/Grasp <-> 5-vector [x, y, z, yaw, width] (the convention: conventions.py)."""
from __future__ import annotations

import numpy as np
from sculpt_msgs.msg import Grasp

from sculpt_core.conventions import wrap_yaw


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
