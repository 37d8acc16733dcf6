"""``sculpt-calibrate capture``: one averaged cloud per camera, from the cameras' topics.

The averaging (CloudAverager) is plain numpy; ``capture`` is the thin rclpy part: it subscribes
to every camera of the cell with sensor-data QoS, as cloud_fusion does, until each has sent
``frames`` clouds or ``timeout`` seconds have passed.

Output, in ``out``: ``<camera>.npy`` (N, 3) float32 in the camera's optical frame, NaN where no
depth (an organised cloud keeps its H*W pixel order), and ``capture.yaml`` (topics, frame ids,
frames used and their stamps, image size).
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sculpt_core.cell_config import CellConfig
from sculpt_core.paths import config_dir
from sculpt_core.realsense import valid_depth


class CaptureError(RuntimeError):
    """A camera sent nothing, or clouds in the wrong frame (the message names it)."""


@dataclass
class CloudAverager:
    """Averages the clouds of one camera.

    Organised clouds (height > 1): per-pixel mean over the frames where the pixel has depth
    (NaN or (0, 0, 0), realsense-ros' mark, is none); a pixel with depth in fewer than
    ``min_valid_fraction`` of the frames is dropped (NaN): flickering pixels are edge or
    flying pixels. Unorganised clouds cannot be matched point to point: their valid points are
    concatenated.
    """

    min_valid_fraction: float = 0.5
    frames: int = 0
    stamps_ns: list = field(default_factory=list)
    shape: tuple | None = None          # (height, width) of organised clouds
    _sum: np.ndarray | None = None
    _count: np.ndarray | None = None
    _points: list = field(default_factory=list)

    def add(self, xyz: np.ndarray, height: int, width: int, stamp_ns: int = 0) -> None:
        xyz = np.asarray(xyz, np.float32).reshape(-1, 3)
        valid = valid_depth(xyz)
        organised = height > 1
        if self.frames and organised != (self.shape is not None):
            raise CaptureError("the camera switched between organised and unorganised clouds")
        if organised:
            if self.shape is None:
                self.shape = (height, width)
                self._sum = np.zeros((height * width, 3))
                self._count = np.zeros(height * width, np.int32)
            elif self.shape != (height, width):
                raise CaptureError(f"cloud size changed from {self.shape[1]}x{self.shape[0]} "
                                   f"to {width}x{height} during the capture")
            self._sum[valid] += xyz[valid]
            self._count += valid
        else:
            self._points.append(xyz[valid])
        self.frames += 1
        self.stamps_ns.append(int(stamp_ns))

    def result(self) -> np.ndarray:
        """(N, 3) float32: H*W pixels (NaN without depth) or the concatenated points."""
        if self.frames == 0:
            raise CaptureError("no frames to average")
        if self.shape is None:
            return np.concatenate(self._points).astype(np.float32)
        enough = self._count >= max(1, int(np.ceil(self.min_valid_fraction * self.frames)))
        mean = np.full(self._sum.shape, np.nan, np.float32)
        mean[enough] = self._sum[enough] / self._count[enough, None]
        return mean


def capture(cell: CellConfig, out: Path, frames: int = 10, timeout: float = 10.0,
            ros_args=None, log=print) -> dict:
    """Capture ``frames`` clouds of every camera of ``cell`` and save their averages in
    ``out``; returns what capture.yaml holds. CaptureError when a camera sends nothing within
    ``timeout`` or sends clouds in another frame than the cell's."""
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import PointCloud2

    from sculpt_msgs_py.point_cloud2 import decode_points, stamp_to_ns

    averagers = {c.name: CloudAverager() for c in cell.cameras}
    wrong_frame: dict[str, str] = {}
    malformed: dict[str, str] = {}

    def on_cloud(cam, msg):
        avg = averagers[cam.name]
        if avg.frames >= frames or cam.name in wrong_frame:
            return
        if msg.header.frame_id != cam.frame_id:
            wrong_frame[cam.name] = msg.header.frame_id
            return
        try:
            xyz, _ = decode_points(msg, with_rgb=False)
        except ValueError as exc:          # kept for the report if nothing usable comes
            malformed[cam.name] = str(exc)
            return
        try:
            avg.add(xyz, int(msg.height), int(msg.width), stamp_to_ns(msg.header.stamp))
        except CaptureError as exc:
            raise CaptureError(f"{cam.name}: {exc}") from None

    # 5 MB clouds need the shared-memory profile (README: Fast DDS profile), as cloud_fusion.
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE",
                          str(config_dir() / "fastdds_large_data.xml"))
    context = rclpy.Context()
    rclpy.init(args=ros_args, context=context)
    node = rclpy.create_node("sculpt_calibrate_capture", context=context)
    try:
        from rclpy.executors import SingleThreadedExecutor
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        for cam in cell.cameras:
            node.create_subscription(PointCloud2, cam.topic,
                                     lambda msg, cam=cam: on_cloud(cam, msg),
                                     qos_profile_sensor_data)
        log(f"capturing {frames} frames from {len(cell.cameras)} cameras: "
            + ", ".join(c.topic for c in cell.cameras))
        deadline = time.monotonic() + timeout
        # Until every camera has its frames or is known to be in the wrong frame, so one run
        # reports every camera's problem.
        while time.monotonic() < deadline and any(
                a.frames < frames and name not in wrong_frame for name, a in averagers.items()):
            executor.spin_once(timeout_sec=0.1)
        publishers = {c.name: node.count_publishers(c.topic) for c in cell.cameras}
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)

    problems = [f"{name}: clouds on {cell.camera(name).topic} are in frame '{got}', the cell "
                f"expects '{cell.camera(name).frame_id}' (align_depth on, or another "
                "camera_name?)" for name, got in wrong_frame.items()]
    silent = [c for c in cell.cameras if averagers[c.name].frames == 0
              and c.name not in wrong_frame]
    if silent:
        problems.append(f"no cloud within {timeout} s from: " + ", ".join(
            f"{c.name} on {c.topic} ({publishers[c.name]} publishers"
            + (f"; malformed: {malformed[c.name]}" if c.name in malformed else "") + ")"
            for c in silent))
    if problems:
        raise CaptureError("; ".join(problems))

    import yaml
    out.mkdir(parents=True, exist_ok=True)
    summary = {"base_frame": cell.base_frame, "frames_requested": frames, "cameras": {}}
    for cam in cell.cameras:
        avg = averagers[cam.name]
        cloud = avg.result()
        np.save(out / f"{cam.name}.npy", cloud)
        if avg.frames < frames:
            log(f"warning: {cam.name}: only {avg.frames} of {frames} frames within {timeout} s")
        summary["cameras"][cam.name] = {
            "topic": cam.topic, "frame_id": cam.frame_id, "frames": avg.frames,
            "organised": avg.shape is not None,
            "height": avg.shape[0] if avg.shape else 1,
            "width": avg.shape[1] if avg.shape else len(cloud),
            "valid_points": int(np.isfinite(cloud).all(axis=1).sum()),
            "stamps_ns": avg.stamps_ns}
        log(f"{cam.name}: {avg.frames} frames, {summary['cameras'][cam.name]['valid_points']} "
            f"points -> {out / (cam.name + '.npy')}")
    (out / "capture.yaml").write_text(yaml.safe_dump(summary, sort_keys=False))
    return summary
