"""A Sculpt episode as the loop runs it on the cell, without ROS: the sampler seeds, the
watchdog of a grasp in progress, the server-restart check, the outcome the action reports
and what /diagnostics shows. sculpt_loop (the node) and the evaluation share these.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Callable

from .diagnostics import OK, WARN, Status
from .loop import LoopAborted, LoopResult


def prediction_seed(episode_seed: int, prediction: int) -> int:
    """The sampler seed of an episode's ``prediction``-th prediction (from 1): 0 (random
    sampling) when the episode has no seed, else ``episode_seed * 1000 + prediction``."""
    return episode_seed * 1000 + prediction if episode_seed else 0


@dataclass
class EpisodeOutcome:
    """How an episode ended, as the Sculpt action's result reports it."""

    status: str                      # "succeeded" | "aborted" | "canceled"
    message: str
    grasps_executed: int = 0
    chamfer: float = math.nan
    emd: float = math.nan
    hausdorff: float = math.nan

    @classmethod
    def finished(cls, result: LoopResult) -> "EpisodeOutcome":
        """A loop that ran to its end: succeeded, or canceled between grasps."""
        status = "canceled" if result.stop_reason == "canceled" else "succeeded"
        return cls._with_metrics(status, result.stop_reason, result)

    @classmethod
    def failed(cls, error: LoopAborted, cancel_requested: bool) -> "EpisodeOutcome":
        """A loop that stopped on an error (canceled when a cancel was asked for): the
        metrics of the last state, when there was one."""
        status = "canceled" if cancel_requested else "aborted"
        return cls._with_metrics(status, str(error), error.partial)

    def interrupted(self, reason: str) -> "EpisodeOutcome":
        """The outcome of an episode that its node's shutdown ended: aborted, with the reason
        first (a shutdown is not the operator's cancel)."""
        if self.status == "succeeded":
            return self
        return replace(self, status="aborted", message=f"{reason}: {self.message}")

    @classmethod
    def _with_metrics(cls, status, message, result: LoopResult | None) -> "EpisodeOutcome":
        if result is None or not result.metrics:
            return cls(status, message)
        m = result.metrics
        return cls(status, message, len(result.grasps), m["chamfer"], m.get("emd", math.nan),
                   m["hausdorff"])

    @property
    def success(self) -> bool:
        return self.status == "succeeded"


class GraspWatchdog:
    """A grasp in progress on a driver that may die: ``alive()`` on every sign of it
    (feedback), ``check()`` in the wait loop raises LoopAborted when it was silent for
    ``stall_timeout`` seconds or the grasp overran ``total_timeout``."""

    def __init__(self, stall_timeout: float, total_timeout: float,
                 clock: Callable[[], float] = time.monotonic):
        self.stall_timeout, self.total_timeout, self.clock = stall_timeout, total_timeout, clock
        self.started = self.last_sign = clock()

    def alive(self) -> None:
        self.last_sign = self.clock()

    def check(self) -> None:
        now = self.clock()
        if now - self.last_sign > self.stall_timeout:
            raise LoopAborted(f"gripper_driver silent for {self.stall_timeout} s mid-grasp "
                              "(driver down?); check the arm before resuming")
        if now - self.started > self.total_timeout:
            raise LoopAborted(f"execute_grasp: no result within {self.total_timeout} s")


class EndpointWatch:
    """Whether a server was (re)started since it was last seen: its endpoint ids (DDS GIDs
    of its publishers) include ones not seen before. A killed server's stale entry keeps a
    client 'ready' while a new one has not matched the client yet."""

    def __init__(self):
        self.seen: set | None = None

    def renewed(self, endpoints) -> bool:
        endpoints = set(endpoints)
        new = self.seen is not None and not endpoints <= self.seen
        self.seen = endpoints
        return new


@dataclass
class EpisodeMonitor:
    """What the loop is doing, for /diagnostics: ``sculpt_loop: episode`` (the step in
    progress, goal, policy, grasp index, the last outcome; WARN after an aborted episode) and
    ``sculpt_loop: servers`` (capture, policy and driver reachable; WARN when one is not)."""

    state: str = "idle"              # idle | starting | capturing | predicting | executing
    goal: str = ""
    policy: str = ""
    grasp_index: int = 0             # of the last executed grasp (1-based, as the feedback)
    last: EpisodeOutcome | None = None
    predictions: int = 0             # in the running episode
    start_ns: int = 0                # when the running episode's goal arrived

    def start(self, goal: str, policy: str, now_ns: int) -> None:
        self.state, self.goal, self.policy = "starting", goal, policy
        self.grasp_index, self.predictions, self.start_ns = 0, 0, now_ns

    def end(self, outcome: EpisodeOutcome) -> None:
        self.state, self.last = "idle", outcome

    def statuses(self, node: str, reachable: dict[str, bool]) -> list[Status]:
        values = {"state": self.state, "goal": self.goal,
                  "policy": self.policy or "(server default)", "grasp_index": self.grasp_index}
        last = self.last
        if last is not None:
            values.update(last_result=f"{last.status}: {last.message}",
                          last_grasps=last.grasps_executed, last_chamfer=last.chamfer)
        aborted = self.state == "idle" and last is not None and last.status == "aborted"
        if self.state == "idle":
            message = f"idle; last episode {last.status}: {last.message}" if last else "idle"
        else:
            message = f"{self.state} (goal {self.goal}, {self.grasp_index} grasps done)"
        missing = [k for k, up in reachable.items() if not up]
        return [Status(f"{node}: episode", WARN if aborted else OK, message, values),
                Status(f"{node}: servers", WARN if missing else OK,
                       f"not reachable: {', '.join(missing)}" if missing else "all reachable",
                       dict(reachable))]


__all__ = ["prediction_seed", "EpisodeOutcome", "GraspWatchdog", "EndpointWatch",
           "EpisodeMonitor"]
