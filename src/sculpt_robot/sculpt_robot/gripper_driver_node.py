"""gripper_driver: sculpt_msgs/action/ExecuteGrasp on /sculpt/execute_grasp.

ROS wiring only, over sculpt_core.executor.PlanExecutor (planning from the measured pose,
cancel, e-stop, safe aborts: see there) and an arm from sculpt_robot.backends (``sim``:
fake_hardware's HardwareCommand service; ``franky``: a Franka through franky-control).
Parameters: sculpt_robot.arm_parameters.DriverParameters. One goal at a time (others are
rejected, with the reason logged); feedback per phase; cancel is a safe abort, and so is
SIGINT / SIGTERM mid-grasp: the process exits once the hand is out of the clay;
/sculpt/estop (std_srvs/Trigger) stops motion at once, then (``estop_release``) opens the
fingers and lifts straight up, and goals are refused until /sculpt/reset_estop. Grasps
outside the cell config's workspace are aborted with the limit they break, whoever sends
them. After each squeeze the measured hand pose and finger width go out on ``squeeze_topic``
(sculpt_msgs/Grasp). /diagnostics: ``gripper_driver: backend``, ``: e-stop``, ``: gripper``
(PlanExecutor.statuses). Every ``tf_period`` the measured state goes out as the fingertip
frame (base -> sculpt_fingertips, /tf) and, from a backend that reads joints (franky), as
/joint_states (franka_description's names for ``arm_id``), for robot_state_publisher; the sim
backend is read between grasps only (its state is a service call to the simulator).
"""
from __future__ import annotations

import threading
import time

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import JointState
from sculpt_msgs.action import ExecuteGrasp
from sculpt_msgs.msg import Grasp
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage

from sculpt_core.cell_config import load_cell
from sculpt_core.executor import PlanExecutor
from sculpt_core.frames import fingertip_transform
from sculpt_msgs_py.diagnostics_ros import attach_diagnostics
from sculpt_msgs_py.grasp import grasp_to_vector
from sculpt_msgs_py.parameters import declare_parameters
from sculpt_msgs_py.runtime import run_node
from sculpt_msgs_py.tf import DYNAMIC_QOS, tf_message

from .arm_parameters import DriverParameters
from .backends import hardware_id, make_arm

RESULT_FLUSH_S = 0.5     # after the grasp's end: rclpy sends its result once execute returns


class GripperDriver(Node):
    def __init__(self):
        super().__init__("gripper_driver")
        p = declare_parameters(self, DriverParameters)
        cell = load_cell(p.cell_config)
        arm = make_arm(self, p, cell, ReentrantCallbackGroup(), **p.franky_options())
        self.backend_name, self.hardware_id = p.backend, hardware_id(p)
        self.shutdown_wait = p.shutdown_wait
        self.stopping = threading.Event()     # shutting down: the grasp aborts, goals refused
        self.squeezes = self.create_publisher(Grasp, p.squeeze_topic, 10)
        self.executor_ = PlanExecutor(arm, cell, p.estop_release, self.get_logger().warning,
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
        self.cell, self.arm_id = cell, p.arm_id
        self.tf_pub = self.create_publisher(TFMessage, "/tf", DYNAMIC_QOS)
        self.joints_pub = self.create_publisher(JointState, "/joint_states", 10)
        self.create_timer(p.tf_period, self._publish_state,
                          callback_group=MutuallyExclusiveCallbackGroup())
        attach_diagnostics(self, lambda: self.executor_.statuses(
            self.get_name(), self.backend_name, self.hardware_id), p.diagnostics_period)
        self.get_logger().info(f"gripper driver ({p.backend} backend) on /sculpt/execute_grasp")

    def _publish_squeeze(self, pose, width):
        self.squeezes.publish(Grasp(x=pose.x, y=pose.y, z=pose.z, yaw=pose.yaw,
                                    width=float(width)))

    def _publish_state(self):
        if self.stopping.is_set():
            return
        arm = self.executor_.arm
        if hasattr(arm, "state_async"):      # a service call: never waited on, never mid-grasp
            if not self.executor_.busy.locked():
                arm.state_async(self._publish_measured)
            return
        try:
            state = arm.state()
        except Exception:          # not connected, faulted: diagnostics say so
            return
        self._publish_measured(state)

    def _publish_measured(self, state):
        if state.pose is None:
            return
        stamp = self.get_clock().now().to_msg()
        tcp = fingertip_transform(self.cell, *state.pose.as_tuple())
        self.tf_pub.publish(tf_message([tcp], stamp))
        if state.joints is not None and len(state.joints) == 7 and state.width is not None:
            names = [f"{self.arm_id}_joint{i}" for i in range(1, 8)] + \
                [f"{self.arm_id}_finger_joint{i}" for i in (1, 2)]
            msg = JointState(name=names, position=[*map(float, state.joints),
                                                   state.width / 2, state.width / 2])
            msg.header.stamp = stamp
            self.joints_pub.publish(msg)

    def on_goal(self, goal_request):
        refusal = "the driver is shutting down" if self.stopping.is_set() else \
            self.executor_.refusal()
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
            lambda: goal_handle.is_cancel_requested or self.stopping.is_set(), feedback)
        if self.stopping.is_set() and outcome.status == "canceled":
            outcome.status = "aborted"
            outcome.message = f"gripper_driver shutting down: {outcome.message}"
        if outcome.status == "succeeded":
            goal_handle.succeed()
        elif outcome.status == "canceled":
            goal_handle.canceled()
        else:
            goal_handle.abort()
            self.get_logger().warning(outcome.message)
        return ExecuteGrasp.Result(success=outcome.success, message=outcome.message,
                                   duration=outcome.duration)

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

    def shutdown_gracefully(self) -> None:
        """SIGINT / SIGTERM (run_node): a grasp under way is aborted as a cancel is (fingers
        opened, hand retreated), and the process exits once the hand is out of the clay."""
        self.stopping.set()
        if not self.executor_.busy.locked():
            return
        self.get_logger().warning("shutting down mid-grasp: opening and retreating first")
        if self.executor_.busy.acquire(timeout=self.shutdown_wait):
            self.executor_.busy.release()
            time.sleep(RESULT_FLUSH_S)
        else:
            self.get_logger().error(f"the grasp did not end within {self.shutdown_wait} s of "
                                    "the shutdown request")

    def close(self) -> None:
        """At shutdown (run_node): the robot connection is dropped."""
        close = getattr(self.executor_.arm, "close", None)
        if close is not None:
            close()


def main(argv=None):
    raise SystemExit(run_node(GripperDriver, argv))


if __name__ == "__main__":
    main()
