"""realsense-ros 4.x (Jazzy) conventions, written down once: names and the point layout.

A D415 started with ``camera_namespace:=camN camera_name:=camN pointcloud.enable:=true``
publishes ``/camN/camN/depth/color/points`` (sensor_msgs/PointCloud2, sensor-data QoS),
stamped ``camN_depth_optical_frame``; with ``align_depth.enable:=true`` the cloud is in
``camN_color_optical_frame`` instead. The layout: x, y, z float32 at offsets 0, 4, 8, rgb
float32 at 16 (bytes b, g, r, 0), point_step 20. With ``pointcloud.ordered_pc:=true`` the cloud
is organised (height x width of the depth image) and a pixel without depth is (0, 0, 0), not
NaN; unordered (the default) it holds the valid points only.
"""
from __future__ import annotations

import numpy as np

POINT_STEP = 20
XYZ_OFFSETS = (0, 4, 8)
RGB_OFFSET = 16


def points_topic(camera_name: str, camera_namespace: str | None = None) -> str:
    """The cloud topic of a camera launched with these camera_namespace / camera_name."""
    return f"/{camera_namespace or camera_name}/{camera_name}/depth/color/points"


def valid_depth(xyz: np.ndarray) -> np.ndarray:
    """(N,) True where a camera point has depth: finite, and not realsense-ros' (0, 0, 0)."""
    with np.errstate(invalid="ignore", over="ignore"):
        finite = np.isfinite(xyz[:, 0] + xyz[:, 1] + xyz[:, 2])   # NaN/inf propagate
    return finite & np.any(xyz != 0, axis=1)


def optical_frame(camera_name: str, align_depth: bool = False) -> str:
    """The frame the cloud is stamped in: the depth optical frame, or the colour one when
    align_depth is on (the depth image is then reprojected into the colour camera)."""
    return f"{camera_name}_{'color' if align_depth else 'depth'}_optical_frame"


# --- Frames (realsense-ros 4.x, realsense2_camera/src/tfs.cpp and base_realsense_node.h) ------
# With publish_tf (default on) each camera publishes on /tf_static, per enabled stream S:
#   camN_link -> camN_S_frame           the device's extrinsics from the depth stream (the base
#                                       stream of a D4xx) to S: identity for S = depth
#   camN_S_frame -> camN_S_optical_frame  zero translation, rotation RPY(-pi/2, 0, -pi/2)
# So nothing but camN_link is free to parent: the cell publishes base -> camN_link.
LINK_SUFFIX = "_link"
BODY_FROM_OPTICAL_XYZW = (-0.5, 0.5, -0.5, 0.5)   # RPY(-pi/2, 0, -pi/2): optical z forward


def link_frame(camera_name: str) -> str:
    return camera_name + LINK_SUFFIX


def stream_of(optical_frame_id: str, camera_name: str) -> str:
    """'depth' for camN_depth_optical_frame; ValueError if the frame is not this camera's."""
    head, tail = camera_name + "_", "_optical_frame"
    if not (optical_frame_id.startswith(head) and optical_frame_id.endswith(tail)):
        raise ValueError(f"{optical_frame_id!r} is not an optical frame of {camera_name!r} "
                         f"(realsense-ros names them {camera_name}_<stream>_optical_frame)")
    return optical_frame_id[len(head):-len(tail)]


def device_chain(camera_name: str, stream: str = "depth") -> list[tuple[str, str, np.ndarray]]:
    """(parent, child, parent <- child 4x4) that realsense-ros publishes from camN_link to the
    stream's optical frame, where it is known without the device: the depth stream's (its
    frame is camN_link's, the base stream). Other streams' camN_link -> camN_S_frame is a
    factory calibration: ValueError (read it from the camera's /tf_static instead)."""
    from .transforms import make_transform
    if stream != "depth":
        raise ValueError(f"{camera_name}: link -> {stream} frame is the device's own calibration"
                         " (published by realsense-ros on /tf_static)")
    body = f"{camera_name}_{stream}_frame"
    return [(link_frame(camera_name), body, np.eye(4)),
            (body, f"{camera_name}_{stream}_optical_frame",
             make_transform([0.0, 0.0, 0.0], BODY_FROM_OPTICAL_XYZW))]
