"""Grasp primitive: from a 5-DoF Grasp to a checked motion plan (no ROS).

observation pose -> above the grasp at a clearance with the yaw applied -> descend to z ->
squeeze to width (force-limited on a real gripper) -> hold -> release to full opening ->
retreat -> observation pose (so the cameras see the clay unoccluded).

A grasp outside the workspace limits is rejected with the limit it breaks, never clamped
(the limits and speeds: the cell config's ``workspace``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sculpt_msgs_py.cell_config import CellConfig, GraspRejected  # noqa: F401 (re-exported)

PHASES = ("approach", "descend", "squeeze", "hold", "release", "retreat")


@dataclass(frozen=True)
class Step:
    phase: str
    command: str            # "move" | "fingers" | "grasp" | "wait"
    pose: tuple = ()        # x, y, z, yaw for "move"
    width: float = 0.0      # fingertip distance for "fingers" / "grasp"
    speed: float = 0.0
    force: float = 0.0
    duration: float = 0.0   # for "wait"


def check_grasp(grasp, cell: CellConfig) -> np.ndarray:
    """The grasp as a 5-vector with yaw wrapped, or GraspRejected naming the broken limit."""
    return cell.workspace.check_grasp(grasp)


def safe_height(cell: CellConfig) -> float:
    """Above any grasp's approach height: from here the hand moves sideways without the clay."""
    return cell.workspace.z[1] + cell.workspace.clearance


def plan_grasp(grasp, cell: CellConfig, speed_scale: float = 1.0,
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
    w, opening = cell.workspace, cell.gripper.max_opening
    x, y, z, yaw, width = check_grasp(grasp, cell)
    v = w.max_speed * speed_scale
    vg = w.max_gripper_speed * speed_scale
    above = (x, y, z + w.clearance, yaw)
    lift = []
    if start_pose is not None and start_pose[2] < safe_height(cell) - 1e-4:
        sx, sy, _, syaw = start_pose
        lift = [Step("approach", "fingers", width=opening, speed=vg),
                Step("approach", "move", pose=(sx, sy, safe_height(cell), syaw), speed=v * 0.5)]
    return lift + [
        Step("approach", "fingers", width=opening, speed=vg),
        Step("approach", "move", pose=above, speed=v),
        Step("descend", "move", pose=(x, y, z, yaw), speed=v * 0.5),
        Step("squeeze", "grasp", width=width, speed=vg, force=w.force),
        Step("hold", "wait", duration=w.hold_time),
        Step("release", "fingers", width=opening, speed=vg),
        Step("retreat", "move", pose=above, speed=v * 0.5),
        Step("retreat", "move", pose=cell.observation_pose_with_yaw, speed=v),
    ]


def release_plan(pose, cell: CellConfig) -> list[Step]:
    """Free the clay from wherever the hand is: open the fingers, then lift straight up by the
    clearance (slowly; no sideways motion, the yaw kept). What an e-stop does after stopping."""
    w = cell.workspace
    x, y, z, yaw = pose
    return [Step("release", "fingers", width=cell.gripper.max_opening,
                 speed=w.max_gripper_speed),
            Step("retreat", "move", pose=(x, y, z + w.clearance, yaw), speed=w.max_speed * 0.5)]


def abort_plan(pose, cell: CellConfig) -> list[Step]:
    """Safe abort from wherever the hand is: release, then back to the observation pose."""
    return release_plan(pose, cell) + [
        Step("retreat", "move", pose=cell.observation_pose_with_yaw,
             speed=cell.workspace.max_speed)]
