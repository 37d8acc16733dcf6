"""What cell_frames computes (no ROS): the cell's static transforms from the cell config and the
calibrated extrinsics, kept current when sculpt-calibrate rewrites the extrinsics file.

``FramesService.transforms()`` is base -> camN_link per camera (sculpt_core.frames) and, with an
``arm_id``, base -> <arm_id>_link0. ``changed()`` says when the extrinsics file has a new
modification time or size (the node polls it, and reloads on request); a file that does not
load keeps the last good tree and reports why.
"""
from __future__ import annotations

from dataclasses import dataclass

from sculpt_core.cell_config import CellConfigError, load_cell
from sculpt_core.file_watch import FileWatch
from sculpt_core.frames import Transform, cell_transforms
from sculpt_core.paths import config_path
from sculpt_core.realsense import stream_of
from sculpt_core.schema import Text, setting


@dataclass(frozen=True)
class FramesParameters:
    """cell_frames' parameters (config/cell_frames.yaml documents them)."""

    cell_config: str = setting("cell.yaml", description="cameras, their frames and the "
                               "calibrated extrinsics")
    extrinsics_file: Text = setting("", description="refined extrinsics from sculpt-calibrate, "
                                    "watched for changes ('' = the cell's)")
    arm_id: Text = setting("", description="franka_description's arm_id (fr3, fp3, panda): adds "
                          "base -> <arm_id>_link0 when that is not the base frame ('' = none)")
    watch_period: float = setting(1.0, above=0.0, unit="s", description="how often the "
                                  "extrinsics file is checked for a new version")


class FramesService:
    def __init__(self, p: FramesParameters):
        self.p = p
        self.extrinsics_path = str(config_path(p.extrinsics_file)) if p.extrinsics_file else ""
        self.watch = FileWatch(self.extrinsics_path) if self.extrinsics_path else None
        self.heard: dict[str, Transform] = {}      # the cameras' own /tf_static, by child
        self.cell = None
        self.load()

    def load(self) -> str:
        """(Re)read the cell and the extrinsics; raises CellConfigError / ValueError naming the
        problem, keeping the previous tree."""
        version = self.watch.current() if self.watch else None
        present = version is not None       # not written yet: the cell's, until it appears
        cell = load_cell(self.p.cell_config, self.extrinsics_path if present else "")
        for cam in cell.cameras:            # a frame realsense-ros publishes (or ValueError)
            stream_of(cam.frame_id, cam.name)
        self.cell = cell
        if self.watch:
            self.watch.mark(version)
        source = self.extrinsics_path if present else f"{self.p.cell_config} (its extrinsics" + \
            (f"; {self.extrinsics_path} not there yet)" if self.extrinsics_path else ")")
        return f"{len(cell.cameras)} camera frames from {source}"

    def changed(self) -> bool:
        return self.watch is not None and self.watch.changed()

    def hear(self, transforms) -> bool:
        """Transforms another publisher put on /tf_static (realsense-ros' camera chains); True
        when one is new or moved, so the tree is recomputed. Ours are ignored."""
        ours = {t.child for t in self.transforms()}
        new = False
        for t in transforms:
            if t.child in ours:
                continue
            old = self.heard.get(t.child)
            if old is None or old.parent != t.parent or (old.matrix != t.matrix).any():
                self.heard[t.child] = t
                new = True
        return new

    def transforms(self) -> list[Transform]:
        """What is known now; cameras whose chain is not heard yet are in ``pending()``."""
        return cell_transforms(self.cell, self.p.arm_id, list(self.heard.values()), pending=[])

    def pending(self) -> list[str]:
        waiting: list = []
        cell_transforms(self.cell, self.p.arm_id, list(self.heard.values()), pending=waiting)
        return waiting


__all__ = ["CellConfigError", "FramesParameters", "FramesService"]
