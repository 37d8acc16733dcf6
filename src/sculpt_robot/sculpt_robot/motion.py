"""Grasp primitive: from a 5-DoF Grasp to a checked motion plan (no ROS).

observation pose -> above the grasp at a clearance with the yaw applied -> descend to z ->
squeeze to width (force-limited on a real gripper) -> hold -> release to full opening ->
retreat -> observation pose (so the cameras see the clay unoccluded).

A grasp outside the workspace limits is rejected with the limit it breaks, never clamped.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sculpt_msgs_py.grasp import wrap_yaw

PHASES = ("approach", "descend", "squeeze", "hold", "release", "retreat")


class GraspRejected(ValueError):
    """The grasp breaks a workspace limit (the message names it)."""


@dataclass(frozen=True)
class Limits:
    x: tuple
    y: tuple
    z: tuple
    width: tuple
    yaw: tuple
    clearance: float
    max_speed: float
    max_gripper_speed: float
    hold_time: float
    force: float
    max_opening: float
    observation_pose: tuple       # x, y, z of the fingertip midpoint while the cameras look

    @classmethod
    def from_cell(cls, raw: dict) -> "Limits":
        w = raw["workspace"]
        return cls(x=tuple(w["x"]), y=tuple(w["y"]), z=tuple(w["z"]), width=tuple(w["width"]),
                   yaw=tuple(w["yaw"]), clearance=float(w["clearance"]),
                   max_speed=float(w["max_speed"]),
                   max_gripper_speed=float(w["max_gripper_speed"]),
                   hold_time=float(w["hold_time"]), force=float(w["force"]),
                   max_opening=float(raw["gripper"]["max_opening"]),
                   observation_pose=tuple(raw["observation_pose"]))


@dataclass(frozen=True)
class Step:
    phase: str
    command: str            # "move" | "fingers" | "grasp" | "wait"
    pose: tuple = ()        # x, y, z, yaw for "move"
    width: float = 0.0      # fingertip distance for "fingers" / "grasp"
    speed: float = 0.0
    force: float = 0.0
    duration: float = 0.0   # for "wait"


# A policy whose normaliser spans the workspace lands on its edge up to float rounding
# (0.6800000000000002); a micrometre/microradian is no motion anyone can see.
LIMIT_TOLERANCE = 1e-6


def check_grasp(grasp, limits: Limits) -> np.ndarray:
    """The grasp as a 5-vector with yaw wrapped, or GraspRejected naming the broken limit."""
    g = np.asarray(grasp, dtype=np.float64).reshape(-1)
    if g.size != 5:
        raise GraspRejected(f"a grasp has 5 values (x, y, z, yaw, width), got {g.size}")
    if not np.isfinite(g).all():
        raise GraspRejected(f"grasp has non-finite values: {g.tolist()}")
    g[3] = wrap_yaw(g[3])
    for i, name in enumerate(("x", "y", "z", "yaw", "width")):
        lo, hi = getattr(limits, name)
        if not lo - LIMIT_TOLERANCE <= g[i] <= hi + LIMIT_TOLERANCE:
            unit = "rad" if name == "yaw" else "m"
            raise GraspRejected(f"grasp {name}={g[i]:.4f} {unit} outside the workspace limit "
                                f"[{lo:.4f}, {hi:.4f}]")
    return g


def safe_height(limits: Limits) -> float:
    """Above any grasp's approach height: from here the hand moves sideways without the clay."""
    return limits.z[1] + limits.clearance


def plan_grasp(grasp, limits: Limits, speed_scale: float = 1.0,
               start_pose=None) -> list[Step]:
    """The checked plan for one squeeze. speed_scale in (0, 1] (0 means 1).

    ``start_pose`` (x, y, z, yaw): where the hand is now. Below the safe height (a driver
    restarted after dying mid-squeeze) the plan first opens the fingers and lifts straight up,
    so it never drags the fingers sideways through the clay.
    """
    if speed_scale == 0:
        speed_scale = 1.0
    if not (0 < speed_scale <= 1) or not math.isfinite(speed_scale):
        raise GraspRejected(f"speed_scale={speed_scale} outside (0, 1]")
    x, y, z, yaw, width = check_grasp(grasp, limits)
    v = limits.max_speed * speed_scale
    vg = limits.max_gripper_speed * speed_scale
    above = (x, y, z + limits.clearance, yaw)
    ox, oy, oz = limits.observation_pose
    lift = []
    if start_pose is not None and start_pose[2] < safe_height(limits) - 1e-4:
        sx, sy, _, syaw = start_pose
        lift = [Step("approach", "fingers", width=limits.max_opening, speed=vg),
                Step("approach", "move", pose=(sx, sy, safe_height(limits), syaw), speed=v * 0.5)]
    return lift + [
        Step("approach", "fingers", width=limits.max_opening, speed=vg),
        Step("approach", "move", pose=above, speed=v),
        Step("descend", "move", pose=(x, y, z, yaw), speed=v * 0.5),
        Step("squeeze", "grasp", width=width, speed=vg, force=limits.force),
        Step("hold", "wait", duration=limits.hold_time),
        Step("release", "fingers", width=limits.max_opening, speed=vg),
        Step("retreat", "move", pose=above, speed=v * 0.5),
        Step("retreat", "move", pose=(ox, oy, oz, 0.0), speed=v),
    ]


def release_plan(pose, limits: Limits) -> list[Step]:
    """Free the clay from wherever the hand is: open the fingers, then lift straight up by the
    clearance (slowly; no sideways motion). What an e-stop does after stopping."""
    x, y, z, yaw = pose
    return [Step("release", "fingers", width=limits.max_opening,
                 speed=limits.max_gripper_speed),
            Step("retreat", "move", pose=(x, y, z + limits.clearance, yaw),
                 speed=limits.max_speed * 0.5)]


def abort_plan(pose, limits: Limits) -> list[Step]:
    """Safe abort from wherever the hand is: release, then back to the observation pose."""
    ox, oy, oz = limits.observation_pose
    return release_plan(pose, limits) + [
        Step("retreat", "move", pose=(ox, oy, oz, 0.0), speed=limits.max_speed)]
