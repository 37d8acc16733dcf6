"""sculpt_loop: sculpt_msgs/action/Sculpt on /sculpt/sculpt.

ROS wiring only: parameters (sculpt_robot.loop_parameters), the loop (sculpt_core.loop) over
the cell's servers (sculpt_robot.cell_steps), episodes recorded with sculpt_robot.recorder.
Goal: a cloud, or ``goal_name`` from config/goals/. Feedback after every grasp with the
Chamfer distance to the goal; the result carries the final CD, EMD and Hausdorff. Cancel
cancels the grasp in progress too and ends the episode. One episode at a time. SIGINT /
SIGTERM mid-episode ends it the same way, reported as aborted ("sculpt_loop shutting down"),
with its bag closed, before the process exits. Starting the
node loads no model (no torch): policies live in policy_server.

/diagnostics (every ``diagnostics_period``): ``sculpt_loop: episode`` and ``sculpt_loop:
servers`` (sculpt_core.episode.EpisodeMonitor). For viewers: the episode's goal cloud on
/sculpt/goal_cloud and its executed grasps on /sculpt/executed_grasps (MarkerArray), both
latched. With ``record_dir``, /tf_static, /tf and /diagnostics go into the bag too.
"""
from __future__ import annotations

import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from sculpt_msgs.action import Sculpt
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from sculpt_core.cell_config import load_cell
from sculpt_core.episode import EpisodeMonitor, EpisodeOutcome
from sculpt_core.goals import load_goal
from sculpt_core.loop import LoopAborted, Observation, sculpt
from sculpt_msgs_py.diagnostics_ros import attach_diagnostics
from sculpt_msgs_py.grasp import vector_to_grasp
from sculpt_msgs_py.markers import EXECUTED, grasp_markers
from sculpt_msgs_py.parameters import declare_parameters
from sculpt_msgs_py.point_cloud2 import arrays_to_cloud, checked_xyz, cloud_size
from sculpt_msgs_py.runtime import run_node
from sculpt_msgs_py.tf import DYNAMIC_QOS, STATIC_LISTENER_QOS

from .bag import GOAL_TOPIC
from .cell_steps import CellSteps
from .loop_parameters import LoopParameters
from .recorder import EpisodeRecorder

SHUTDOWN_REASON = "sculpt_loop shutting down"
EXECUTED_TOPIC = "/sculpt/executed_grasps"  # its executed grasps, visualization_msgs markers
RESULT_FLUSH_S = 0.5     # after the episode's end: rclpy sends its result once execute returns


class SculptLoopNode(Node):
    def __init__(self):
        super().__init__("sculpt_loop")
        self.params = p = declare_parameters(self, LoopParameters)
        cell = load_cell(p.cell_config)
        self.monitor = EpisodeMonitor()
        self.recorder = EpisodeRecorder(p.record_dir, self.get_logger().warning) \
            if p.record_dir else None
        self.steps = CellSteps(self, p.timeouts(), cell.base_frame, self.monitor,
                               [c.topic for c in cell.cameras] if self.recorder else (),
                               ReentrantCallbackGroup())
        self.steps.seed = p.seed
        # the episode's goal, latched for viewers that join later; its executed grasps
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.goal_pub = self.create_publisher(PointCloud2, GOAL_TOPIC, latched)
        self.executed_pub = self.create_publisher(MarkerArray, EXECUTED_TOPIC, latched)
        self.executed: list = []
        self.steps.on_executed = self._executed
        if self.recorder is not None:
            self._record_context()
        self.busy = threading.Lock()
        self.stopping = threading.Event()
        self.server = ActionServer(self, Sculpt, "/sculpt/sculpt", self.execute,
                                   goal_callback=self.on_goal,
                                   cancel_callback=lambda _: CancelResponse.ACCEPT,
                                   callback_group=ReentrantCallbackGroup())
        attach_diagnostics(self, lambda: self.monitor.statuses(self.get_name(),
                                                               self.steps.reachable()),
                           p.diagnostics_period)
        self.get_logger().info("sculpt loop on /sculpt/sculpt")

    def _executed(self, grasp):
        self.executed.append([float(v) for v in grasp])
        self._publish_executed()

    def _publish_executed(self):
        header = Header(frame_id=self.steps.base_frame, stamp=self.get_clock().now().to_msg())
        self.executed_pub.publish(grasp_markers(self.executed, header, EXECUTED))

    def _record_context(self):
        """Episode bags hold the TF tree and the cell's diagnostics beside the clouds."""
        group = MutuallyExclusiveCallbackGroup()
        self.create_subscription(
            TFMessage, "/tf_static", lambda m: self.recorder.latched(
                "/tf_static", tuple(t.child_frame_id for t in m.transforms), m,
                self.steps.now_ns()), STATIC_LISTENER_QOS, callback_group=group)
        for msg_type, topic, qos in ((TFMessage, "/tf", DYNAMIC_QOS),
                                     (DiagnosticArray, "/diagnostics", 10)):
            self.create_subscription(
                msg_type, topic, lambda m, t=topic: self.recorder.context(
                    t, m, self.steps.now_ns()), qos, callback_group=group)

    def on_goal(self, request):
        if self.stopping.is_set():
            self.get_logger().warning("rejecting sculpt goal: the loop is shutting down")
            return GoalResponse.REJECT
        if self.busy.locked():
            self.get_logger().warning("rejecting sculpt goal: an episode is running")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def resolve_goal(self, request) -> Observation:
        """The goal cloud of the request, or the named goal; encoded once for the episode."""
        p = self.params
        if cloud_size(request.goal) > 0 or request.goal.data:
            try:
                xyz = checked_xyz(request.goal, "goal cloud", p.min_goal_points,
                                  p.max_goal_points, self.steps.base_frame)
            except ValueError as exc:
                raise LoopAborted(str(exc)) from None
            return Observation(xyz, request.goal)
        try:
            xyz = load_goal(request.goal_name, p.goals_dir or None)
        except (KeyError, ValueError) as exc:
            raise LoopAborted(f"no goal cloud and {exc.args[0]}") from None
        return Observation(xyz, arrays_to_cloud(xyz, self.steps.base_frame,
                                                self.steps.now_ns()))

    def execute(self, goal_handle):
        request = goal_handle.request
        with self.busy:
            self.monitor.start(request.goal_name or f"cloud of {cloud_size(request.goal)} "
                               "points", request.policy, self.steps.now_ns())
            interrupted = lambda: goal_handle.is_cancel_requested or self.stopping.is_set()
            self.steps.cancel_requested = interrupted
            try:
                goal = self.resolve_goal(request)
                self.goal_pub.publish(goal.message)
                self.executed = []
                self._publish_executed()
                if self.recorder is not None:
                    self.recorder.start(request.goal_name, goal.message, self.steps.now_ns())
                    self.steps.recorder = self.recorder
                result = sculpt(goal, self.steps.capture, self.steps.predict,
                                self.steps.execute_grasp,
                                self.params.loop_settings(request.max_grasps),
                                lambda rec: self._feedback(goal_handle, rec),
                                interrupted, with_emd=self.params.compute_emd,
                                confirm_policy=self.steps.confirm_policy)
                outcome = EpisodeOutcome.finished(result)
            except LoopAborted as exc:
                outcome = EpisodeOutcome.failed(exc, interrupted())
            finally:
                self.steps.recorder = None
                self.steps.cancel_requested = lambda: False
                if self.recorder is not None:
                    self.recorder.close()
            if self.stopping.is_set():
                outcome = outcome.interrupted(SHUTDOWN_REASON)
            self.monitor.end(outcome)
        return self._finish(goal_handle, outcome)

    def shutdown_gracefully(self) -> None:
        """SIGINT / SIGTERM (run_node): the running episode ends as a cancel would (its grasp
        aborted safely by the driver), reported aborted with the reason; its bag is closed."""
        self.stopping.set()
        if not self.busy.locked():
            return
        self.get_logger().warning("shutting down mid-episode: ending it first")
        if self.busy.acquire(timeout=self.params.timeouts().execute):
            self.busy.release()
            time.sleep(RESULT_FLUSH_S)

    def _feedback(self, goal_handle, record) -> None:
        goal_handle.publish_feedback(Sculpt.Feedback(
            grasp_index=record.index, grasp=vector_to_grasp(record.grasp),
            chamfer=record.chamfer, inference_time=record.inference_time))
        self.monitor.grasp_index = record.index
        self.get_logger().info(f"grasp {record.index}: CD {record.chamfer:.4f} m")

    def _finish(self, goal_handle, outcome: EpisodeOutcome):
        if outcome.status == "succeeded":
            goal_handle.succeed()
        elif outcome.status == "canceled":
            goal_handle.canceled()
            self.get_logger().warning(f"sculpt canceled: {outcome.message}")
        else:
            goal_handle.abort()
            self.get_logger().error(f"sculpt aborted: {outcome.message}")
        return Sculpt.Result(success=outcome.success, message=outcome.message,
                             grasps_executed=outcome.grasps_executed, chamfer=outcome.chamfer,
                             emd=outcome.emd, hausdorff=outcome.hausdorff)


def main(argv=None):
    raise SystemExit(run_node(SculptLoopNode, argv))


if __name__ == "__main__":
    main()
