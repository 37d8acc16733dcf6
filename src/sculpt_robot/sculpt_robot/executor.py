"""Runs grasp plans on a robot backend: the driver's state machine, without ROS.

One grasp at a time. Each grasp is planned from the hand's *measured* pose (a driver restarted
after dying mid-squeeze first opens and lifts straight up) and executed step by step; before
each step (and during waits) the cancel and e-stop inputs are looked at:
- cancel (``cancelled()`` true): safe abort -- fingers open, straight up, observation pose;
  the outcome is "canceled";
- e-stop (``estop()``, from any thread): the backend stops at once; then, with
  ``estop_release``, the fingers open and the hand lifts straight up by the clearance, nothing
  more; grasps are refused until ``reset_estop()``; the outcome is "aborted";
- a backend error: safe abort, outcome "aborted" with the error.
A backend that reports a ``startup_error`` (a real robot found in error at start-up) starts
e-stopped: an operator looks, then resets (which asks the backend to ``recover()``).

Backend interface: ``command(command, pose=(), width=0.0, speed=0.0, force=0.0, phase="")
-> (pose [x, y, z, yaw], width)`` raising BackendError; optional ``recover()`` and
``startup_error``.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Callable

from sculpt_msgs_py.cell_config import CellConfig, GraspRejected

from .backends import BackendError
from .motion import Step, abort_plan, plan_grasp, release_plan

Feedback = Callable[[str, float], None]       # (phase, progress in [0, 1])


@dataclass
class GraspOutcome:
    status: str          # "succeeded" | "aborted" | "canceled" | "rejected" | "busy"
    message: str
    duration: float = 0.0

    @property
    def success(self) -> bool:
        return self.status == "succeeded"


class PlanExecutor:
    def __init__(self, backend, cell: CellConfig, estop_release: bool = True,
                 log: Callable[[str], None] = print,
                 on_squeeze: Callable[[tuple, float], None] | None = None):
        """``on_squeeze(pose, width)``: called after each squeeze with the measured hand pose
        and finger width (the driver publishes it: a simulated cell in follow mode applies it
        to its clay)."""
        self.backend, self.cell = backend, cell
        self.estop_release = estop_release
        self.log = log
        self.on_squeeze = on_squeeze
        self.pose = cell.observation_pose_with_yaw      # until the backend reports one
        self.width: float | None = None                 # measured finger width, once reported
        self.busy = threading.Lock()
        self.estopped = threading.Event()
        self.last_error = getattr(backend, "startup_error", None) or ""
        if self.last_error:
            self.estopped.set()
            self.log(f"robot reported an error at start-up: {self.last_error}; goals refused "
                     "until /sculpt/reset_estop")

    # --- inputs --------------------------------------------------------------------------
    def estop(self) -> None:
        self.estopped.set()
        try:
            self.backend.command("stop")
        except BackendError as exc:
            self.log(f"e-stop: {exc}")

    def reset_estop(self) -> str:
        """Clear the e-stop; a backend that can recover from errors is asked to now."""
        recover = getattr(self.backend, "recover", None)
        if recover is not None:
            recover()
        self.last_error = ""
        self.estopped.clear()
        return "e-stop cleared" + (" (robot errors recovered)" if recover else "")

    def refusal(self) -> str | None:
        """Why a new grasp would be refused now, or None."""
        if self.estopped.is_set():
            if self.last_error:
                return f"robot error: {self.last_error} (call /sculpt/reset_estop)"
            return "e-stop is active (call /sculpt/reset_estop)"
        if self.busy.locked():
            return "another grasp is executing"
        return None

    # --- a grasp -------------------------------------------------------------------------
    def execute_grasp(self, grasp, speed_scale: float = 1.0,
                      cancelled: Callable[[], bool] = lambda: False,
                      feedback: Feedback | None = None) -> GraspOutcome:
        t0 = time.monotonic()
        if not self.busy.acquire(blocking=False):
            return GraspOutcome("busy", "another grasp is executing")
        try:
            outcome = self._execute(grasp, speed_scale, cancelled, feedback)
        finally:
            self.busy.release()
        outcome.duration = time.monotonic() - t0
        return outcome

    def _execute(self, grasp, speed_scale, cancelled, feedback) -> GraspOutcome:
        if self.estopped.is_set():
            return GraspOutcome("rejected", f"rejected: {self.refusal()}")
        try:
            self.refresh_pose()
            plan = plan_grasp(grasp, self.cell, speed_scale, start_pose=self.pose[:4])
        except GraspRejected as exc:
            return GraspOutcome("rejected", f"rejected: {exc}")
        except BackendError as exc:
            self._latch_robot_fault()
            return GraspOutcome("aborted", f"hardware unavailable: {exc}")
        try:
            stopped = self.run(plan, cancelled, feedback)
        except BackendError as exc:
            stopped = f"hardware error: {exc}"
        if self.estopped.is_set():
            if self.estop_release:      # motion has stopped; now free the clay, slowly
                self._release_after_estop()
            return GraspOutcome("aborted", "e-stop: motion stopped" +
                                (", fingers opened and lifted" if self.estop_release else ""))
        if stopped == "canceled":
            self._safe_abort()
            return GraspOutcome("canceled", "canceled: fingers opened and retreated")
        if stopped is not None:
            self._safe_abort()
            self._latch_robot_fault()
            return GraspOutcome("aborted", stopped)
        if feedback is not None:
            feedback("retreat", 1.0)
        return GraspOutcome("succeeded", "executed")

    def run(self, steps: list[Step], cancelled: Callable[[], bool] = lambda: False,
            feedback: Feedback | None = None, stoppable: bool = True) -> str | None:
        """Execute steps in order; None when all ran, else "canceled" or "e-stop"."""
        stopped = self.estopped.is_set if stoppable else (lambda: False)
        for i, step in enumerate(steps):
            if cancelled():
                return "canceled"
            if feedback is not None:
                feedback(step.phase, i / len(steps))
            if stopped():
                return "e-stop"
            if step.command == "wait":
                deadline = time.monotonic() + step.duration
                while time.monotonic() < deadline:
                    if stopped():
                        return "e-stop"
                    if cancelled():
                        return "canceled"
                    time.sleep(0.01)
                continue
            pose, width = self.backend.command(step.command, step.pose, step.width, step.speed,
                                               step.force, phase=step.phase)
            if len(pose):               # a backend that reports no state reports no width
                self.pose = tuple(pose)
                self.width = float(width)
            if step.command == "grasp" and self.on_squeeze is not None:
                self.on_squeeze(self.pose[:4], float(width))
        return None

    def _latch_robot_fault(self) -> None:
        """A backend whose robot is in error (``fault``) refuses goals until an operator
        resets: nothing is recovered automatically."""
        fault = getattr(self.backend, "fault", None)
        if fault:
            self.last_error = str(fault)
            self.estopped.set()
            self.log(f"robot error: {fault}; goals refused until /sculpt/reset_estop")

    def refresh_pose(self) -> None:
        """The hand's measured pose (the backend's state), kept when it reports none."""
        pose, width = self.backend.command("state")
        if len(pose):
            self.pose = tuple(pose)
            self.width = float(width)

    def _safe_abort(self) -> None:
        try:
            self.run(abort_plan(self.pose[:4], self.cell), stoppable=True)
        except BackendError as exc:
            self.log(f"safe abort failed: {exc}")

    def _release_after_estop(self) -> None:
        try:
            self.refresh_pose()
            self.run(release_plan(self.pose[:4], self.cell), stoppable=False)
        except BackendError as exc:
            self.log(f"release after e-stop failed: {exc}")
