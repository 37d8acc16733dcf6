"""teach: kinesthetic demonstrations recorded on the cell (the paper's way of collecting data).

ROS wiring only, over sculpt_robot.teach (the per-grasp state machine) and
sculpt_robot.recorder (episodes); parameters: sculpt_robot.arm_parameters.TeachParameters.
The node never moves the arm: it samples the hand pose and finger width at ``poll_rate``
through the arm port (``backend:=sim``: the simulated cell's HardwareCommand service, where a
scripted operator, sculpt-teach-operator, moves the arm; ``backend:=franky``: the Franka
through franky-control, fingertip frame set from the cell config as gripper_driver does,
guided by hand). Do not run gripper_driver at the same time on the same arm.

Services (std_srvs/Trigger): ``/sculpt/teach/start`` (capture the cloud before the first
grasp, open ``<record_dir>/<shape>_<date>_<time>``), ``/sculpt/teach/mark`` (the tightest
squeeze since the last grasp is the grasp: for squeezes wider than ``close_threshold``),
``/sculpt/teach/end`` (close the episode with the goal: ``goal``, or the final state when
it is ""). After each grasp and the cloud after it are written, the grasp is published on
``/sculpt/teach/grasp`` (sculpt_msgs/Grasp): the operator's cue to go on. /diagnostics:
``teach: demonstration`` (phase, shape, grasps, episode, last recording latency).
"""
from __future__ import annotations

import threading

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from sculpt_msgs.msg import Grasp
from std_srvs.srv import Trigger

from sculpt_core.arm import BackendError
from sculpt_core.cell_config import load_cell
from sculpt_core.conventions import format_grasp
from sculpt_core.goals import load_goal
from sculpt_core.motion import safe_height
from sculpt_msgs_py.cell_clients import CameraCache, CaptureClient, CaptureFailed
from sculpt_msgs_py.diagnostics_ros import attach_diagnostics
from sculpt_msgs_py.grasp import vector_to_grasp
from sculpt_msgs_py.parameters import declare_parameters
from sculpt_msgs_py.point_cloud2 import arrays_to_cloud
from sculpt_msgs_py.runtime import run_node

from .arm_parameters import TeachParameters
from .backends import make_arm
from .recorder import EpisodeRecorder
from .teach import ArmSample, TeachError, TeachSession, TeachSettings


class TeachNode(Node):
    def __init__(self):
        super().__init__("teach")
        self.params = p = declare_parameters(self, TeachParameters)
        cell = load_cell(p.cell_config)
        self.base_frame = cell.base_frame
        clients = ReentrantCallbackGroup()
        # The driver's arm, for its fingertip frame and read-back; it commands nothing.
        self.arm = make_arm(self, p, cell, clients, home_gripper=False)
        self.captures = CaptureClient(self, clients)
        self.cameras = CameraCache(self, [c.topic for c in cell.cameras],
                                   MutuallyExclusiveCallbackGroup())
        settings = TeachSettings(p.close_threshold, p.release_margin,
                                 p.clear_z if p.clear_z >= 0 else safe_height(cell))
        self.session = TeachSession(EpisodeRecorder(p.record_dir, self.get_logger().warning),
                                    self.capture, settings, clock=self.now_ns)
        self.lock = threading.Lock()       # the session: poll timer vs. the services
        self.last_latency_ms = float("nan")
        self.last_error = ""
        self.grasp_pub = self.create_publisher(Grasp, "/sculpt/teach/grasp", 10)
        for name, handler in (("start", self.start), ("mark", self.mark), ("end", self.end)):
            self.create_service(Trigger, f"/sculpt/teach/{name}", handler,
                                callback_group=ReentrantCallbackGroup())
        self.create_timer(1.0 / p.poll_rate, self.poll,
                          callback_group=MutuallyExclusiveCallbackGroup())
        attach_diagnostics(self, lambda: self.session.statuses(
            self.get_name(), self.parameter("shape"), self.last_latency_ms, self.last_error),
            p.diagnostics_period)
        self.get_logger().info(f"teaching ({p.backend} backend), episodes in {p.record_dir}; "
                               "/sculpt/teach/start, /mark, /end")

    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def parameter(self, name: str):
        """``shape`` and ``goal`` are read when used: they are settable live."""
        return self.get_parameter(name).value

    def capture(self, not_before_ns: int):
        try:
            cloud = self.captures.capture(not_before_ns, self.params.capture_timeout, 10.0)
        except CaptureFailed as exc:
            raise TeachError(str(exc)) from None
        return self.cameras.snapshot(), cloud

    def poll(self) -> None:
        try:
            state = self.arm.state()
        except BackendError as exc:
            self.get_logger().warning(f"reading the arm failed: {exc}", throttle_duration_sec=5.0)
            return
        if state.pose is None:
            return
        with self.lock:
            try:
                recorded = self.session.observe(ArmSample(self.now_ns(), state.pose.as_tuple(),
                                                          float(state.width)))
            except Exception as exc:       # the capture after failed: retried on the next
                # sample; the node keeps recording
                self.last_error = str(exc) if isinstance(exc, TeachError) else \
                    f"{type(exc).__name__}: {exc}"
                self.get_logger().error(f"{self.last_error}; retrying", throttle_duration_sec=5.0)
                return
        if recorded is not None:
            self.last_error = ""
            self.last_latency_ms = (recorded.recorded_ns - recorded.released_ns) / 1e6
            self.grasp_pub.publish(vector_to_grasp(recorded.grasp))
            self.get_logger().info(f"grasp {recorded.index} ({recorded.trigger}): "
                                   f"{format_grasp(recorded.grasp)}; {recorded.timing()}")

    def _answer(self, response, action):
        with self.lock:
            try:
                response.message = action()
                response.success = True
            except (TeachError, KeyError, ValueError) as exc:
                response.success, response.message = False, str(exc.args[0])
        (self.get_logger().info if response.success else self.get_logger().warning)(
            response.message)
        return response

    def start(self, request, response):
        return self._answer(response, lambda: "recording demonstration in " + str(
            self.session.start(self.parameter("shape"), self.now_ns())))

    def mark(self, request, response):
        return self._answer(response, lambda: "grasp marked: " + format_grasp(
            self.session.mark(self.now_ns())))

    def end(self, request, response):
        def close():
            name, now = self.parameter("goal"), self.now_ns()
            goal = arrays_to_cloud(load_goal(name, self.params.goals_dir or None),
                                   self.base_frame, now) if name else None
            count = len(self.session.grasps)
            path = self.session.end(goal, now)
            return (f"demonstration of {count} grasps written to {path} (goal: "
                    f"{name or 'its final state'})")
        return self._answer(response, close)

    def close(self) -> None:
        """At shutdown (run_node): a demonstration in progress stays an unfinished episode,
        repaired at the next start; the Franka connection is dropped."""
        close = getattr(self.arm, "close", None)
        if close is not None:
            close()


def main(argv=None):
    raise SystemExit(run_node(TeachNode, argv))


if __name__ == "__main__":
    main()
