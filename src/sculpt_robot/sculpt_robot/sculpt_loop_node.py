"""sculpt_loop: sculpt_msgs/action/Sculpt on /sculpt/sculpt.

Thin ROS wiring over sculpt_robot.loop (the loop), sculpt_robot.recorder (episodes) and
sculpt_msgs_py.goals (goal lookup). Goal: a cloud, or ``goal_name`` from config/goals/.
Loop: CaptureCloud
with not_before = end of the last grasp -> PredictGrasps with the previous executed grasp ->
ExecuteGrasp for the chunk (or only its first grasp: ``replan_each_grasp``) -> until the policy
says done, max_grasps, or ``cd_threshold``. Feedback after every grasp with the Chamfer
distance to the goal; the result carries the final CD, EMD and Hausdorff. Cancel cancels the
grasp in progress too (the driver opens the fingers and retreats) and ends the episode. With
``record_dir`` set, each episode is written as a rosbag2 directory (camera clouds, fused
clouds, grasps, goal). Every captured state is also published, latched,
on /sculpt/loop/state.

Every wait has a timeout (parameters); a grasp whose driver sends neither feedback nor result
for ``execute_stall_timeout`` (driver died) aborts the episode. Before each queued grasp of a
chunk the policy server is pinged (``policy_ping_timeout``): a chunk whose policy is gone is
not executed. At start-up, episodes in ``record_dir`` left unfinished by a killed recorder
are repaired (sculpt_robot.bag.repair_episode). The fused cloud of a capture goes to the
policy as received (no decode/encode round trip) and the goal is encoded once per episode.
Starting the node loads no model (no torch): policies live in policy_server.

/diagnostics (every ``diagnostics_period``): ``sculpt_loop: episode`` (state idle / starting /
capturing / predicting / executing, goal, policy, grasp index, the last episode's result; WARN
when the last episode aborted) and ``sculpt_loop: servers`` (capture, policy and driver
reachable; WARN when one is not: the next episode would abort).
"""
from __future__ import annotations

import threading
import time

import numpy as np
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2
from sculpt_msgs.action import ExecuteGrasp, Sculpt
from sculpt_msgs.srv import CaptureCloud, PredictGrasps

from sculpt_msgs_py.cell_config import load_cell
from sculpt_msgs_py.diagnostics import OK, WARN, Status
from sculpt_msgs_py.diagnostics_ros import attach_diagnostics
from sculpt_msgs_py.goals import goals_dir, load_goal
from sculpt_msgs_py.grasp import grasp_to_vector, vector_to_grasp
from sculpt_msgs_py.point_cloud2 import (arrays_to_cloud, checked_xyz, cloud_size,
                                         cloud_to_arrays, ns_to_stamp)
from sculpt_msgs_py.runtime import (DISCOVERY_SETTLE_S, LATCHED, make_action_client, run_node,
                                    send_goal_followed, wait_future, wait_until_ready)
from sculpt_policy.prediction import Prediction

from .loop import LoopAborted, LoopSettings, Observation, sculpt
from .recorder import EpisodeRecorder


def wait(future, timeout: float, what: str):
    try:
        return wait_future(future, timeout, what)
    except TimeoutError as exc:
        raise LoopAborted(str(exc)) from None


class SculptLoopNode(Node):
    def __init__(self):
        super().__init__("sculpt_loop")
        p = self.declare_parameter
        self.settings = LoopSettings(max_grasps=p("max_grasps", 15).value,
                                     replan_each_grasp=p("replan_each_grasp", False).value,
                                     cd_threshold=p("cd_threshold", 0.0).value,
                                     min_grasps=p("min_grasps", 0).value)
        self.capture_timeout = p("capture_timeout", 10.0).value
        self.predict_timeout = p("predict_timeout", 60.0).value
        self.execute_timeout = p("execute_timeout", 120.0).value
        self.server_wait = p("server_wait", 30.0).value
        self.execute_stall_timeout = p("execute_stall_timeout", 30.0).value
        self.policy_ping_timeout = p("policy_ping_timeout", 5.0).value
        diagnostics_period = p("diagnostics_period", 1.0).value
        for name in ("capture_timeout", "predict_timeout", "execute_timeout", "server_wait",
                     "execute_stall_timeout", "policy_ping_timeout"):
            if not self.get_parameter(name).value > 0:
                raise ValueError(f"parameter {name} must be > 0, got "
                                 f"{self.get_parameter(name).value!r}")
        if self.settings.max_grasps < 1:
            raise ValueError(f"parameter max_grasps must be >= 1, got {self.settings.max_grasps}")
        if self.settings.min_grasps < 0:
            raise ValueError(f"parameter min_grasps must be >= 0, got {self.settings.min_grasps}")
        self.goals_dir = p("goals_dir", str(goals_dir())).value
        self.record_dir = p("record_dir", "").value
        self.seed = p("seed", 0).value          # 0: random sampling; else seed*1000 + step
        self.compute_emd = p("compute_emd", True).value
        self.min_goal_points = p("min_goal_points", 64).value
        self.max_goal_points = p("max_goal_points", 200_000).value
        if not 1 <= self.min_goal_points <= self.max_goal_points:
            raise ValueError("parameters min_goal_points/max_goal_points: need 1 <= "
                             "min_goal_points <= max_goal_points")
        cell = load_cell(p("cell_config", "cell.yaml").value)
        self.base_frame = cell.base_frame
        self.recorder = EpisodeRecorder(self.record_dir, self.get_logger().warning) \
            if self.record_dir else None
        clients = ReentrantCallbackGroup()
        self.capture_client = self.create_client(CaptureCloud, "/sculpt/capture",
                                                 callback_group=clients)
        self.predict_client = self.create_client(PredictGrasps, "/sculpt/predict_grasps",
                                                 callback_group=clients)
        self.execute_client = make_action_client(self, ExecuteGrasp, "/sculpt/execute_grasp",
                                                 callback_group=clients)
        self.state_pub = self.create_publisher(PointCloud2, "/sculpt/loop/state", LATCHED)
        self.busy = threading.Lock()
        self.policy = ""
        self.predictions = 0
        self.episode = None          # the running Sculpt goal handle
        self.episode_start_ns = 0
        self._driver_gids = None     # status publishers of the driver(s) seen last grasp
        # What /diagnostics reports: the step in progress and the episode's progress.
        self.state = "idle"
        self.goal_label = ""
        self.grasp_index = 0         # of the last executed grasp (1-based, as in the feedback)
        self.last_result = None      # (status, message, grasps executed, chamfer)
        self.latest_camera: dict[str, PointCloud2] = {}
        if self.recorder is not None:
            group = MutuallyExclusiveCallbackGroup()
            for cam in cell.cameras:
                self.create_subscription(
                    PointCloud2, cam.topic,
                    lambda m, t=cam.topic: self.latest_camera.__setitem__(t, m),
                    qos_profile_sensor_data, callback_group=group)
        self.server = ActionServer(self, Sculpt, "/sculpt/sculpt", self.execute,
                                   goal_callback=self.on_goal, cancel_callback=lambda _:
                                   CancelResponse.ACCEPT, callback_group=ReentrantCallbackGroup())
        attach_diagnostics(self, self.diagnostics, diagnostics_period)
        self.get_logger().info("sculpt loop on /sculpt/sculpt")

    def diagnostics(self) -> list[Status]:
        name = self.get_name()
        values = {"state": self.state, "goal": self.goal_label,
                  "policy": self.policy or "(server default)",
                  "grasp_index": self.grasp_index}
        last = self.last_result
        if last is not None:
            values.update(last_result=f"{last[0]}: {last[1]}", last_grasps=last[2],
                          last_chamfer=last[3])
        aborted = self.state == "idle" and last is not None and last[0] == "aborted"
        if self.state == "idle":
            message = f"idle; last episode {last[0]}: {last[1]}" if last else "idle"
        else:
            message = f"{self.state} (goal {self.goal_label}, {self.grasp_index} grasps done)"
        episode = Status(f"{name}: episode", WARN if aborted else OK, message, values)
        reachable = {"capture": self.capture_client.service_is_ready(),
                     "policy": self.predict_client.service_is_ready(),
                     "driver": self.execute_client.server_is_ready()}
        missing = [k for k, up in reachable.items() if not up]
        servers = Status(f"{name}: servers", WARN if missing else OK,
                         f"not reachable: {', '.join(missing)}" if missing else "all reachable",
                         reachable)
        return [episode, servers]

    def on_goal(self, request):
        if self.busy.locked():
            self.get_logger().warning("rejecting sculpt goal: an episode is running")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def resolve_goal(self, request) -> Observation:
        """The goal cloud of the request, or the named goal; encoded once for the episode."""
        if cloud_size(request.goal) > 0 or request.goal.data:
            try:
                xyz = checked_xyz(request.goal, "goal cloud", self.min_goal_points,
                                  self.max_goal_points, self.base_frame)
            except ValueError as exc:
                raise LoopAborted(str(exc)) from None
            return Observation(xyz, request.goal)
        try:
            xyz = load_goal(request.goal_name, self.goals_dir)
        except (KeyError, ValueError) as exc:
            raise LoopAborted(f"no goal cloud and {exc.args[0]}") from None
        return Observation(xyz, arrays_to_cloud(xyz, self.base_frame,
                                                self.get_clock().now().nanoseconds))

    # --- the three steps, over ROS -------------------------------------------------------
    def capture(self, not_before_ns: int) -> Observation:
        self.state = "capturing"
        if not wait_until_ready(self.capture_client, self.server_wait):
            raise LoopAborted("capture service /sculpt/capture is not available")
        # The first state too must be taken after the goal arrived (never a stale cloud).
        not_before_ns = max(int(not_before_ns), self.episode_start_ns)
        req = CaptureCloud.Request(not_before=ns_to_stamp(not_before_ns),
                                   timeout=float(self.capture_timeout))
        resp = wait(self.capture_client.call_async(req), self.capture_timeout + 10, "capture")
        if not resp.success:
            raise LoopAborted(f"capture failed: {resp.message}")
        self.state_pub.publish(resp.cloud)
        if self.recorder is not None:
            self.recorder.state(dict(self.latest_camera), resp.cloud,
                                self.get_clock().now().nanoseconds)
        return Observation(cloud_to_arrays(resp.cloud, with_rgb=False).xyz, resp.cloud)

    def predict(self, state: Observation, goal: Observation, previous) -> Prediction:
        self.state = "predicting"
        if not wait_until_ready(self.predict_client, self.server_wait):
            raise LoopAborted("policy service /sculpt/predict_grasps is not available")
        self.predictions += 1
        seed = self.seed * 1000 + self.predictions if self.seed else 0
        req = PredictGrasps.Request(policy=self.policy, seed=seed,
                                    has_previous=previous is not None,
                                    state=self._message(state), goal=self._message(goal))
        if previous is not None:
            req.previous = vector_to_grasp(previous)
        resp = wait(self.predict_client.call_async(req), self.predict_timeout, "prediction")
        if not resp.success:
            raise LoopAborted(f"prediction failed: {resp.message}")
        grasps = np.array([grasp_to_vector(g) for g in resp.grasps]).reshape(-1, 5)
        return Prediction(grasps, resp.done, np.zeros((0, 6)), resp.inference_time)

    def _message(self, cloud: Observation):
        if cloud.message is None:
            cloud.message = arrays_to_cloud(cloud.xyz, self.base_frame,
                                            self.get_clock().now().nanoseconds)
        return cloud.message

    def _driver_ready(self) -> bool:
        """Ready, and settled when the driver is new (restarted): a stale entry of a killed
        driver keeps the client 'ready' while the new one has not yet matched us."""
        if not wait_until_ready(self.execute_client, self.server_wait):
            return False
        gids = {bytes(info.endpoint_gid) for info in
                self.get_publishers_info_by_topic("/sculpt/execute_grasp/_action/status")}
        if self._driver_gids is not None and not gids <= self._driver_gids:
            time.sleep(DISCOVERY_SETTLE_S)
        self._driver_gids = gids
        return True

    def execute_grasp(self, grasp) -> int:
        self.state = "executing"
        if not self._driver_ready():
            raise LoopAborted("gripper driver /sculpt/execute_grasp is not available")
        goal = ExecuteGrasp.Goal(grasp=vector_to_grasp(grasp), speed_scale=1.0)
        last_sign = [time.monotonic()]
        try:
            handle = send_goal_followed(
                self.execute_client, goal, lambda _: last_sign.__setitem__(0, time.monotonic()),
                30.0, on_lost=lambda: self.get_logger().warning(
                    "execute_grasp: the driver's goal response was lost (a restarted driver "
                    "not yet matched); following the goal by its feedback"))
        except TimeoutError as exc:
            raise LoopAborted(f"execute_grasp {exc}") from None
        if not handle.accepted:
            raise LoopAborted("gripper driver rejected the grasp (busy or e-stop active)")
        result = self._wait_result(handle, last_sign).result
        if self.episode is not None and self.episode.is_cancel_requested and not result.success:
            raise LoopAborted(f"canceled mid-grasp: {result.message}")
        if not result.success:
            raise LoopAborted(f"grasp failed: {result.message}")
        end = self.get_clock().now().nanoseconds
        if self.recorder is not None:
            self.recorder.grasp(vector_to_grasp(grasp), end)
        return end

    def _wait_result(self, handle, last_sign):
        """The grasp's result; LoopAborted when the driver goes silent (no feedback and no
        result for execute_stall_timeout) or the grasp overruns execute_timeout."""
        future = handle.get_result_async()
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        start = time.monotonic()
        cancel_sent = False
        while not done.wait(0.1):
            now = time.monotonic()
            episode = self.episode
            if not cancel_sent and episode is not None and episode.is_cancel_requested:
                handle.cancel_goal_async()      # the driver opens the fingers and retreats
                cancel_sent = True
                last_sign[0] = now
            if now - last_sign[0] > self.execute_stall_timeout:
                raise LoopAborted(f"gripper driver silent for {self.execute_stall_timeout} s "
                                  "mid-grasp (driver down?); check the arm before resuming")
            if now - start > self.execute_timeout:
                raise LoopAborted(f"execute_grasp: no result within {self.execute_timeout} s")
        return future.result()

    def confirm_policy(self) -> None:
        """Ping the policy server (an empty request, answered at once with success=false)."""
        try:
            wait_future(self.predict_client.call_async(PredictGrasps.Request()),
                        self.policy_ping_timeout, "policy ping")
        except TimeoutError:
            raise LoopAborted(f"policy server not answering within {self.policy_ping_timeout} s;"
                              " the rest of its chunk is not executed") from None

    # --- the action ------------------------------------------------------------------------
    def execute(self, goal_handle):
        result = Sculpt.Result()
        with self.busy:
            self.predictions = 0
            self.episode = goal_handle
            self.episode_start_ns = self.get_clock().now().nanoseconds
            self.state, self.grasp_index = "starting", 0
            request = goal_handle.request
            self.goal_label = request.goal_name or f"cloud of {cloud_size(request.goal)} points"
            try:
                goal = self.resolve_goal(goal_handle.request)
                self.policy = goal_handle.request.policy
                settings = LoopSettings(**{**self.settings.__dict__})
                if goal_handle.request.max_grasps > 0:
                    settings.max_grasps = int(goal_handle.request.max_grasps)
                if self.recorder is not None:
                    self.recorder.start(goal_handle.request.goal_name, goal.message,
                                        self.get_clock().now().nanoseconds)

                def feedback(rec):
                    goal_handle.publish_feedback(Sculpt.Feedback(
                        grasp_index=rec.index, grasp=vector_to_grasp(rec.grasp),
                        chamfer=rec.chamfer, inference_time=rec.inference_time))
                    self.grasp_index = rec.index
                    self.get_logger().info(f"grasp {rec.index}: CD {rec.chamfer:.4f} m")

                out = sculpt(goal, self.capture, self.predict, self.execute_grasp, settings,
                             feedback, lambda: goal_handle.is_cancel_requested,
                             with_emd=self.compute_emd, confirm_policy=self.confirm_policy)
            except LoopAborted as exc:
                partial = exc.partial
                if partial is not None and partial.metrics:
                    result.grasps_executed = len(partial.grasps)
                    result.chamfer = partial.metrics["chamfer"]
                    result.emd = partial.metrics.get("emd", float("nan"))
                    result.hausdorff = partial.metrics["hausdorff"]
                result.message = str(exc)
                if goal_handle.is_cancel_requested:
                    goal_handle.canceled()
                    self.get_logger().warning(f"sculpt canceled: {exc}")
                else:
                    goal_handle.abort()
                    self.get_logger().error(f"sculpt aborted: {exc}")
                self.last_result = ("canceled" if goal_handle.is_cancel_requested else
                                    "aborted", result.message, result.grasps_executed,
                                    result.chamfer if partial is not None and partial.metrics
                                    else float("nan"))
                return result
            finally:
                self.episode = None
                self.state = "idle"
                if self.recorder is not None:
                    self.recorder.close()
            result.grasps_executed = len(out.grasps)
            result.chamfer = out.metrics["chamfer"]
            result.emd = out.metrics.get("emd", float("nan"))
            result.hausdorff = out.metrics["hausdorff"]
            result.message = out.stop_reason
            if out.stop_reason == "canceled":
                goal_handle.canceled()
            else:
                result.success = True
                goal_handle.succeed()
            self.last_result = ("succeeded" if result.success else "canceled", result.message,
                                result.grasps_executed, result.chamfer)
            return result


def main(argv=None):
    raise SystemExit(run_node(SculptLoopNode, argv))


if __name__ == "__main__":
    main()
