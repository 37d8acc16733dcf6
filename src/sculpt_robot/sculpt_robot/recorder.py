"""Episodes as the loop records them, without ROS: one rosbag2 directory per episode under a
record directory (sculpt_robot.bag holds the format and its crash safety).

    recorder = EpisodeRecorder(record_dir)        # repairs episodes a killed recorder left
    recorder.start("x", goal_msg, now_ns)         # <record_dir>/x_<date>_<time>[_<k>]
                                                  # (goal_msg None: recorder.goal() later)
    recorder.state(camera_msgs, fused_msg, now_ns)   # one state: its camera clouds + fused cloud
    recorder.grasp(grasp_msg, now_ns)             # after each executed grasp
    recorder.goal(goal_msg, now_ns)               # a goal known only at the end (teaching)
    recorder.close()
"""
from __future__ import annotations

import re
from datetime import datetime
from pathlib import Path
from typing import Callable

from .bag import FUSED_TOPIC, GOAL_TOPIC, GRASP_TOPIC, EpisodeWriter, is_finished, repair_episode


def repair_unfinished(record_dir: Path, log: Callable[[str], None] = print) -> list[Path]:
    """Finish every episode under record_dir that a killed recorder left unfinished."""
    repaired = []
    if not record_dir.is_dir():
        return repaired
    for path in sorted(record_dir.iterdir()):
        if path.is_dir() and not path.name.endswith(".unfinished") \
                and not is_finished(path) and any(path.glob("*.mcap")):
            try:
                kept = repair_episode(path)
                log(f"repaired unfinished episode {path} ({kept} messages; original kept as "
                    f"{path.name}.unfinished)")
                repaired.append(path)
            except Exception as exc:        # one damaged episode must not stop the others
                log(f"could not repair episode {path}: {exc}")
    return repaired


class EpisodeRecorder:
    def __init__(self, record_dir: str | Path, log: Callable[[str], None] = print):
        self.record_dir = Path(record_dir)
        self.writer: EpisodeWriter | None = None
        self.path: Path | None = None
        repair_unfinished(self.record_dir, log)

    def start(self, name: str, goal_msg, stamp_ns: int) -> Path:
        self.close()
        name = re.sub(r"[^a-z0-9_]+", "_", name.strip().lower()).strip("_") or "goal"
        base = f"{name}_{datetime.now().strftime('%Y%m%d_%H%M%S')}"
        path, k = self.record_dir / base, 1
        while path.exists():                 # two episodes in one second: never overwrite
            k += 1
            path = self.record_dir / f"{base}_{k}"
        self.record_dir.mkdir(parents=True, exist_ok=True)
        self.writer, self.path = EpisodeWriter(path), path
        if goal_msg is not None:
            self.writer.write(GOAL_TOPIC, goal_msg, stamp_ns)
        return path

    def goal(self, goal_msg, stamp_ns: int) -> None:
        if self.writer is not None:
            self.writer.write(GOAL_TOPIC, goal_msg, stamp_ns)

    def state(self, camera_msgs: dict, fused_msg, stamp_ns: int) -> None:
        """{topic: PointCloud2} of the cameras behind this state, and the fused cloud."""
        if self.writer is None:
            return
        for topic, msg in camera_msgs.items():
            self.writer.write(topic, msg, stamp_ns)
        self.writer.write(FUSED_TOPIC, fused_msg, stamp_ns)

    def grasp(self, grasp_msg, stamp_ns: int) -> None:
        if self.writer is not None:
            self.writer.write(GRASP_TOPIC, grasp_msg, stamp_ns)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None
