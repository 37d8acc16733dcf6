"""The grasp conventions every package shares, written once (numpy only, no ROS).

A grasp is the 5-vector ``[x, y, z, yaw, width]`` (REP 103: metres, radians) in the robot base
frame: the fingertip midpoint at the end of the squeeze, the yaw of the fingers' *closing axis*
about +z, and the final fingertip distance. A parallel gripper is symmetric under a half turn
about z, so yaw is wrapped to [-pi/2, pi/2).

A Franka hand closes along its own y axis. At the home orientation (hand pointing down, the
quaternion (x, y, z, w) = (1, 0, 0, 0), i.e. a half turn about base x) that is the base y axis.
The hand's rotation about base z from home, ``rz`` (the authors' dataset stores it in degrees),
therefore puts the closing axis at ``rz + 90 deg``. ``hand_rotation`` / ``hand_quaternion`` map a
closing yaw to the hand, ``yaw_from_hand_quaternion`` reads the closing yaw back from a measured
hand orientation. Two hand orientations, half a turn apart, close along one yaw; at yaw ~ 0 the
wrap switches between them, so a yaw read back from a hand at rest may name the other one.
Motions that start from a known hand (lifts, corrections) use ``nearest_hand_rotation``: the
one of the two nearer the current rotation, never a half turn of the wrist.
"""
from __future__ import annotations

import math

import numpy as np

GRASP_FIELDS = ("x", "y", "z", "yaw", "width")
GRASP_UNITS = ("m", "m", "m", "rad", "m")


def wrap_yaw(yaw):
    """Wrap yaw (scalar or array, radians) to [-pi/2, pi/2) using the gripper's symmetry."""
    wrapped = (np.asarray(yaw, dtype=np.float64) + math.pi / 2) % math.pi - math.pi / 2
    return float(wrapped) if wrapped.ndim == 0 else wrapped


def mean_grasp(rows, weights) -> np.ndarray:
    """Weighted mean of grasp rows (K, >= 4: x, y, z, yaw, ...), the yaw on the gripper's
    half-turn circle (circular mean of twice the yaw): +89 and -89 deg average to 90, not 0."""
    rows = np.asarray(rows, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    out = (w[:, None] * rows).sum(axis=0)
    out[3] = wrap_yaw(0.5 * math.atan2((w * np.sin(2 * rows[:, 3])).sum(),
                                       (w * np.cos(2 * rows[:, 3])).sum()))
    return out


def yaw_difference(a: float, b: float) -> float:
    """How far apart two closing yaws are (rad, [0, pi/2]): the gripper's half-turn symmetry
    makes a and a + pi one grasp."""
    return abs(math.remainder(a - b, math.pi))


def hand_rotation(yaw):
    """Closing-axis yaw -> the hand's rotation about base z from home (rad, [-pi/2, pi/2)).

    The closing axis is at rotation + 90 deg; of the two hand rotations that give one closing
    line, the one nearer home is chosen (a Franka wrist has no full turn to spare).
    """
    return wrap_yaw(np.asarray(yaw, dtype=np.float64) - math.pi / 2)


def yaw_from_hand_rotation(rotation):
    """The hand's rotation about z from home (e.g. the dataset's rz, in rad) -> closing yaw."""
    return wrap_yaw(np.asarray(rotation, dtype=np.float64) + math.pi / 2)


def hand_quaternion(yaw) -> np.ndarray:
    """(x, y, z, w) of a downward hand whose fingers close along ``yaw``: Rz(rotation) * home,
    home = a half turn about base x."""
    return quaternion_of_hand_rotation(float(hand_rotation(yaw)))


# How far from home the wrist may stay turned to keep a motion from turning it half a turn.
MAX_HAND_ROTATION = 3 * math.pi / 4


def nearest_hand_rotation(yaw, current_rotation: float) -> float:
    """Of the two hand rotations closing along ``yaw`` (r and r +- pi), the one nearer the
    hand's current rotation (rad), as long as it stays within MAX_HAND_ROTATION of home (else
    the wrapped one: returning to the observation pose unwinds the wrist)."""
    r = float(hand_rotation(yaw))
    other = r + math.pi if r < 0 else r - math.pi
    def turn(a):
        return abs(math.remainder(a - float(current_rotation), 2 * math.pi))
    return other if turn(other) < turn(r) and abs(other) <= MAX_HAND_ROTATION else r


def quaternion_of_hand_rotation(rotation: float) -> np.ndarray:
    """(x, y, z, w) of the downward hand turned by ``rotation`` about base z from home."""
    return np.array([math.cos(rotation / 2), math.sin(rotation / 2), 0.0, 0.0])


def yaw_from_hand_quaternion(q_xyzw) -> float:
    """Closing yaw of a measured hand orientation: the direction of the hand's y axis in the
    base frame, projected on the xy plane and wrapped (works for any hand orientation)."""
    x, y, z, w = np.asarray(q_xyzw, dtype=np.float64) / np.linalg.norm(q_xyzw)
    hand_y = (2 * (x * y - z * w), 1 - 2 * (x * x + z * z))    # column 1 of R, x and y rows
    return wrap_yaw(math.atan2(hand_y[1], hand_y[0]))


def format_grasp(v) -> str:
    v = np.asarray(v, dtype=np.float64)
    return (f"x={v[0]:+.4f} y={v[1]:+.4f} z={v[2]:+.4f} m yaw={math.degrees(v[3]):+6.1f} deg "
            f"width={v[4] * 1000:5.1f} mm")
