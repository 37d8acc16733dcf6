"""The closed sculpting loop, independent of ROS: capture -> predict -> execute, until the
policy says done, ``max_grasps``, or the Chamfer distance to the goal is under a threshold.

The node (sculpt_loop) passes ROS clients as the three callables; evaluation passes the
simulated cell directly. Each capture asks for a cloud taken *after* the last grasp ended
(the gripper occludes the clay during a grasp), and the previous executed grasp is fed back
to the policy (the reference code never updates it). Clouds travel as ``Observation``s: the
points, plus whatever the caller carries with them (the node: the PointCloud2 it received, so
a state goes to the policy without being encoded again, and the goal is encoded once).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from sculpt_core.metrics import all_metrics, chamfer
from sculpt_core.prediction import Prediction


@dataclass
class Observation:
    """A cloud: (N, 3) points in the base frame, and the message it came in (or None)."""

    xyz: np.ndarray
    message: Any = None


class LoopAborted(RuntimeError):
    """A step failed (capture, prediction or execution); the message says which and why.
    ``partial`` holds the LoopResult up to the failure (grasps executed, last state)."""

    partial: "LoopResult | None" = None


@dataclass
class LoopSettings:
    max_grasps: int = 15
    replan_each_grasp: bool = False      # False: execute the whole predicted chunk
    cd_threshold: float = 0.0            # stop when CD to the goal < this (0 = off)
    max_empty_predictions: int = 2       # a policy that returns no grasp and no stop token
    min_grasps: int = 0                  # a stop token before this many grasps is not taken:
    # the policy is asked again (a fresh block is never the goal; 0 = always take it)


@dataclass
class GraspRecord:
    index: int
    grasp: np.ndarray
    chamfer: float
    inference_time: float
    seconds: float
    state_after: np.ndarray


@dataclass
class LoopResult:
    grasps: list = field(default_factory=list)
    final_state: np.ndarray | None = None
    initial_state: np.ndarray | None = None
    metrics: dict = field(default_factory=dict)
    stop_reason: str = ""


def sculpt(goal, capture: Callable, predict: Callable, execute: Callable,
           settings: LoopSettings, on_grasp: Callable | None = None,
           cancelled: Callable[[], bool] = lambda: False, with_emd: bool = True,
           confirm_policy: Callable[[], None] | None = None) -> LoopResult:
    """capture(not_before_ns) -> Observation (or (N, 3) points); predict(state, goal,
    previous) -> Prediction, state and goal as Observations; execute(grasp) -> end time (ns,
    the clock capture compares with). ``goal``: an Observation or (N, 3) points.

    ``confirm_policy()`` runs before each queued grasp of a chunk (all but the first) and
    raises LoopAborted when the policy that predicted the chunk is gone: a chunk is a plan for
    states its policy expected, and nothing it predicted runs once it cannot be asked again.
    """
    result = LoopResult()
    goal = _observation(goal)
    try:
        return _run(result, goal, capture, predict, execute, settings, on_grasp, cancelled,
                    with_emd, confirm_policy)
    except LoopAborted as exc:
        if result.final_state is not None:
            result.metrics = all_metrics(result.final_state, goal.xyz, with_emd=with_emd)
        exc.partial = result
        raise


def _observation(cloud) -> Observation:
    return cloud if isinstance(cloud, Observation) else Observation(np.asarray(cloud))


def _run(result, goal, capture, predict, execute, settings, on_grasp, cancelled, with_emd,
         confirm_policy):
    state = _observation(capture(0))
    result.final_state = state.xyz
    result.initial_state = state.xyz
    previous = None
    last_end = 0
    empty = 0
    while True:
        if len(result.grasps) >= settings.max_grasps:
            result.stop_reason = f"max_grasps ({settings.max_grasps})"
            break
        if settings.cd_threshold > 0 and chamfer(state.xyz, goal.xyz) < settings.cd_threshold:
            result.stop_reason = f"chamfer below {settings.cd_threshold}"
            break
        if cancelled():
            result.stop_reason = "canceled"
            break
        pred: Prediction = predict(state, goal, previous)
        chunk = pred.grasps if not settings.replan_each_grasp else pred.grasps[:1]
        if len(chunk) == 0:
            if pred.done and len(result.grasps) >= settings.min_grasps:
                result.stop_reason = "policy done"
                break
            empty += 1
            if empty >= settings.max_empty_predictions:
                why = "no stop token" if not pred.done else \
                    f"a stop token before min_grasps ({settings.min_grasps})"
                raise LoopAborted(f"the policy returned no grasp and {why} "
                                  f"{empty} times in a row")
            continue
        empty = 0
        for i, grasp in enumerate(chunk):
            if len(result.grasps) >= settings.max_grasps or cancelled():
                break
            if i > 0 and confirm_policy is not None:
                confirm_policy()
            t0 = time.monotonic()
            last_end = execute(np.asarray(grasp, dtype=np.float64))
            previous = np.asarray(grasp, dtype=np.float64)
            state = _observation(capture(last_end))
            result.final_state = state.xyz
            record = GraspRecord(len(result.grasps) + 1, previous, chamfer(state.xyz, goal.xyz),
                                 float(pred.inference_time), time.monotonic() - t0, state.xyz)
            result.grasps.append(record)
            if on_grasp is not None:
                on_grasp(record)
        if cancelled():
            result.stop_reason = "canceled"
            break
        if pred.done and len(chunk) == len(pred.grasps) and \
                len(result.grasps) >= settings.min_grasps:
            result.stop_reason = "policy done"
            break
    result.final_state = state.xyz
    result.metrics = all_metrics(state.xyz, goal.xyz, with_emd=with_emd)
    return result
