"""The cell's TF tree, computed without ROS: what the cell publishes on /tf_static.

The calibration (cell.yaml or sculpt-calibrate's extrinsics file) gives base <- optical frame
for each camera, the frame its cloud is stamped in. realsense-ros owns the chain from
``camN_link`` to that optical frame (sculpt_core.realsense), so the cell publishes exactly one
transform per camera, base -> camN_link, chosen so that base -> camN_link -> ... -> optical
equals the calibration; never a second parent for a frame realsense-ros publishes. The arm's
description (franka_description) roots at ``<arm_id>_link0``: when that is not the base frame,
an identity base -> <arm_id>_link0 ties the arm to the cell.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import realsense
from .cell_config import CellConfig

FINGERTIP_FRAME = "sculpt_fingertips"   # the fingertip midpoint, closing axis along its x


@dataclass(frozen=True)
class Transform:
    parent: str
    child: str
    matrix: np.ndarray          # parent <- child, 4x4


def compose(chain: list[Transform], parent: str, child: str) -> np.ndarray:
    """parent <- child through a tree given as edges (each child has one parent); KeyError
    naming the frame where the chain breaks."""
    up = {t.child: t for t in chain}
    out, frame = np.eye(4), child
    while frame != parent:
        if frame not in up:
            raise KeyError(f"no transform from {parent!r} to {child!r}: {frame!r} has no parent")
        out = up[frame].matrix @ out
        frame = up[frame].parent
    return out


def link_from_optical(camera_name: str, optical_frame_id: str,
                      heard: list[Transform] = ()) -> np.ndarray:
    """camN_link <- the camera's optical frame: from the camera's own /tf_static (``heard``)
    when it has the chain, else from realsense-ros' fixed depth-stream convention."""
    link = realsense.link_frame(camera_name)
    try:
        return compose(list(heard), link, optical_frame_id)
    except KeyError:
        pass
    stream = realsense.stream_of(optical_frame_id, camera_name)
    chain = [Transform(*edge) for edge in realsense.device_chain(camera_name, stream)]
    return compose(chain, link, optical_frame_id)


def cell_transforms(cell: CellConfig, arm_id: str = "", heard: list[Transform] = (),
                    pending: list | None = None) -> list[Transform]:
    """The static transforms the cell publishes: base -> camN_link per camera (and base ->
    <arm_id>_link0 when that frame is not the base). ``heard``: the cameras' own transforms
    (their /tf_static), for streams whose chain only the device knows; a camera whose chain is
    not known yet raises ValueError, or with a ``pending`` list is left out and named there."""
    out = []
    for cam in cell.cameras:
        try:
            link_opt = link_from_optical(cam.name, cam.frame_id, heard)
        except ValueError as exc:
            if pending is None:
                raise
            pending.append(f"{cam.name}: {exc}")
            continue
        out.append(Transform(cell.base_frame, realsense.link_frame(cam.name),
                             cam.base_from_camera @ np.linalg.inv(link_opt)))
    root = f"{arm_id}_link0" if arm_id else ""
    if root and root != cell.base_frame:
        out.append(Transform(cell.base_frame, root, np.eye(4)))
    return out


def realsense_transforms(cell: CellConfig) -> list[Transform]:
    """What four realsense-ros D415s publish for the cell's depth streams (the simulated cell
    publishes these as the cameras would)."""
    out = []
    for cam in cell.cameras:
        stream = realsense.stream_of(cam.frame_id, cam.name)
        out += [Transform(*edge) for edge in realsense.device_chain(cam.name, stream)]
    return out


def fingertip_transform(cell: CellConfig, x: float, y: float, z: float, yaw: float
                        ) -> Transform:
    """base -> the fingertip midpoint at a measured hand pose (closing axis = its x)."""
    c, s = np.cos(yaw), np.sin(yaw)
    m = np.eye(4)
    m[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    m[:3, 3] = (x, y, z)
    return Transform(cell.base_frame, FINGERTIP_FRAME, m)
