"""A small approximate-time synchroniser for camera clouds (message_filters is not on PyPI).

Keeps only the latest cloud of each camera (bounded memory). A group is the latest cloud of
each camera whose stamps lie within ``slop`` of the newest one; a camera that has sent nothing
for ``max_age`` (receipt time), or has sent nothing in ``max_age`` since ``start_ns``, counts as
dead.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class Entry:
    stamp_ns: int
    received_ns: int
    data: Any


@dataclass
class Group:
    members: dict          # camera name -> data
    missing: list          # cameras left out
    newest_stamp_ns: int
    key: tuple             # identifies the group (its stamps), to publish each only once


class CloudSynchronizer:
    def __init__(self, names, slop_ns: int, max_age_ns: int, start_ns: int | None = None):
        self.names = list(names)
        self.slop_ns, self.max_age_ns = int(slop_ns), int(max_age_ns)
        # A camera not heard from yet is dead only max_age after the start (a node started a
        # moment before its cameras is not told they are unplugged); None: dead at once.
        self.start_ns = start_ns
        self._latest: dict[str, Entry] = {}
        self.changed = threading.Condition()

    def add(self, name: str, stamp_ns: int, data, received_ns: int) -> bool:
        """Keep the cloud if it is the camera's newest; False when an older one was ignored."""
        if name not in self.names:
            raise KeyError(name)
        with self.changed:
            old = self._latest.get(name)
            stored = old is None or stamp_ns >= old.stamp_ns
            if stored:
                self._latest[name] = Entry(stamp_ns, received_ns, data)
            self.changed.notify_all()
            return stored

    def dead(self, now_ns: int) -> list[str]:
        with self.changed:     # an RLock: group() calls dead_locked() while holding it
            return self.dead_locked(now_ns)

    def group(self, now_ns: int, not_before_ns: int = 0, allow_missing: bool = False,
              wait_for_live: bool = True) -> Group | None:
        """The current group, or None if there is none yet.

        With ``allow_missing`` a group may leave out cameras that are dead (or, with
        ``wait_for_live=False``, any camera without a cloud after ``not_before_ns``).
        """
        with self.changed:
            fresh = {n: e for n, e in self._latest.items() if e.stamp_ns > not_before_ns}
            if not fresh:
                return None
            newest = max(e.stamp_ns for e in fresh.values())
            members = {n: e for n, e in fresh.items() if newest - e.stamp_ns <= self.slop_ns}
            missing = [n for n in self.names if n not in members]
            if missing:
                if not allow_missing:
                    return None
                if wait_for_live:
                    dead = set(self.dead_locked(now_ns))
                    if any(n not in dead for n in missing):
                        return None
            key = tuple(sorted((n, e.stamp_ns) for n, e in members.items()))
            return Group({n: e.data for n, e in members.items()}, missing, newest, key)

    def dead_locked(self, now_ns: int) -> list[str]:
        def silent_since(n):
            entry = self._latest.get(n)
            if entry is not None:
                return entry.received_ns
            return self.start_ns if self.start_ns is not None else -np.inf
        return [n for n in self.names if now_ns - silent_since(n) > self.max_age_ns]

    def wait(self, timeout: float) -> None:
        with self.changed:
            self.changed.wait(timeout)
