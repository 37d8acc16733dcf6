"""Grasp primitive: from a 5-DoF grasp to a checked motion plan (no ROS).

observation pose -> above the grasp at a clearance with the yaw applied -> descend to z
(guarded: contact stops it) -> squeeze to width -> hold -> release to full opening -> retreat
-> observation pose (so the cameras see the clay unoccluded).

A plan is a list of typed steps (``Move``, ``SetWidth``, ``Wait``) that the plan executor
runs on an arm port (sculpt_core.arm); each carries its ``phase`` for feedback only. A grasp
outside the workspace limits is rejected with the limit it breaks, never clamped (the limits
and speeds: the cell config's ``workspace``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .arm import HandPose
from .cell_config import CellConfig, GraspRejected  # noqa: F401 (re-exported)

PHASES = ("approach", "descend", "squeeze", "hold", "release", "retreat")


@dataclass(frozen=True)
class Move:
    phase: str
    pose: HandPose
    speed: float              # m/s, Cartesian
    guarded: bool = False     # a contact on the way stops the move (descents)


@dataclass(frozen=True)
class SetWidth:
    phase: str
    width: float              # fingertip distance (m)
    speed: float              # m/s, fingers
    squeeze: bool = False     # the fingers close on the clay (reported after it ran)


@dataclass(frozen=True)
class Wait:
    phase: str
    duration: float           # s


Step = Move | SetWidth | Wait


def check_grasp(grasp, cell: CellConfig) -> np.ndarray:
    """The grasp as a 5-vector with yaw wrapped, or GraspRejected naming the broken limit."""
    return cell.workspace.check_grasp(grasp)


def safe_height(cell: CellConfig) -> float:
    """Above any grasp's approach height: from here the hand moves sideways without the clay."""
    return cell.workspace.z[1] + cell.workspace.clearance


def observation_pose(cell: CellConfig) -> HandPose:
    return HandPose.of(cell.observation_pose_with_yaw)


def plan_grasp(grasp, cell: CellConfig, speed_scale: float = 1.0,
               start_pose: HandPose | None = None) -> list[Step]:
    """The checked plan for one squeeze. speed_scale in (0, 1] (0 means 1).

    ``start_pose``: where the hand is now. Below the safe height (a driver restarted after
    dying mid-squeeze) the plan first opens the fingers and lifts straight up, so it never
    drags the fingers sideways through the clay.
    """
    if speed_scale == 0:
        speed_scale = 1.0
    if not (0 < speed_scale <= 1) or not math.isfinite(speed_scale):
        raise GraspRejected(f"speed_scale={speed_scale} outside (0, 1]")
    w, opening = cell.workspace, cell.gripper.max_opening
    x, y, z, yaw, width = check_grasp(grasp, cell)
    v = w.max_speed * speed_scale
    vg = w.max_gripper_speed * speed_scale
    above = HandPose(x, y, z + w.clearance, yaw)
    lift = []
    if start_pose is not None and start_pose.z < safe_height(cell) - 1e-4:
        lift = [SetWidth("approach", opening, vg),
                Move("approach", HandPose(start_pose.x, start_pose.y, safe_height(cell),
                                          start_pose.yaw), v * 0.5)]
    return lift + [
        SetWidth("approach", opening, vg),
        Move("approach", above, v),
        Move("descend", HandPose(x, y, z, yaw), v * 0.5, guarded=True),
        SetWidth("squeeze", width, vg, squeeze=True),
        Wait("hold", w.hold_time),
        SetWidth("release", opening, vg),
        Move("retreat", above, v * 0.5),
        Move("retreat", observation_pose(cell), v),
    ]


def release_plan(pose: HandPose, cell: CellConfig) -> list[Step]:
    """Free the clay from wherever the hand is: open the fingers, then lift straight up by the
    clearance (slowly; no sideways motion, the yaw kept). What an e-stop does after stopping."""
    w = cell.workspace
    return [SetWidth("release", cell.gripper.max_opening, w.max_gripper_speed),
            Move("retreat", HandPose(pose.x, pose.y, pose.z + w.clearance, pose.yaw),
                 w.max_speed * 0.5)]


def abort_plan(pose: HandPose, cell: CellConfig) -> list[Step]:
    """Safe abort from wherever the hand is: release, then back to the observation pose."""
    return release_plan(pose, cell) + [
        Move("retreat", observation_pose(cell), cell.workspace.max_speed)]
