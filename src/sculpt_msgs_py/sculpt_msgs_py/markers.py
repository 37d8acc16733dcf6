"""Grasps <-> visualization_msgs/MarkerArray, for RViz and Foxglove: one flat box per grasp
at its fingertip midpoint, across its closing axis and as wide as its final width.

Planned grasps (policy_server, /sculpt/planned_grasps) are warm colours, one per chunk
position; executed grasps (sculpt_loop, /sculpt/executed_grasps) are blue, accumulating over an
episode. Each message replaces the namespace's previous boxes (DELETEALL first).
"""
from __future__ import annotations

import math

from visualization_msgs.msg import Marker, MarkerArray

PLANNED, EXECUTED = "planned_grasps", "executed_grasps"


def grasp_markers(grasps, header, ns: str = PLANNED) -> MarkerArray:
    out = MarkerArray(markers=[Marker(action=Marker.DELETEALL, header=header, ns=ns)])
    for i, (x, y, z, yaw, width) in enumerate(grasps):
        m = Marker(header=header, ns=ns, id=i, type=Marker.CUBE, action=Marker.ADD)
        m.pose.position.x, m.pose.position.y, m.pose.position.z = float(x), float(y), float(z)
        m.pose.orientation.z, m.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        m.scale.x, m.scale.y, m.scale.z = max(float(width), 0.002), 0.04, 0.004
        if ns == EXECUTED:
            m.color.r, m.color.g, m.color.b, m.color.a = 0.1, 0.4, 1.0, 0.6
        else:
            m.color.r, m.color.g, m.color.b, m.color.a = 1.0, min(1.0, 0.3 * i), 0.1, 0.8
        out.markers.append(m)
    return out


def marker_grasps(msg: MarkerArray) -> list[list[float]]:
    """The [x, y, z, yaw, width] of each box (what a viewer draws), DELETEALL skipped."""
    out = []
    for m in msg.markers:
        if m.action != Marker.ADD:
            continue
        yaw = 2 * math.atan2(m.pose.orientation.z, m.pose.orientation.w)
        out.append([m.pose.position.x, m.pose.position.y, m.pose.position.z, yaw, m.scale.x])
    return out
