"""Runs grasp plans on an arm port: the driver's state machine, without ROS.

One grasp at a time. Each grasp is planned from the hand's *measured* pose (a driver restarted
after dying mid-squeeze first opens and lifts straight up) and executed step by step; before
each step (and during waits) the cancel and e-stop inputs are looked at:
- cancel (``cancelled()`` true): safe abort -- fingers open, straight up, observation pose;
  the outcome is "canceled";
- e-stop (``estop()``, from any thread): the arm stops at once; then, with
  ``estop_release``, the fingers open and the hand lifts straight up by the clearance, nothing
  more; grasps are refused until ``reset_estop()``; the outcome is "aborted";
- an arm error: safe abort, outcome "aborted" with the error.
An arm that reports a ``startup_error`` (a real robot found in error at start-up) starts
e-stopped: an operator looks, then resets (which asks the arm to ``recover()``).
"""
from __future__ import annotations

import threading
import time
from collections import Counter
from dataclasses import dataclass
from typing import Callable

from .arm import Arm, ArmState, BackendError, HandPose
from .cell_config import CellConfig, GraspRejected
from .diagnostics import ERROR, OK, WARN, Status
from .motion import Move, SetWidth, Step, Wait, abort_plan, observation_pose, plan_grasp, \
    release_plan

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
    def __init__(self, arm: Arm, cell: CellConfig, estop_release: bool = True,
                 log: Callable[[str], None] = print,
                 on_squeeze: Callable[[HandPose, float], None] | None = None):
        """``on_squeeze(pose, width)``: called after each squeeze with the measured hand pose
        and finger width (the driver publishes it: a simulated cell in follow mode applies it
        to its clay)."""
        self.arm, self.cell = arm, cell
        self.estop_release = estop_release
        self.log = log
        self.on_squeeze = on_squeeze
        self.pose = observation_pose(cell)              # until the arm reports one
        self.width: float | None = None                 # measured finger width, once reported
        self.busy = threading.Lock()
        self.estopped = threading.Event()
        self.outcomes: Counter = Counter()              # grasp outcomes by status
        self.last_outcome: GraspOutcome | None = None
        self.last_error = arm.startup_error or ""
        if self.last_error:
            self.estopped.set()
            self.log(f"robot reported an error at start-up: {self.last_error}; goals refused "
                     "until /sculpt/reset_estop")

    # --- inputs --------------------------------------------------------------------------
    def estop(self) -> None:
        self.estopped.set()
        try:
            self.arm.stop()
        except BackendError as exc:
            self.log(f"e-stop: {exc}")

    def reset_estop(self) -> str:
        """Clear the e-stop; the arm is asked to recover from its errors first."""
        recovered = self.arm.recover()
        self.last_error = ""
        self.estopped.clear()
        return "e-stop cleared" + (" (robot errors recovered)" if recovered else "")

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
            outcome = GraspOutcome("busy", "another grasp is executing")
        else:
            try:
                outcome = self._execute(grasp, speed_scale, cancelled, feedback)
            finally:
                self.busy.release()
        outcome.duration = time.monotonic() - t0
        self.outcomes[outcome.status] += 1
        self.last_outcome = outcome
        return outcome

    def _execute(self, grasp, speed_scale, cancelled, feedback) -> GraspOutcome:
        if self.estopped.is_set():
            return GraspOutcome("rejected", f"rejected: {self.refusal()}")
        try:
            self.refresh_pose()
            plan = plan_grasp(grasp, self.cell, speed_scale, start_pose=self.pose)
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
            if isinstance(step, Wait):
                deadline = time.monotonic() + step.duration
                while time.monotonic() < deadline:
                    if stopped():
                        return "e-stop"
                    if cancelled():
                        return "canceled"
                    time.sleep(0.01)
                continue
            if isinstance(step, Move):
                self._measured(self.arm.move(step.pose, step.speed, step.guarded))
            elif isinstance(step, SetWidth):
                state = self.arm.set_width(step.width, step.speed)
                self._measured(state)
                if step.squeeze and self.on_squeeze is not None:
                    width = state.width if state.width is not None else step.width
                    self.on_squeeze(self.pose, float(width))
            else:
                raise TypeError(f"not a plan step: {step!r}")
        return None

    def _measured(self, state: ArmState) -> None:
        if state.pose is not None:      # an arm that reports no state reports no width
            self.pose = state.pose
            self.width = None if state.width is None else float(state.width)

    def _latch_robot_fault(self) -> None:
        """An arm whose robot is in error (``fault``) refuses goals until an operator resets:
        nothing is recovered automatically."""
        fault = self.arm.fault
        if fault:
            self.last_error = str(fault)
            self.estopped.set()
            self.log(f"robot error: {fault}; goals refused until /sculpt/reset_estop")

    def refresh_pose(self) -> None:
        """The hand's measured pose (the arm's state), kept when it reports none."""
        self._measured(self.arm.state())

    def _safe_abort(self) -> None:
        try:
            self.run(abort_plan(self.pose, self.cell), stoppable=True)
        except BackendError as exc:
            self.log(f"safe abort failed: {exc}")

    def _release_after_estop(self) -> None:
        try:
            self.refresh_pose()
            self.run(release_plan(self.pose, self.cell), stoppable=False)
        except BackendError as exc:
            self.log(f"release after e-stop failed: {exc}")

    # --- what the driver reports on /diagnostics -----------------------------------------
    def statuses(self, node: str, backend: str, hardware_id: str) -> list[Status]:
        """``<node>: backend`` (ERROR when not connected or the robot reports a fault),
        ``<node>: e-stop`` (ERROR while e-stopped or a fault is latched) and ``<node>:
        gripper`` (idle/executing, width, pose, grasp counts; WARN after an aborted grasp)."""
        connected, fault = bool(self.arm.connected), self.arm.fault or ""
        backend_status = Status(
            f"{node}: backend", OK if connected and not fault else ERROR,
            fault or ("connected" if connected else f"not connected ({hardware_id})"),
            {"backend": backend, "connected": connected, "fault": fault}, hardware_id)
        estopped = self.estopped.is_set()
        estop = Status(f"{node}: e-stop", ERROR if estopped else OK,
                       (self.refusal() or "e-stop active") if estopped else "released",
                       {"estopped": estopped, "last_error": self.last_error}, hardware_id)
        state = "executing" if self.busy.locked() else "idle"
        last = self.last_outcome
        aborted = last is not None and last.status == "aborted"
        gripper = Status(
            f"{node}: gripper", WARN if aborted else OK,
            f"{state}; last grasp aborted: {last.message}" if aborted else state,
            {"state": state, "width": self.width if self.width is not None else "unknown",
             "pose": self.pose.as_tuple(),
             "last_result": f"{last.status}: {last.message}" if last else "none",
             **{f"grasps_{status}": n for status, n in sorted(self.outcomes.items())}},
            hardware_id)
        return [backend_status, estop, gripper]
