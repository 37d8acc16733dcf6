"""What cloud_fusion knows about each camera stream, without ROS: frames published, taken,
fused, skipped and malformed, the camera's rate, and the diagnostics built from them.

The node does not take every frame: a 640x480 cloud costs ~3 ms to take (deserialise) and ~5 ms
to decode and crop, and four 30 Hz cameras would keep most of a core busy. The DDS reader keeps
the newest frame of each camera (depth 1) and the node takes it only when it fuses (on the
publish timer, and while a capture waits; a liveness timer takes when neither did for a
quarter of camera_timeout). Nothing goes uncounted:
- published: from the publisher's sequence numbers (the span seen so far);
- skipped: never taken: replaced in the reader by a newer frame (keep-latest), or lost in
  transport (the two look alike: a gap in the sequence numbers);
- superseded: taken, but replaced by a newer frame of the camera before a fusion used it;
- malformed: refused when taken (layout, no rgb, size, frame id, or stamped before the
  camera's previous frame), with a logged reason;
- used: fused.
The camera's rate comes from the sequence numbers too, so it is the camera's rate, not ours.
"""
from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field

from sculpt_core.diagnostics import ERROR, OK, Status, level_above, level_below, worst


@dataclass
class IngestThresholds:
    rate_warn_hz: float = 1.0        # arrival rate below this: WARN
    rate_error_hz: float = 0.2       # below this: ERROR
    age_warn_s: float = 1.0          # last cloud older than this: WARN
    age_error_s: float = 5.0         # older than this: ERROR
    min_points_warn: int = 500       # fewer points after the crop (last fused frame): WARN


@dataclass
class CameraStream:
    name: str
    topic: str
    taken: int = 0
    used: int = 0
    skipped: int = 0
    superseded: int = 0
    malformed: int = 0
    points_after_crop: int = -1      # of the last fused frame; -1 before the first
    last_received_ns: int | None = None
    last_problem: str = ""
    rate_window_s: float = 5.0
    _first_sequence: int | None = None
    _last_sequence: int | None = None
    _published_before_restart: int = 0
    _history: deque = field(default_factory=deque)      # (take time ns, frames published)
    _unused_stamp: int | None = None        # the stored frame not yet used by a fusion

    @property
    def published(self) -> int:
        """Frames the camera published since we first heard it (takes when it gives no
        sequence numbers)."""
        if self._last_sequence is None:
            return self.taken
        return self._published_before_restart + self._last_sequence - self._first_sequence + 1

    @property
    def dropped(self) -> int:
        return self.skipped + self.superseded + self.malformed

    def rate(self, now_ns: int) -> float:
        """Frames per second the camera published over the window (0 when it went silent)."""
        while self._history and now_ns - self._history[0][0] > self.rate_window_s * 1e9:
            self._history.popleft()
        if len(self._history) < 2:
            return 0.0
        (t0, n0), (t1, n1) = self._history[0], self._history[-1]
        if now_ns - t1 > self.rate_window_s * 1e9 / 2:
            return 0.0
        return (n1 - n0) / max((t1 - t0) / 1e9, 1e-9)


class IngestStats:
    """Counters of every camera; the node's subscription, fusion and diagnostics callbacks
    update and read them from any thread."""

    def __init__(self, topics: dict[str, str], thresholds: IngestThresholds | None = None):
        """``topics``: camera name -> the topic it is received on."""
        self.streams = {name: CameraStream(name, topic) for name, topic in topics.items()}
        self.thresholds = thresholds or IngestThresholds()
        self._lock = threading.Lock()

    def taken(self, name: str, received_ns: int, sequence: int | None = None) -> None:
        """A frame was taken (valid or not); ``sequence`` is its publication sequence number
        (rclpy's message info; 0 or None where the middleware gives none)."""
        with self._lock:
            s = self.streams[name]
            s.taken += 1
            s.last_received_ns = received_ns
            if sequence:
                if s._last_sequence is None:       # frames before we listened are not ours
                    s._first_sequence = sequence
                elif sequence <= s._last_sequence:     # the camera driver restarted at 1
                    s._published_before_restart = s.published
                    s._first_sequence = 1
                    s.skipped += sequence - 1
                elif sequence > s._last_sequence + 1:
                    s.skipped += sequence - s._last_sequence - 1
                s._last_sequence = sequence
            s._history.append((received_ns, s.published))

    def malformed(self, name: str, reason: str) -> None:
        with self._lock:
            s = self.streams[name]
            s.malformed += 1
            s.last_problem = reason

    def stored(self, name: str, stamp_ns: int) -> None:
        """The frame became the camera's latest; the one it replaces, if unused, is dropped."""
        with self._lock:
            s = self.streams[name]
            if s._unused_stamp is not None:
                s.superseded += 1
            s._unused_stamp = stamp_ns

    def used(self, name: str, stamp_ns: int, points: int) -> None:
        with self._lock:
            s = self.streams[name]
            s.points_after_crop = int(points)
            if s._unused_stamp == stamp_ns:
                s.used += 1
                s._unused_stamp = None

    def totals(self) -> dict:
        with self._lock:
            return {n: {"published": s.published, "taken": s.taken, "used": s.used,
                        "skipped": s.skipped, "superseded": s.superseded,
                        "malformed": s.malformed} for n, s in self.streams.items()}

    def statuses(self, node_name: str, now_ns: int) -> list[Status]:
        t = self.thresholds
        out = []
        with self._lock:
            for s in self.streams.values():
                rate = s.rate(now_ns)
                age = (now_ns - s.last_received_ns) / 1e9 if s.last_received_ns else float("nan")
                level = worst(level_below(rate, t.rate_warn_hz, t.rate_error_hz),
                              level_above(age, t.age_warn_s, t.age_error_s))
                if s.points_after_crop >= 0:
                    level = worst(level, level_below(s.points_after_crop, t.min_points_warn,
                                                     -1))
                if s.last_received_ns is None:
                    message = f"no cloud received on {s.topic}"
                elif level == OK:
                    message = f"{rate:.1f} Hz"
                else:
                    message = f"{rate:.1f} Hz, last cloud {age:.1f} s ago" + (
                        f", {s.points_after_crop} points after the crop"
                        if 0 <= s.points_after_crop < t.min_points_warn else "")
                if s.last_problem and level < ERROR:
                    message += f"; last malformed: {s.last_problem}"
                out.append(Status(f"{node_name}: {s.name}", level, message, {
                    "topic": s.topic, "rate_hz": rate, "age_s": age,
                    "published": s.published, "taken": s.taken, "used": s.used,
                    "skipped": s.skipped, "superseded": s.superseded,
                    "malformed": s.malformed, "dropped": s.dropped,
                    "points_after_crop": s.points_after_crop}, hardware_id=s.name))
        return out
