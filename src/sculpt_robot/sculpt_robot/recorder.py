"""Episodes as the loop records them, without ROS: one rosbag2 directory per episode under a
record directory (sculpt_robot.bag holds the format and its crash safety).

    recorder = EpisodeRecorder(record_dir)        # repairs episodes a killed recorder left
    recorder.start("x", goal_msg, now_ns)         # <record_dir>/x_<date>_<time>[_<k>]
                                                  # (goal_msg None: recorder.goal() later)
    recorder.state(camera_msgs, fused_msg, now_ns)   # one state: its camera clouds + fused cloud
    recorder.grasp(grasp_msg, now_ns)             # after each executed grasp
    recorder.goal(goal_msg, now_ns)               # a goal known only at the end (teaching)
    recorder.context(topic, msg, now_ns)          # /tf, /diagnostics while an episode runs
    recorder.latched(topic, key, msg)             # /tf_static: kept, written into each episode
    recorder.close()

Writes come from several callback threads (the episode's, the context subscriptions'): one lock.
"""
from __future__ import annotations

import re
import threading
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
        self.lock = threading.RLock()
        self._latched: dict = {}             # (topic, key) -> (msg, stamp_ns)
        repair_unfinished(self.record_dir, log)

    def start(self, name: str, goal_msg, stamp_ns: int) -> Path:
        with self.lock:
            return self._start(name, goal_msg, stamp_ns)

    def _start(self, name: str, goal_msg, stamp_ns: int) -> Path:
        self.close()
        name = re.sub(r"[^a-z0-9_]+", "_", name.strip().lower()).strip("_") or "goal"
        base = f"{name}_{datetime.now().strftime('%Y%m%d_%H%M%S')}"
        path, k = self.record_dir / base, 1
        while path.exists():                 # two episodes in one second: never overwrite
            k += 1
            path = self.record_dir / f"{base}_{k}"
        self.record_dir.mkdir(parents=True, exist_ok=True)
        self.writer, self.path = EpisodeWriter(path), path
        for (topic, _), (msg, latched_ns) in self._latched.items():
            self.writer.write(topic, msg, min(latched_ns, stamp_ns))
        if goal_msg is not None:
            self.writer.write(GOAL_TOPIC, goal_msg, stamp_ns)
        return path

    def goal(self, goal_msg, stamp_ns: int) -> None:
        self.context(GOAL_TOPIC, goal_msg, stamp_ns)

    def context(self, topic: str, msg, stamp_ns: int) -> None:
        with self.lock:
            if self.writer is not None:
                self.writer.write(topic, msg, stamp_ns)

    def latched(self, topic: str, key, msg, stamp_ns: int) -> None:
        """A latched message (one per publisher on /tf_static): written now if an episode is
        open, and at the start of every later one."""
        with self.lock:
            self._latched[(topic, key)] = (msg, stamp_ns)
            if self.writer is not None:
                self.writer.write(topic, msg, stamp_ns)

    def state(self, camera_msgs: dict, fused_msg, stamp_ns: int) -> None:
        """{topic: PointCloud2} of the cameras behind this state, and the fused cloud."""
        with self.lock:
            if self.writer is None:
                return
            for topic, msg in camera_msgs.items():
                self.writer.write(topic, msg, stamp_ns)
            self.writer.write(FUSED_TOPIC, fused_msg, stamp_ns)

    def grasp(self, grasp_msg, stamp_ns: int) -> None:
        self.context(GRASP_TOPIC, grasp_msg, stamp_ns)

    def close(self) -> None:
        with self.lock:
            if self.writer is not None:
                self.writer.close()
                self.writer = None
