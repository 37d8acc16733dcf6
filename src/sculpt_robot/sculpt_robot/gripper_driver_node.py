"""gripper_driver: sculpt_msgs/action/ExecuteGrasp on /sculpt/execute_grasp.

Thin ROS wiring over sculpt_robot.executor.PlanExecutor (planning from the measured pose,
cancel, e-stop, safe aborts: see there). One goal at a time (others are rejected, with the
reason logged); feedback per phase; cancel is a safe abort; /sculpt/estop (std_srvs/Trigger)
stops motion at once, then (``estop_release``) opens the fingers and lifts straight up, and
goals are refused until /sculpt/reset_estop. Grasps outside the cell config's workspace are
aborted with the limit they break, whoever sends them. Backends: ``sim`` (fake_hardware's
HardwareCommand service) or ``franky`` (a Franka through franky-control: speeds limited to the
cell's, squeezes to the commanded width, the fingertip frame set from the cell config, contact
on a descent aborts it, robot errors refuse goals until /sculpt/reset_estop, which recovers).
After each squeeze the measured hand pose and finger width go out on ``squeeze_topic``
(sculpt_msgs/Grasp): a simulated cell in follow mode applies them to its clay.
/diagnostics (every ``diagnostics_period``): ``gripper_driver: backend`` (ERROR when not
connected or the robot reports a fault), ``gripper_driver: e-stop`` (ERROR while e-stopped or
a robot fault is latched, with the reason), ``gripper_driver: gripper`` (idle/executing,
measured width and pose, grasp counts; WARN when the last grasp aborted).
"""
from __future__ import annotations

from collections import Counter

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
import time

from rclpy.node import Node
from sculpt_msgs.action import ExecuteGrasp
from sculpt_msgs.msg import Grasp
from std_srvs.srv import Trigger

from sculpt_msgs_py.cell_config import load_cell
from sculpt_msgs_py.diagnostics import ERROR, OK, WARN, Status
from sculpt_msgs_py.diagnostics_ros import attach_diagnostics
from sculpt_msgs_py.grasp import grasp_to_vector
from sculpt_msgs_py.runtime import run_node

from .backends import BackendError
from .executor import PlanExecutor

REALTIME_CONFIGS = ("enforce", "ignore")


class GripperDriver(Node):
    def __init__(self):
        super().__init__("gripper_driver")
        p = self.declare_parameter
        cell = load_cell(p("cell_config", "cell.yaml").value)
        backend = p("backend", "sim").value
        hardware_service = p("hardware_service", "/sim/hardware").value
        robot_ip = p("robot_ip", "172.16.0.2").value
        timeout = p("command_timeout", 60.0).value
        estop_release = p("estop_release", True).value
        squeeze_topic = p("squeeze_topic", "/sculpt/squeezed").value
        franky = {"realtime_config": p("realtime_config", "enforce").value,
                  "home_gripper": p("home_gripper", True).value,
                  "collision_thresholds": {
                      "torque": list(p("collision_torque_thresholds",
                                       [20.0, 20.0, 18.0, 18.0, 16.0, 14.0, 12.0]).value),
                      "force": list(p("collision_force_thresholds",
                                      [20.0, 20.0, 20.0, 25.0, 25.0, 25.0]).value)},
                  "descent_contact_force": p("descent_contact_force", 10.0).value,
                  "max_joint_dynamics_factor": p("max_joint_dynamics_factor", 0.2).value}
        connect_timeout = p("connect_timeout", 30.0).value
        diagnostics_period = p("diagnostics_period", 1.0).value
        if not timeout > 0:
            raise ValueError(f"parameter command_timeout must be > 0, got {timeout!r}")
        if franky["realtime_config"] not in REALTIME_CONFIGS:
            raise ValueError(f"parameter realtime_config must be one of {REALTIME_CONFIGS}, "
                             f"got {franky['realtime_config']!r}")
        thresholds = franky["collision_thresholds"]
        if len(thresholds["torque"]) != 7 or len(thresholds["force"]) != 6:
            raise ValueError("parameters collision_torque_thresholds (7 joints, Nm) and "
                             "collision_force_thresholds (6: force xyz N, torque xyz Nm) "
                             "have the wrong length")
        if backend == "sim":
            from .backends import RosHardwareBackend
            hw = RosHardwareBackend(self, hardware_service, ReentrantCallbackGroup(), timeout)
        elif backend == "franky":
            hw = self._connect_franky(cell, robot_ip, franky, connect_timeout)
        else:
            raise ValueError(f"parameter backend must be 'sim' or 'franky', got {backend!r}")
        self.backend_name = backend
        self.hardware_id = f"franky {robot_ip}" if backend == "franky" else \
            f"sim {hardware_service}"
        self.outcomes = Counter()       # grasp outcomes by status, for diagnostics
        self.last_outcome = None
        self.squeezes = self.create_publisher(Grasp, squeeze_topic, 10)
        self.executor_ = PlanExecutor(hw, cell, estop_release, self.get_logger().warning,
                                      on_squeeze=self._publish_squeeze)
        self.server = ActionServer(self, ExecuteGrasp, "/sculpt/execute_grasp", self.execute,
                                   goal_callback=self.on_goal,
                                   cancel_callback=lambda _: CancelResponse.ACCEPT,
                                   callback_group=ReentrantCallbackGroup())
        # The e-stop has its own group: it must never wait behind a reset that is recovering.
        self.create_service(Trigger, "/sculpt/estop", self.estop,
                            callback_group=MutuallyExclusiveCallbackGroup())
        self.create_service(Trigger, "/sculpt/reset_estop", self.reset_estop,
                            callback_group=MutuallyExclusiveCallbackGroup())
        attach_diagnostics(self, self.diagnostics, diagnostics_period)
        self.get_logger().info(f"gripper driver ({backend} backend) on /sculpt/execute_grasp")

    def _connect_franky(self, cell, robot_ip, options, timeout):
        """A connected franky backend; a robot that is not up yet is retried until timeout."""
        from .franky_backend import FrankyBackend
        deadline = time.monotonic() + timeout
        while True:
            try:
                return FrankyBackend.for_cell(cell, robot_ip, **options)
            except BackendError as exc:
                if "cannot connect" not in str(exc) or time.monotonic() > deadline:
                    raise
                self.get_logger().warning(f"{exc}; retrying", throttle_duration_sec=5.0)
                time.sleep(1.0)
                if not self.context.ok():       # Ctrl-C / SIGTERM while retrying
                    from rclpy.executors import ExternalShutdownException
                    raise ExternalShutdownException() from None

    def _publish_squeeze(self, pose, width):
        x, y, z, yaw = (float(v) for v in pose)
        self.squeezes.publish(Grasp(x=x, y=y, z=z, yaw=yaw, width=float(width)))

    def on_goal(self, goal_request):
        refusal = self.executor_.refusal()
        if refusal:
            self.get_logger().warning(f"rejecting grasp: {refusal}")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def execute(self, goal_handle):
        def feedback(phase, progress):
            goal_handle.publish_feedback(ExecuteGrasp.Feedback(phase=phase,
                                                               progress=float(progress)))

        outcome = self.executor_.execute_grasp(
            grasp_to_vector(goal_handle.request.grasp), goal_handle.request.speed_scale,
            lambda: goal_handle.is_cancel_requested, feedback)
        self.outcomes[outcome.status] += 1
        self.last_outcome = outcome
        if outcome.status == "succeeded":
            goal_handle.succeed()
        elif outcome.status == "canceled":
            goal_handle.canceled()
        else:
            goal_handle.abort()
            self.get_logger().warning(outcome.message)
        return ExecuteGrasp.Result(success=outcome.success, message=outcome.message,
                                   duration=outcome.duration)

    def diagnostics(self) -> list[Status]:
        name, ex = self.get_name(), self.executor_
        connected = bool(ex.backend.connected)
        fault = getattr(ex.backend, "fault", None) or ""    # franky: a robot error, latched
        backend = Status(f"{name}: backend", OK if connected and not fault else ERROR,
                         fault or ("connected" if connected else
                                   f"not connected ({self.hardware_id})"),
                         {"backend": self.backend_name, "connected": connected,
                          "fault": fault}, self.hardware_id)
        estopped = ex.estopped.is_set()
        estop = Status(f"{name}: e-stop", ERROR if estopped else OK,
                       (ex.refusal() or "e-stop active") if estopped else "released",
                       {"estopped": estopped, "last_error": ex.last_error}, self.hardware_id)
        state = "executing" if ex.busy.locked() else "idle"
        last = self.last_outcome
        aborted = last is not None and last.status == "aborted"
        gripper = Status(
            f"{name}: gripper", WARN if aborted else OK,
            f"{state}; last grasp aborted: {last.message}" if aborted else state,
            {"state": state, "width": ex.width if ex.width is not None else "unknown",
             "pose": ex.pose[:4],
             "last_result": f"{last.status}: {last.message}" if last else "none",
             **{f"grasps_{status}": n for status, n in sorted(self.outcomes.items())}},
            self.hardware_id)
        return [backend, estop, gripper]

    def estop(self, request, response):
        self.get_logger().warning("E-STOP requested")
        self.executor_.estop()
        self.get_logger().warning("E-STOP: motion stopped; goals refused until "
                                  "/sculpt/reset_estop")
        response.success, response.message = True, "e-stop active"
        return response

    def reset_estop(self, request, response):
        try:
            response.message = self.executor_.reset_estop()
            response.success = True
        except Exception as exc:         # e.g. the robot could not recover: stay e-stopped
            response.success, response.message = False, f"reset failed: {exc}"
            self.get_logger().error(response.message)
        return response


def main(argv=None):
    raise SystemExit(run_node(GripperDriver, argv))


if __name__ == "__main__":
    main()
