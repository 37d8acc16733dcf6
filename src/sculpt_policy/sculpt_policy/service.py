"""What policy_server does with a PredictGrasps request, without rclpy: validate it, pick the
policy, predict, keep every answer inside the cell's workspace limits, and count what
/diagnostics reports (``policy_server: policies``, ``: latency``, ``: requests``).

Requests are validated (x, y, z present and finite, no duplicated fields, min_points <= points
<= max_points, every point within ``max_coordinate`` of the base frame's origin, state and goal
in the cell's base frame) and answered with success=false + message when they are not.
Whatever a policy produces, only grasps inside the workspace (the limits the driver enforces)
are returned: a non-finite or out-of-limit grasp answers success=false naming the limit. A
failing model answers success=false too; nothing here raises.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from sculpt_core.cell_config import GraspRejected, Workspace
from sculpt_core.diagnostics import OK, LatencyWindow, RateMeter, Status, level_above, worst
from sculpt_core.schema import StrList, Text, setting
from sculpt_msgs_py.grasp import grasp_to_vector, vector_to_grasp
from sculpt_msgs_py.point_cloud2 import checked_xyz


class RequestError(ValueError):
    pass


@dataclass(frozen=True)
class ServerParameters:
    """policy_server's parameters (config/policy_server.yaml documents them)."""

    policies: StrList = setting(default_factory=lambda: ["compact=models/compact"],
                                description="name=spec entries (sculpt_policy.registry)")
    default_policy: Text = setting("", description="the policy of requests naming none ('' = "
                                   "the first)")
    min_points: int = setting(64, minimum=1, description="a cloud needs this many finite points")
    max_points: int = setting(200_000, minimum=1, description="and declares at most this many")
    cell_config: str = setting("cell.yaml", description="workspace limits (answers never leave "
                               "them) and base frame")
    base_frame: Text = setting("", description="'' = the cell's base frame; '*' accepts any "
                               "(state and goal must agree)")
    max_coordinate: float = setting(10.0, above=0.0, unit="m", description="a cloud point "
                                    "farther from the base origin is refused")
    device: str = setting("cpu", description="cpu | cuda")
    torch_threads: int = setting(1, minimum=1, description="share the CPU with the other nodes")
    warmup: bool = setting(True, description="one prediction per policy at start-up")
    service: str = setting("/sculpt/predict_grasps", description="the service name")
    diagnostics_period: float = setting(1.0, above=0.0, unit="s",
                                        description="between /diagnostics messages")
    latency_window: int = setting(100, minimum=1, description="latency p50 over this many "
                                  "answered requests")
    latency_warn: float = setting(1.0, above=0.0, unit="s", description="p50 above: WARN")
    latency_error: float = setting(10.0, above=0.0, unit="s", description="p50 above: ERROR")
    rejection_window: float = setting(60.0, above=0.0, unit="s", description=(
        "WARN while a request was rejected (ERROR: a prediction failed) within it"))

    def check(self, key: str) -> None:
        from sculpt_core.schema import ConfigError
        if self.max_points < self.min_points:
            raise ConfigError(f"{key}.max_points: at least min_points ({self.min_points}), got "
                              f"{self.max_points}")
        if self.latency_error < self.latency_warn:
            raise ConfigError(f"{key}.latency_error: at least latency_warn "
                              f"({self.latency_warn}), got {self.latency_error}")

    def entries(self) -> dict[str, str]:
        """{name: spec} of ``policies``."""
        out = {}
        for entry in self.policies:
            name, sep, spec = entry.partition("=")
            if not sep or not name:
                raise ValueError(f"parameter policies: entry {entry!r} is not name=spec")
            out[name] = spec
        if not out:
            raise ValueError("parameter policies is empty")
        return out


def validate_cloud(msg, what: str, min_points: int, max_points: int,
                   max_coordinate: float) -> np.ndarray:
    try:
        xyz = checked_xyz(msg, what, min_points, max_points)
    except ValueError as exc:
        raise RequestError(str(exc)) from None
    xyz64 = xyz.astype(np.float64)          # (1e20 m)^2 overflows float32
    far = float(np.sqrt(np.einsum("ij,ij->i", xyz64, xyz64).max()))
    if far > max_coordinate:
        raise RequestError(f"{what} has a point {far:.3g} m from the base frame's origin, "
                           f"more than max_coordinate={max_coordinate} m")
    return xyz


def is_ping(request) -> bool:
    """An empty request: the loop asks before each queued grasp whether the server is alive."""
    return not request.state.data and not request.goal.data and not request.state.width


class PolicyService:
    def __init__(self, predictors: dict, params: ServerParameters, workspace: Workspace,
                 base_frame: str, log_warning=print, log_error=print):
        if params.default_policy and params.default_policy not in predictors:
            raise ValueError(f"parameter default_policy {params.default_policy!r} is not one "
                             f"of {sorted(predictors)}")
        self.predictors, self.params, self.workspace = predictors, params, workspace
        self.default = params.default_policy or next(iter(predictors))
        self.base_frame = params.base_frame or base_frame
        self.warn, self.error = log_warning, log_error
        self.latency = LatencyWindow(params.latency_window)       # answered requests only
        self.rejections = RateMeter(params.rejection_window)      # bad requests
        self.failures = RateMeter(params.rejection_window)        # the model raised
        self.last_rejection = self.last_failure = ""
        self._lock = threading.Lock()

    def policy_points(self, name: str) -> int:
        """How many points the policy samples from each cloud (0: it uses all of them)."""
        return int(getattr(self.predictors[name], "num_points", None) or 0)

    def describe(self) -> str:
        points = {n: self.policy_points(n) or "all" for n in self.predictors}
        samplers = {n: p.sampler_name + (f" consensus {p.consensus}" if p.consensus > 1 else "")
                    for n, p in self.predictors.items() if hasattr(p, "sampler_name")}
        return (f"serving {sorted(self.predictors)} (default {self.default}); points sampled "
                f"per cloud: {points}; samplers: {samplers}")

    def answer(self, request, response):
        """Fill ``response``; the grasps answered (for the planned-grasp markers), or None."""
        started = time.monotonic()
        name = request.policy or self.default
        if is_ping(request):
            response.success, response.message = False, "ping: no state or goal given"
            response.policy_points = self.policy_points(name) if name in self.predictors else 0
            return None
        p = self.params
        try:
            if name not in self.predictors:
                raise RequestError(f"unknown policy {name!r}; serving {sorted(self.predictors)}")
            response.policy_points = self.policy_points(name)
            state = validate_cloud(request.state, "state", p.min_points, p.max_points,
                                   p.max_coordinate)
            goal = validate_cloud(request.goal, "goal", p.min_points, p.max_points,
                                  p.max_coordinate)
            frames = {request.state.header.frame_id, request.goal.header.frame_id}
            if len(frames) != 1 or "" in frames:
                raise RequestError(f"state and goal must share one frame id, got "
                                   f"'{request.state.header.frame_id}' and "
                                   f"'{request.goal.header.frame_id}'")
            if self.base_frame != "*" and frames != {self.base_frame}:
                raise RequestError(f"clouds must be in '{self.base_frame}', got {frames.pop()}")
            previous = None
            if request.has_previous:
                previous = grasp_to_vector(request.previous)
                if not np.isfinite(previous).all():
                    raise RequestError("previous grasp has non-finite values")
            with self._lock:
                pred = self.predictors[name].predict(state, goal, previous,
                                                     seed=int(request.seed))
            try:       # whatever the model produced: only grasps the driver would execute
                grasps = [self.workspace.check_grasp(g) for g in pred.grasps]
            except GraspRejected as exc:
                raise RequestError(f"{name} predicted a grasp the cell refuses: {exc}") from None
            response.grasps = [vector_to_grasp(g) for g in grasps]
        except RequestError as exc:
            response.success, response.message = False, str(exc)
            self.rejections.add(time.monotonic_ns())
            self.last_rejection = str(exc)
            self.warn(f"rejected request: {exc}")
            return None
        except Exception as exc:       # a failing model must not take the server down
            response.success, response.message = False, f"prediction failed: {exc}"
            response.grasps = []
            self.failures.add(time.monotonic_ns())
            self.last_failure = response.message
            self.error(response.message)
            return None
        response.success = True
        response.message = f"{name}: {len(grasps)} grasps" + (", done" if pred.done else "")
        response.done = bool(pred.done)
        response.inference_time = float(pred.inference_time)
        self.latency.add(time.monotonic() - started)
        return grasps

    def statuses(self, node: str, device: str) -> list[Status]:
        now = time.monotonic_ns()
        p = self.params
        policies = Status(f"{node}: policies", OK,
                          f"serving {', '.join(self.predictors)} (default {self.default})",
                          {"policies": list(self.predictors), "default_policy": self.default,
                           "device": device}, device)
        p50 = self.latency.p50()
        latency = Status(
            f"{node}: latency",
            OK if not len(self.latency) else level_above(p50, p.latency_warn, p.latency_error),
            f"p50 {p50 * 1000:.0f} ms over the last {len(self.latency)} answers"
            if len(self.latency) else "no request answered yet",
            {"p50": p50, "samples": len(self.latency), "window": self.latency.size,
             "warn": p.latency_warn, "error": p.latency_error}, device)
        rejected, failed = self.rejections.count(now), self.failures.count(now)
        window = self.rejections.window_s
        message = f"{self.latency.count} answered"
        if failed:
            message += f"; {failed} failed in the last {window:g} s: {self.last_failure}"
        if rejected:
            message += f"; {rejected} rejected in the last {window:g} s: {self.last_rejection}"
        requests = Status(
            f"{node}: requests",
            worst(level_above(rejected, 0, math.inf), level_above(failed, 0, 0)), message,
            {"answered": self.latency.count, "rejected": self.rejections.total,
             "failed": self.failures.total, "rejected_recent": rejected,
             "failed_recent": failed, "window_s": window, "last_rejection": self.last_rejection,
             "last_failure": self.last_failure}, device)
        return [policies, latency, requests]
