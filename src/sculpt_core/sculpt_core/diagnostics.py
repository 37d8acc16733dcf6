"""What a node reports on /diagnostics, without ROS: statuses, levels from thresholds, and the
two measurements most statuses need (an event rate, a latency median).

Nodes build a list of ``Status`` (name ``"<node name>: <part>"``, e.g. ``"gripper_driver:
backend"``) each diagnostics period; ``sculpt_msgs_py.diagnostics_ros`` turns it into a
``diagnostic_msgs/DiagnosticArray`` and publishes it. Levels are the DiagnosticStatus ones as
ints, so ``worst()`` is ``max()``: STALE ranks above ERROR as in the diagnostic aggregator.

Thresholds: ``level_above`` for values where higher is worse (age, latency, counts),
``level_below`` where lower is worse (rates). Comparisons are strict (a value equal to the
threshold is still fine), so ``level_above(rejected, 0, inf)`` is WARN for any rejection; an
infinite threshold switches that level off. NaN (nothing measured / broken measurement) is
ERROR: a status must never look healthy because its number is missing.
"""
from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}


@dataclass
class Status:
    name: str                   # "<node name>: <part>"
    level: int                  # OK | WARN | ERROR | STALE
    message: str
    values: dict[str, object] = field(default_factory=dict)
    hardware_id: str = ""       # the backend / robot ip / camera name the status is about


def level_above(value: float, warn: float, error: float) -> int:
    """OK, WARN when value > warn, ERROR when value > error or NaN (higher is worse)."""
    value = float(value)
    if math.isnan(value) or value > error:
        return ERROR
    return WARN if value > warn else OK


def level_below(value: float, warn: float, error: float) -> int:
    """OK, WARN when value < warn, ERROR when value < error or NaN (lower is worse)."""
    value = float(value)
    if math.isnan(value) or value < error:
        return ERROR
    return WARN if value < warn else OK


def worst(*levels: int) -> int:
    """The worst of the levels; OK when there are none."""
    return max(levels, default=OK)


class RateMeter:
    """Events per second over the last ``window_s`` seconds; add() and rate() from any thread.

    Times are integer nanoseconds on whatever clock the caller uses (a node's clock, or
    time.monotonic_ns), the same for add() and rate(). The rate is events in the window divided
    by the window, so it reads low during the first window after start-up.
    """

    def __init__(self, window_s: float = 5.0):
        if not window_s > 0:
            raise ValueError(f"rate window must be > 0 s, got {window_s!r}")
        self.window_s = float(window_s)
        self._window_ns = int(window_s * 1e9)
        self._times: deque[int] = deque()
        self._lock = threading.Lock()
        self.total = 0              # events ever added

    def add(self, t_ns: int) -> None:
        with self._lock:
            self._times.append(int(t_ns))
            self.total += 1
            self._forget(int(t_ns))

    def count(self, now_ns: int) -> int:
        """Events in the window ending at now_ns."""
        with self._lock:
            self._forget(int(now_ns))
            return len(self._times)

    def rate(self, now_ns: int) -> float:
        return self.count(now_ns) / self.window_s

    def _forget(self, now_ns: int) -> None:
        # Events arrive roughly in time order; a late one only lingers until it is at the left.
        cutoff = now_ns - self._window_ns
        while self._times and self._times[0] <= cutoff:
            self._times.popleft()


class LatencyWindow:
    """The last ``size`` durations (s) and their median; add() and p50() from any thread."""

    def __init__(self, size: int = 100):
        if int(size) < 1:
            raise ValueError(f"latency window size must be >= 1, got {size!r}")
        self.size = int(size)
        self._samples: deque[float] = deque(maxlen=self.size)
        self._lock = threading.Lock()
        self.count = 0              # durations ever added (the window holds the last `size`)

    def add(self, seconds: float) -> None:
        with self._lock:
            self._samples.append(float(seconds))
            self.count += 1

    def __len__(self) -> int:
        return len(self._samples)

    def percentile(self, q: float) -> float:
        """The q-th percentile (0..100, nearest rank) of the window; NaN when it is empty."""
        with self._lock:
            ordered = sorted(self._samples)
        if not ordered:
            return math.nan
        rank = max(1, math.ceil(q / 100.0 * len(ordered)))
        return ordered[min(rank, len(ordered)) - 1]

    def p50(self) -> float:
        return self.percentile(50)


class Throttled:
    """A log function that lets each kind of message through at most once per ``period_s``
    (a camera dropping malformed clouds at 30 Hz logs one line every few seconds)."""

    def __init__(self, log: Callable[[str], None], period_s: float = 5.0,
                 clock: Callable[[], float] = time.monotonic):
        self.log, self.period_s, self.clock = log, period_s, clock
        self._last: dict[str, float] = {}
        self._lock = threading.Lock()

    def __call__(self, kind: str, message: str) -> None:
        now = self.clock()
        with self._lock:
            last = self._last.get(kind)
            if last is not None and now - last < self.period_s:
                return
            self._last[kind] = now
        self.log(message)


__all__ = ["Throttled", "OK", "WARN", "ERROR", "STALE", "LEVEL_NAMES", "Status", "level_above",
           "level_below", "worst", "RateMeter", "LatencyWindow"]
