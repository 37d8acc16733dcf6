"""teach: kinesthetic demonstrations recorded on the cell (the paper's way of collecting data).

Thin ROS wiring over sculpt_robot.teach (the per-grasp state machine) and
sculpt_robot.recorder (episodes). The node never moves the arm: it samples the hand pose and
finger width at ``poll_rate`` through the driver's backend interface ("state" command) --
``backend:=sim``: the simulated cell's HardwareCommand service (``hardware_service``), where a
scripted operator (sculpt-teach-operator) moves the arm; ``backend:=franky``: the Franka through
franky-control (fingertip frame set from the cell config as gripper_driver does), guided by hand.
Do not run gripper_driver at the same time on the same arm.

Services (std_srvs/Trigger):
- ``/sculpt/teach/start``: capture the cloud before the first grasp, open a new episode
  ``<record_dir>/<shape>_<date>_<time>``;
- ``/sculpt/teach/mark``: the tightest squeeze since the last grasp is the grasp (for squeezes
  that stay wider than ``close_threshold``; narrower ones are taken on release by themselves);
- ``/sculpt/teach/end``: close the episode with the goal: ``goal`` (a name from goals_dir), or
  the final state when ``goal`` is "" (parameters, settable live).
After each grasp and the cloud after it are written, the grasp is published on
``/sculpt/teach/grasp`` (sculpt_msgs/Grasp): the operator's cue to go on. Clouds come from
cloud_fusion's ``/sculpt/capture``. /diagnostics: ``teach: demonstration`` (phase, shape,
grasps, episode, last recording latency).
"""
from __future__ import annotations

import threading

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2
from sculpt_msgs.msg import Grasp
from sculpt_msgs.srv import CaptureCloud
from std_srvs.srv import Trigger

from sculpt_msgs_py.cell_config import load_cell
from sculpt_msgs_py.conventions import format_grasp
from sculpt_msgs_py.diagnostics import OK, WARN, Status
from sculpt_msgs_py.diagnostics_ros import attach_diagnostics
from sculpt_msgs_py.goals import goals_dir, load_goal
from sculpt_msgs_py.grasp import vector_to_grasp
from sculpt_msgs_py.point_cloud2 import arrays_to_cloud, ns_to_stamp
from sculpt_msgs_py.runtime import run_node, wait_future, wait_until_ready

from .backends import BackendError
from .motion import safe_height
from .recorder import EpisodeRecorder
from .teach import ArmSample, TeachError, TeachSession, TeachSettings


class TeachNode(Node):
    def __init__(self):
        super().__init__("teach")
        p = self.declare_parameter
        cell = load_cell(p("cell_config", "cell.yaml").value)
        backend = p("backend", "sim").value
        hardware_service = p("hardware_service", "/sim/hardware").value
        robot_ip = p("robot_ip", "172.16.0.2").value
        realtime_config = p("realtime_config", "enforce").value
        record_dir = p("record_dir", "").value
        p("shape", "demo")
        p("goal", "")
        self.goals_dir = p("goals_dir", str(goals_dir())).value
        poll_rate = p("poll_rate", 20.0).value
        clear_z = p("clear_z", -1.0).value          # < 0: the cell's safe height
        settings = TeachSettings(close_threshold=p("close_threshold", 0.05).value,
                                 release_margin=p("release_margin", 0.005).value,
                                 clear_z=clear_z if clear_z >= 0 else safe_height(cell))
        self.capture_timeout = p("capture_timeout", 10.0).value
        diagnostics_period = p("diagnostics_period", 1.0).value
        if not record_dir:
            raise ValueError("parameter record_dir is required (where episodes are written)")
        if not (poll_rate > 0 and self.capture_timeout > 0):
            raise ValueError("parameters poll_rate and capture_timeout must be > 0")
        self.base_frame = cell.base_frame
        clients = ReentrantCallbackGroup()
        if backend == "sim":
            from .backends import RosHardwareBackend
            self.arm = RosHardwareBackend(self, hardware_service, clients, timeout=5.0)
        elif backend == "franky":
            # The driver's backend, for its fingertip frame and read-back; it commands nothing.
            from .franky_backend import FrankyBackend
            self.arm = FrankyBackend.for_cell(cell, robot_ip, realtime_config=realtime_config,
                                              home_gripper=False)
        else:
            raise ValueError(f"parameter backend must be 'sim' or 'franky', got {backend!r}")
        self.capture_client = self.create_client(CaptureCloud, "/sculpt/capture",
                                                 callback_group=clients)
        self.latest_camera: dict[str, PointCloud2] = {}
        cameras = MutuallyExclusiveCallbackGroup()
        for cam in cell.cameras:
            self.create_subscription(PointCloud2, cam.topic,
                                     lambda m, t=cam.topic: self.latest_camera.__setitem__(t, m),
                                     qos_profile_sensor_data, callback_group=cameras)
        self.session = TeachSession(EpisodeRecorder(record_dir, self.get_logger().warning),
                                    self.capture, settings, clock=lambda: self.get_clock().now().nanoseconds)
        self.lock = threading.Lock()       # the session: poll timer vs. the services
        self.last_latency_ms = float("nan")
        self.last_error = ""
        self.grasp_pub = self.create_publisher(Grasp, "/sculpt/teach/grasp", 10)
        services = ReentrantCallbackGroup()
        for name, handler in (("start", self.start), ("mark", self.mark), ("end", self.end)):
            self.create_service(Trigger, f"/sculpt/teach/{name}", handler,
                                callback_group=services)
        self.create_timer(1.0 / poll_rate, self.poll,
                          callback_group=MutuallyExclusiveCallbackGroup())
        attach_diagnostics(self, self.diagnostics, diagnostics_period)
        self.get_logger().info(f"teaching ({backend} backend), episodes in {record_dir}; "
                               "/sculpt/teach/start, /mark, /end")

    def capture(self, not_before_ns: int):
        if not wait_until_ready(self.capture_client, 10.0):
            raise TeachError("capture service /sculpt/capture is not available")
        req = CaptureCloud.Request(not_before=ns_to_stamp(int(not_before_ns)),
                                   timeout=float(self.capture_timeout))
        try:
            resp = wait_future(self.capture_client.call_async(req), self.capture_timeout + 10,
                               "capture")
        except TimeoutError as exc:
            raise TeachError(str(exc)) from None
        if not resp.success:
            raise TeachError(f"capture failed: {resp.message}")
        return dict(self.latest_camera), resp.cloud

    def poll(self) -> None:
        try:
            pose, width = self.arm.command("state")
        except BackendError as exc:
            self.get_logger().warning(f"reading the arm failed: {exc}", throttle_duration_sec=5.0)
            return
        if len(pose) != 4:
            return
        sample = ArmSample(self.get_clock().now().nanoseconds, tuple(pose), float(width))
        with self.lock:
            try:
                recorded = self.session.observe(sample)
            except Exception as exc:       # the capture after failed (a TeachError, or the
                # service timed out): retried on the next sample; the node keeps recording
                self.last_error = f"{type(exc).__name__}: {exc}" \
                    if not isinstance(exc, TeachError) else str(exc)
                self.get_logger().error(f"{self.last_error}; retrying",
                                        throttle_duration_sec=5.0)
                return
        if recorded is not None:
            self.last_error = ""
            self.last_latency_ms = (recorded.recorded_ns - recorded.released_ns) / 1e6
            self.grasp_pub.publish(vector_to_grasp(recorded.grasp))
            self.get_logger().info(
                f"grasp {recorded.index} ({recorded.trigger}): {format_grasp(recorded.grasp)}; "
                f"recorded {self.last_latency_ms:.0f} ms after the release (capture "
                f"{(recorded.captured_ns - recorded.released_ns) / 1e6:.0f} ms, writing "
                f"{(recorded.recorded_ns - recorded.captured_ns) / 1e6:.0f} ms)")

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
        shape = self.get_parameter("shape").value
        return self._answer(response, lambda: "recording demonstration in " + str(
            self.session.start(shape, self.get_clock().now().nanoseconds)))

    def mark(self, request, response):
        return self._answer(response, lambda: "grasp marked: " + format_grasp(
            self.session.mark(self.get_clock().now().nanoseconds)))

    def end(self, request, response):
        def close():
            name = self.get_parameter("goal").value
            goal = None
            now = self.get_clock().now().nanoseconds
            if name:
                goal = arrays_to_cloud(load_goal(name, self.goals_dir), self.base_frame, now)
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

    def diagnostics(self) -> list[Status]:
        s = self.session
        values = {"phase": s.phase, "shape": self.get_parameter("shape").value,
                  "grasps": len(s.grasps), "episode": str(s.path or ""),
                  "last_latency_ms": self.last_latency_ms, "last_error": self.last_error}
        return [Status(f"{self.get_name()}: demonstration", WARN if self.last_error else OK,
                       f"{s.phase}, {len(s.grasps)} grasps", values)]


def main(argv=None):
    raise SystemExit(run_node(TeachNode, argv))


if __name__ == "__main__":
    main()
