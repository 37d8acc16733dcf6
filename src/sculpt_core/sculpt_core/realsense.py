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
