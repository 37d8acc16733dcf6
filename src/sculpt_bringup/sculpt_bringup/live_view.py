"""The cell's live view: a web page served by the cell itself (viser: a three.js client shipped
inside the Python wheel, so it works offline in any browser on the lab's network).

No ROS here: ``LiveScene`` takes numpy arrays (base frame, metres) and draws the stage, the
clay (its own colours, else green), the goal (orange), the planned grasps (warm) and the
executed ones (blue) as boxes across their closing axis, each camera as a frustum at its
optical frame, the fingertip frame, and the episode's Chamfer distance per grasp (a plot and
its numbers in the side panel). ``drawn()`` says what the scene holds (for logs and tests).
Why viser: docs/eval/levers.md ("The live view").
"""
from __future__ import annotations

import io
import threading

import numpy as np

from sculpt_core.transforms import matrix_to_quaternion

CLAY, GOAL = (55, 150, 70), (230, 120, 30)
PLANNED, EXECUTED = (255, 200, 0), (230, 0, 200)      # yellow, magenta: unlike all else
PIN = 0.08          # m: each grasp's pin rises this far above it, so clay never hides it


def _wxyz(rotation: np.ndarray) -> tuple:
    x, y, z, w = matrix_to_quaternion(rotation)
    return (float(w), float(x), float(y), float(z))


def _yaw_wxyz(yaw: float) -> tuple:
    return (float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2)))


class LiveScene:
    def __init__(self, cell, host: str = "0.0.0.0", port: int = 8080):
        import viser
        self.cell = cell
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.port = self.server.get_port()
        self.lock = threading.Lock()
        self._grasps: dict[str, list] = {"planned": [], "executed": []}
        self._counts: dict[str, int] = {}
        self._curve: list[tuple[int, float]] = []
        scene, s = self.server.scene, cell.stage
        scene.set_up_direction("+z")
        scene.add_grid("/grid", width=0.6, height=0.6, cell_size=0.05,
                       position=(s.centre[0], s.centre[1], s.top_z - 0.0005))
        scene.add_box("/stage", color=tuple(s.colour), position=(s.centre[0], s.centre[1],
                      s.top_z - 0.01), dimensions=(2 * s.half_size[0], 2 * s.half_size[1],
                                                    0.02))
        scene.add_frame("/base", axes_length=0.1, axes_radius=0.003)
        self.status = self.server.gui.add_markdown("Waiting for the cell ...")
        self.plot = None
        self.server.on_client_connect(self._look_at_the_stage)

    def _look_at_the_stage(self, client) -> None:
        s = self.cell.stage
        client.camera.position = (s.centre[0] + 0.32, s.centre[1] - 0.26, s.top_z + 0.28)
        client.camera.look_at = (s.centre[0], s.centre[1], s.top_z + 0.02)
        client.camera.up_direction = (0.0, 0.0, 1.0)

    def _cloud(self, name, xyz, colours, size):
        xyz = np.asarray(xyz, np.float32).reshape(-1, 3)
        with self.lock:
            self.server.scene.add_point_cloud(name, xyz, colours, point_size=size)
            self._counts[name] = len(xyz)

    def clay(self, xyz, rgb=None) -> None:
        colours = np.asarray(rgb, np.uint8) if rgb is not None and len(rgb) == len(xyz) \
            else CLAY
        self._cloud("/clay", xyz, colours, 0.004)

    def goal(self, xyz) -> None:
        self._cloud("/goal", xyz, GOAL, 0.0025)

    def grasps(self, kind: str, grasps) -> None:
        """kind 'planned' or 'executed'; each grasp [x, y, z, yaw, width]: a flat box across
        the closing axis, as wide as the final width, at the fingertip midpoint (inside the
        clay), and a pin above it topped by a bar as wide and along the same axis."""
        colour = PLANNED if kind == "planned" else EXECUTED
        with self.lock:
            for handle in self._grasps[kind]:
                handle.remove()
            handles = []
            for i, g in enumerate(grasps):
                x, y, z, yaw, width = (float(v) for v in g)
                handles.append(self.server.scene.add_box(
                    f"/{kind}/box{i}", color=colour, dimensions=(max(width, 0.002), 0.04, 0.006),
                    wxyz=_yaw_wxyz(yaw), position=(x, y, z)))
                top = np.array([x, y, z + PIN])
                half = 0.5 * max(width, 0.01) * np.array([np.cos(yaw), np.sin(yaw), 0.0])
                segments = np.array([[[x, y, z], top], [top - half, top + half]], np.float32)
                handles.append(self.server.scene.add_line_segments(
                    f"/{kind}/pin{i}", segments, colour, line_width=4.0))
            self._grasps[kind] = handles
            self._counts[f"/{kind}"] = len(grasps)

    def camera(self, name: str, base_from_optical: np.ndarray) -> None:
        """A camera frustum at its optical frame (viser's frustum looks along its frame's +z,
        the optical axis)."""
        m = self.cell.camera_model
        with self.lock:
            self.server.scene.add_camera_frustum(
                f"/cameras/{name}", fov=float(2 * np.arctan(m.height / 2 / m.fy)),
                aspect=m.width / m.height, scale=0.05, color=(70, 70, 70),
                wxyz=_wxyz(base_from_optical[:3, :3]),
                position=tuple(float(v) for v in base_from_optical[:3, 3]))
            self._counts[f"/cameras/{name}"] = 1

    def fingertips(self, base_from_tcp: np.ndarray) -> None:
        with self.lock:
            self.server.scene.add_frame("/fingertips", axes_length=0.04, axes_radius=0.003,
                                        wxyz=_wxyz(base_from_tcp[:3, :3]),
                                        position=tuple(float(v) for v in base_from_tcp[:3, 3]))
            self._counts["/fingertips"] = 1

    def chamfer(self, grasp_index: int, cd: float, goal_name: str = "") -> None:
        """The episode's CD after each grasp; a grasp index that does not follow the last
        starts a new curve (a new episode)."""
        with self.lock:
            if not self._curve or grasp_index <= self._curve[-1][0]:
                self._curve = []
            self._curve.append((int(grasp_index), float(cd)))
            rows = " · ".join(f"{k}: {v * 1000:.1f} mm" for k, v in self._curve)
            self.status.content = (f"**Episode{' ' + goal_name if goal_name else ''}**, "
                                   f"CD to the goal after each grasp: {rows}")
            image = _curve_png(self._curve)
            if self.plot is None:
                self.plot = self.server.gui.add_image(image, label="CD per grasp")
            else:
                self.plot.image = image
            self._counts["/cd_curve"] = len(self._curve)

    def drawn(self) -> dict:
        with self.lock:
            return dict(self._counts)

    def close(self) -> None:
        self.server.stop()


def _curve_png(curve) -> np.ndarray:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(3.2, 2.0), dpi=80)
    k, cd = zip(*curve)
    ax.plot(k, np.asarray(cd) * 1000, "o-", color="#1964ff")
    ax.set_xlabel("grasp")
    ax.set_ylabel("CD (mm)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    buf.seek(0)
    return (plt.imread(buf)[:, :, :3] * 255).astype(np.uint8)
