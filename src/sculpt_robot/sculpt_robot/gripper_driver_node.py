"""gripper_driver: sculpt_msgs/action/ExecuteGrasp on /sculpt/execute_grasp.

One goal at a time (others are rejected, with the reason logged); feedback per phase; cancel is
a safe abort (fingers open, retreat); e-stop (/sculpt/estop, std_srvs/Trigger) stops motion at
once, then (``estop_release``, default on) opens the fingers and lifts straight up off the
clay, and refuses goals until /sculpt/reset_estop. Each grasp is planned from the hand's
measured pose, so a driver restarted after dying mid-squeeze first opens and lifts straight
up. Grasps outside the workspace limits of the cell config are aborted with the limit they
break, whoever sends them. The plan comes from
sculpt_robot.motion; the backend (sim: fake_hardware, franky: a Franka) executes its steps.
"""
from __future__ import annotations

import threading
import time

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from sculpt_msgs.action import ExecuteGrasp
from std_srvs.srv import Trigger
import yaml

from sculpt_msgs_py.grasp import grasp_to_vector
from sculpt_msgs_py.paths import config_path
from sculpt_msgs_py.runtime import run_node

from .backends import BackendError
from .motion import GraspRejected, Limits, abort_plan, plan_grasp, release_plan


class GripperDriver(Node):
    def __init__(self):
        super().__init__("gripper_driver")
        p = self.declare_parameter
        cell_file = p("cell_config", "cell.yaml").value
        backend = p("backend", "sim").value
        hardware_service = p("hardware_service", "/sim/hardware").value
        robot_ip = p("robot_ip", "172.16.0.2").value
        timeout = p("command_timeout", 60.0).value
        self.estop_release = p("estop_release", True).value
        if not timeout > 0:
            raise ValueError(f"parameter command_timeout must be > 0, got {timeout!r}")
        with open(config_path(cell_file)) as f:
            self.limits = Limits.from_cell(yaml.safe_load(f))
        self.hw_group = ReentrantCallbackGroup()
        if backend == "sim":
            from .backends import RosHardwareBackend
            self.backend = RosHardwareBackend(self, hardware_service, self.hw_group, timeout)
        elif backend == "franky":
            from .backends import FrankyBackend
            self.backend = FrankyBackend(robot_ip, self.limits.max_speed)
        else:
            raise ValueError(f"parameter backend must be 'sim' or 'franky', got {backend!r}")
        self.pose = (*self.limits.observation_pose, 0.0)
        self.busy = threading.Lock()
        self.estopped = threading.Event()
        self.server = ActionServer(self, ExecuteGrasp, "/sculpt/execute_grasp", self.execute,
                                   goal_callback=self.on_goal, cancel_callback=self.on_cancel,
                                   callback_group=ReentrantCallbackGroup())
        services = MutuallyExclusiveCallbackGroup()
        self.create_service(Trigger, "/sculpt/estop", self.estop, callback_group=services)
        self.create_service(Trigger, "/sculpt/reset_estop", self.reset_estop,
                            callback_group=services)
        self.get_logger().info(f"gripper driver ({backend} backend) on /sculpt/execute_grasp")

    def on_goal(self, goal_request):
        if self.estopped.is_set():
            self.get_logger().warning("rejecting grasp: e-stop is active "
                                      "(call /sculpt/reset_estop)")
            return GoalResponse.REJECT
        if self.busy.locked():
            self.get_logger().warning("rejecting grasp: another grasp is executing")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def on_cancel(self, _):
        return CancelResponse.ACCEPT

    def _run(self, steps, goal_handle=None, start_progress=0.0, stoppable=True):
        stopped = self.estopped.is_set if stoppable else (lambda: False)
        for i, step in enumerate(steps):
            if goal_handle is not None:
                if goal_handle.is_cancel_requested:
                    return "canceled"
                goal_handle.publish_feedback(ExecuteGrasp.Feedback(
                    phase=step.phase, progress=float(start_progress + i / len(steps))))
            if stopped():
                return "e-stop"
            if step.command == "wait":
                deadline = time.monotonic() + step.duration
                while time.monotonic() < deadline:
                    if stopped():
                        return "e-stop"
                    if goal_handle is not None and goal_handle.is_cancel_requested:
                        return "canceled"
                    time.sleep(0.01)
                continue
            pose, _ = self.backend.command(step.command, step.pose, step.width, step.speed,
                                           step.force)
            self.pose = tuple(pose)
        return None

    def execute(self, goal_handle):
        t0 = time.monotonic()
        result = ExecuteGrasp.Result()
        if not self.busy.acquire(blocking=False):
            goal_handle.abort()
            result.message = "another grasp is executing"
            return result
        try:
            grasp = grasp_to_vector(goal_handle.request.grasp)
            try:
                self._refresh_pose()
                plan = plan_grasp(grasp, self.limits, goal_handle.request.speed_scale,
                                  start_pose=self.pose[:4])
            except (BackendError, GraspRejected) as exc:
                goal_handle.abort()
                rejected = isinstance(exc, GraspRejected)
                result.message = f"{'rejected' if rejected else 'hardware unavailable'}: {exc}"
                self.get_logger().warning(result.message)
                return result
            try:
                stopped = self._run(plan, goal_handle)
            except BackendError as exc:
                stopped = f"hardware error: {exc}"
            if self.estopped.is_set():
                stopped = "e-stop"
                if self.estop_release:      # motion has stopped; now free the clay, slowly
                    self._release_after_estop()
            if stopped == "canceled":
                self._safe_abort()
                goal_handle.canceled()
                result.message = "canceled: fingers opened and retreated"
            elif stopped is not None:
                if stopped != "e-stop":
                    self._safe_abort()
                goal_handle.abort()
                result.message = ("e-stop: motion stopped" +
                                  (", fingers opened and lifted" if self.estop_release else "")
                                  if stopped == "e-stop" else stopped)
            else:
                goal_handle.publish_feedback(ExecuteGrasp.Feedback(phase="retreat", progress=1.0))
                goal_handle.succeed()
                result.success = True
                result.message = "executed"
            result.duration = time.monotonic() - t0
            return result
        finally:
            self.busy.release()

    def _safe_abort(self):
        try:
            self._run(abort_plan(self.pose[:4], self.limits))
        except BackendError as exc:
            self.get_logger().error(f"safe abort failed: {exc}")

    def _refresh_pose(self):
        """The hand's measured pose (the backend's state), kept when it reports none."""
        self.pose = tuple(self.backend.command("state")[0]) or self.pose

    def _release_after_estop(self):
        try:
            self._refresh_pose()
            self._run(release_plan(self.pose[:4], self.limits), stoppable=False)
        except BackendError as exc:
            self.get_logger().error(f"release after e-stop failed: {exc}")

    def estop(self, request, response):
        self.estopped.set()
        self.get_logger().warning("E-STOP requested")
        try:
            self.backend.command("stop")
        except BackendError as exc:
            self.get_logger().error(f"e-stop: {exc}")
        self.get_logger().warning("E-STOP: motion stopped; goals refused until "
                                  "/sculpt/reset_estop")
        response.success, response.message = True, "e-stop active"
        return response

    def reset_estop(self, request, response):
        self.estopped.clear()
        response.success, response.message = True, "e-stop cleared"
        return response


def main(argv=None):
    raise SystemExit(run_node(GripperDriver, argv))


if __name__ == "__main__":
    main()
