"""policy_server: sculpt_msgs/srv/PredictGrasps on /sculpt/predict_grasps.

Parameters name one or more policies as ``name=spec`` strings, where spec is a checkpoint
directory (diffusion policy or ACT) or a baseline (see sculpt_policy.registry); a diffusion
checkpoint takes its sampler per policy as ``name=DIR?sampler=ddpm|ddim&steps=K`` (else its
config.json's; a bad one stops the node with the reason); the request's
``policy`` field picks one ("" = ``default_policy``, else the first). Requests are validated
(x, y, z present and finite, no duplicated fields, min_points <= points <= max_points, every
point within ``max_coordinate`` of the base frame's origin, state and goal in the cell's base
frame) and answered with success=false + message when they are not. Whatever a policy
produces, only grasps inside the cell's workspace limits (config/cell.yaml, the ones the
driver enforces) are returned: a non-finite or out-of-limit grasp answers success=false naming
the limit. The response's ``policy_points`` advertises how many points the policy samples from
each cloud. The node keeps serving after any failure; predictions run in their own callback
group, so it stays responsive meanwhile.

/diagnostics (every ``diagnostics_period``): ``policy_server: policies`` (names, default,
device), ``policy_server: latency`` (p50 of the last ``latency_window`` answered requests, WARN
above ``latency_warn``, ERROR above ``latency_error``), ``policy_server: requests`` (answered,
rejected and failed counts; WARN while a request was rejected in the last
``rejection_window`` s, ERROR while a prediction failed in it). Pings are not requests.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from sculpt_msgs.srv import PredictGrasps
from visualization_msgs.msg import Marker, MarkerArray

from sculpt_msgs_py.cell_config import GraspRejected, load_cell
from sculpt_msgs_py.diagnostics import (OK, LatencyWindow, RateMeter, Status, level_above,
                                        worst)
from sculpt_msgs_py.diagnostics_ros import attach_diagnostics
from sculpt_msgs_py.grasp import grasp_to_vector, vector_to_grasp
from sculpt_msgs_py.point_cloud2 import checked_xyz
from sculpt_msgs_py.runtime import run_node

from .registry import make_predictor
from .synthetic import synthetic_clouds


class RequestError(ValueError):
    pass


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


class PolicyServer(Node):
    def __init__(self):
        super().__init__("policy_server")
        p = self.declare_parameter
        specs = p("policies", ["compact=models/compact"]).value
        self.default = p("default_policy", "").value
        self.min_points = p("min_points", 64).value
        self.max_points = p("max_points", 200_000).value
        cell = load_cell(p("cell_config", "cell.yaml").value)
        # "" = the cell config's base frame; "*" accepts any frame (state and goal must agree).
        self.base_frame = p("base_frame", "").value or cell.base_frame
        self.max_coordinate = p("max_coordinate", 10.0).value
        self.workspace = cell.workspace
        device = p("device", "cpu").value
        threads = p("torch_threads", 1).value
        warmup = p("warmup", True).value
        service = p("service", "/sculpt/predict_grasps").value
        diagnostics_period = p("diagnostics_period", 1.0).value
        self.latency_warn = p("latency_warn", 1.0).value
        self.latency_error = p("latency_error", 10.0).value
        latency_window = p("latency_window", 100).value
        rejection_window = p("rejection_window", 60.0).value
        if self.min_points < 1 or self.max_points < self.min_points:
            raise ValueError("parameters min_points/max_points: need 1 <= min_points <= "
                             "max_points")
        if not self.max_coordinate > 0:
            raise ValueError(f"parameter max_coordinate must be > 0, got {self.max_coordinate}")
        if not 0 < self.latency_warn <= self.latency_error:
            raise ValueError("parameters latency_warn/latency_error: need 0 < latency_warn <= "
                             "latency_error")
        if latency_window < 1 or not rejection_window > 0:
            raise ValueError("parameters latency_window (>= 1) / rejection_window (> 0 s) out "
                             "of range")
        self.device = device
        self.latency = LatencyWindow(latency_window)        # answered requests only
        self.rejections = RateMeter(rejection_window)       # bad requests
        self.failures = RateMeter(rejection_window)         # the model raised
        self.last_rejection = self.last_failure = ""
        import torch
        torch.set_num_threads(max(1, threads))
        self.predictors = {}
        for spec in specs:
            name, sep, target = spec.partition("=")
            if not sep or not name:
                raise ValueError(f"parameter policies: entry {spec!r} is not name=spec")
            self.predictors[name] = make_predictor(target, device=device, cell=cell)
        if not self.predictors:
            raise ValueError("parameter policies is empty")
        if self.default and self.default not in self.predictors:
            raise ValueError(f"parameter default_policy {self.default!r} is not one of "
                             f"{sorted(self.predictors)}")
        self.default = self.default or next(iter(self.predictors))
        if warmup:
            self._warm_up(cell)
        self.markers = self.create_publisher(MarkerArray, "/sculpt/planned_grasps", 1)
        self._lock = threading.Lock()
        self.create_service(PredictGrasps, service, self.predict,
                            callback_group=MutuallyExclusiveCallbackGroup())
        attach_diagnostics(self, self.diagnostics, diagnostics_period)
        points = {n: self.policy_points(n) or "all" for n in self.predictors}
        samplers = {n: p.sampler_name + (f" consensus {p.consensus}" if p.consensus > 1 else "")
                    for n, p in self.predictors.items() if hasattr(p, "sampler_name")}
        self.get_logger().info(f"serving {sorted(self.predictors)} (default {self.default}) "
                               f"on {service}; points sampled per cloud: {points}; "
                               f"samplers: {samplers}")

    def policy_points(self, name: str) -> int:
        """How many points the policy samples from each cloud (0: it uses all of them)."""
        return int(getattr(self.predictors[name], "num_points", None) or 0)

    def _warm_up(self, cell):
        state, goal = synthetic_clouds(0, cell)
        for name, predictor in self.predictors.items():
            t = predictor.predict(state, goal, None, seed=1).inference_time
            self.get_logger().info(f"warmed up {name}: {t * 1000:.0f} ms")

    def predict(self, request, response):
        started = time.monotonic()
        name = request.policy or self.default
        if not request.state.data and not request.goal.data and not request.state.width:
            # A ping (the loop asks before each queued grasp whether the server is alive).
            response.success, response.message = False, "ping: no state or goal given"
            response.policy_points = self.policy_points(name) if name in self.predictors else 0
            return response
        try:
            if name not in self.predictors:
                raise RequestError(f"unknown policy {name!r}; serving {sorted(self.predictors)}")
            response.policy_points = self.policy_points(name)
            state = validate_cloud(request.state, "state", self.min_points, self.max_points,
                                   self.max_coordinate)
            goal = validate_cloud(request.goal, "goal", self.min_points, self.max_points,
                                  self.max_coordinate)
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
            # Whatever the model produced: only grasps the driver would execute go out.
            try:
                grasps = [self.workspace.check_grasp(g) for g in pred.grasps]
            except GraspRejected as exc:
                raise RequestError(f"{name} predicted a grasp the cell refuses: {exc}") from None
            response.grasps = [vector_to_grasp(g) for g in grasps]
        except RequestError as exc:
            response.success, response.message = False, str(exc)
            self.rejections.add(time.monotonic_ns())
            self.last_rejection = str(exc)
            self.get_logger().warning(f"rejected request: {exc}", throttle_duration_sec=2.0)
            return response
        except Exception as exc:       # a failing model must not take the server down
            response.success, response.message = False, f"prediction failed: {exc}"
            response.grasps = []
            self.failures.add(time.monotonic_ns())
            self.last_failure = response.message
            self.get_logger().error(response.message)
            return response
        response.success = True
        response.message = f"{name}: {len(grasps)} grasps" + (", done" if pred.done else "")
        response.done = bool(pred.done)
        response.inference_time = float(pred.inference_time)
        self.markers.publish(self._markers(grasps, request.state.header))
        self.latency.add(time.monotonic() - started)
        return response

    def diagnostics(self) -> list[Status]:
        name, now = self.get_name(), time.monotonic_ns()
        policies = Status(f"{name}: policies", OK,
                          f"serving {', '.join(self.predictors)} (default {self.default})",
                          {"policies": list(self.predictors), "default_policy": self.default,
                           "device": self.device}, self.device)
        p50 = self.latency.p50()
        latency = Status(
            f"{name}: latency",
            OK if not len(self.latency) else level_above(p50, self.latency_warn,
                                                         self.latency_error),
            f"p50 {p50 * 1000:.0f} ms over the last {len(self.latency)} answers"
            if len(self.latency) else "no request answered yet",
            {"p50": p50, "samples": len(self.latency), "window": self.latency.size,
             "warn": self.latency_warn, "error": self.latency_error}, self.device)
        rejected, failed = self.rejections.count(now), self.failures.count(now)
        window = self.rejections.window_s
        message = f"{self.latency.count} answered"
        if failed:
            message += f"; {failed} failed in the last {window:g} s: {self.last_failure}"
        if rejected:
            message += f"; {rejected} rejected in the last {window:g} s: {self.last_rejection}"
        requests = Status(
            f"{name}: requests",
            worst(level_above(rejected, 0, math.inf), level_above(failed, 0, 0)), message,
            {"answered": self.latency.count, "rejected": self.rejections.total,
             "failed": self.failures.total, "rejected_recent": rejected,
             "failed_recent": failed, "window_s": window, "last_rejection": self.last_rejection,
             "last_failure": self.last_failure}, self.device)
        return [policies, latency, requests]

    def _markers(self, grasps, header) -> MarkerArray:
        out = MarkerArray(markers=[Marker(action=Marker.DELETEALL, header=header)])
        for i, (x, y, z, yaw, width) in enumerate(grasps):
            m = Marker(header=header, ns="planned_grasps", id=i, type=Marker.CUBE,
                       action=Marker.ADD)
            m.pose.position.x, m.pose.position.y, m.pose.position.z = float(x), float(y), float(z)
            m.pose.orientation.z, m.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
            m.scale.x, m.scale.y, m.scale.z = max(float(width), 0.002), 0.04, 0.004
            m.color.r, m.color.g, m.color.b, m.color.a = 1.0, 0.3 * i, 0.1, 0.8
            out.markers.append(m)
        return out


def main(argv=None):
    raise SystemExit(run_node(PolicyServer, argv))


if __name__ == "__main__":
    main()
