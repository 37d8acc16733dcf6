"""sculpt_loop: sculpt_msgs/action/Sculpt on /sculpt/sculpt.

Goal: a cloud, or ``goal_name`` from config/goals/. Loop (sculpt_robot.loop): CaptureCloud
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
are repaired (sculpt_robot.bag.repair_episode).
"""
from __future__ import annotations

import threading
import time
from datetime import datetime
from pathlib import Path

import numpy as np
import yaml
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2
from sculpt_msgs.action import ExecuteGrasp, Sculpt
from sculpt_msgs.srv import CaptureCloud, PredictGrasps

from sculpt_msgs_py.grasp import grasp_to_vector, vector_to_grasp
from sculpt_msgs_py.paths import config_dir, config_path
from sculpt_msgs_py.point_cloud2 import (arrays_to_cloud, checked_xyz, cloud_size,
                                         cloud_to_arrays, ns_to_stamp)
from sculpt_msgs_py.runtime import (DISCOVERY_SETTLE_S, make_action_client, run_node,
                                    wait_future, wait_until_ready)
from sculpt_perception.cloud_fusion_node import LATCHED
from sculpt_policy.inference import Prediction

from .bag import (FUSED_TOPIC, GOAL_TOPIC, GRASP_TOPIC, EpisodeWriter, is_finished,
                  repair_episode)
from .loop import LoopAborted, LoopSettings, sculpt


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
                                     cd_threshold=p("cd_threshold", 0.0).value)
        self.capture_timeout = p("capture_timeout", 10.0).value
        self.predict_timeout = p("predict_timeout", 60.0).value
        self.execute_timeout = p("execute_timeout", 120.0).value
        self.server_wait = p("server_wait", 30.0).value
        self.execute_stall_timeout = p("execute_stall_timeout", 30.0).value
        self.policy_ping_timeout = p("policy_ping_timeout", 5.0).value
        for name in ("capture_timeout", "predict_timeout", "execute_timeout", "server_wait",
                     "execute_stall_timeout", "policy_ping_timeout"):
            if not self.get_parameter(name).value > 0:
                raise ValueError(f"parameter {name} must be > 0, got "
                                 f"{self.get_parameter(name).value!r}")
        if self.settings.max_grasps < 1:
            raise ValueError(f"parameter max_grasps must be >= 1, got {self.settings.max_grasps}")
        self.goals_dir = Path(p("goals_dir", str(config_dir() / "goals")).value)
        self.record_dir = p("record_dir", "").value
        self.compute_emd = p("compute_emd", True).value
        self.min_goal_points = p("min_goal_points", 64).value
        self.max_goal_points = p("max_goal_points", 200_000).value
        if not 1 <= self.min_goal_points <= self.max_goal_points:
            raise ValueError("parameters min_goal_points/max_goal_points: need 1 <= "
                             "min_goal_points <= max_goal_points")
        cell_file = p("cell_config", "cell.yaml").value
        with open(config_path(cell_file)) as f:
            self.cell = yaml.safe_load(f)
        self.base_frame = self.cell["base_frame"]
        if self.record_dir:
            self._repair_unfinished(Path(self.record_dir))
        clients = ReentrantCallbackGroup()
        self.capture_client = self.create_client(CaptureCloud, "/sculpt/capture",
                                                 callback_group=clients)
        self.predict_client = self.create_client(PredictGrasps, "/sculpt/predict_grasps",
                                                 callback_group=clients)
        self.execute_client = make_action_client(self, ExecuteGrasp, "/sculpt/execute_grasp",
                                                 callback_group=clients)
        self.state_pub = self.create_publisher(PointCloud2, "/sculpt/loop/state", LATCHED)
        self.busy = threading.Lock()
        self.writer: EpisodeWriter | None = None
        self.policy = ""
        self.episode = None          # the running Sculpt goal handle
        self.episode_start_ns = 0
        self._driver_gids = None     # status publishers of the driver(s) seen last grasp
        self.latest_camera: dict[str, PointCloud2] = {}
        if self.record_dir:
            group = MutuallyExclusiveCallbackGroup()
            for cam in self.cell["cameras"]:
                self.create_subscription(
                    PointCloud2, cam["topic"],
                    lambda m, t=cam["topic"]: self.latest_camera.__setitem__(t, m),
                    qos_profile_sensor_data, callback_group=group)
        self.server = ActionServer(self, Sculpt, "/sculpt/sculpt", self.execute,
                                   goal_callback=self.on_goal, cancel_callback=lambda _:
                                   CancelResponse.ACCEPT, callback_group=ReentrantCallbackGroup())
        self.get_logger().info("sculpt loop on /sculpt/sculpt")

    def _repair_unfinished(self, record_dir: Path) -> None:
        if not record_dir.is_dir():
            return
        for path in sorted(record_dir.iterdir()):
            if path.is_dir() and not path.name.endswith(".unfinished") \
                    and not is_finished(path) and any(path.glob("*.mcap")):
                try:
                    kept = repair_episode(path)
                    self.get_logger().warning(f"repaired unfinished episode {path} "
                                              f"({kept} messages; original kept as "
                                              f"{path.name}.unfinished)")
                except Exception as exc:
                    self.get_logger().error(f"could not repair episode {path}: {exc}")

    def on_goal(self, request):
        if self.busy.locked():
            self.get_logger().warning("rejecting sculpt goal: an episode is running")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def resolve_goal(self, request) -> np.ndarray:
        if cloud_size(request.goal) > 0 or request.goal.data:
            try:
                return checked_xyz(request.goal, "goal cloud", self.min_goal_points,
                                   self.max_goal_points, self.base_frame)
            except ValueError as exc:
                raise LoopAborted(str(exc)) from None
        name = request.goal_name.strip().lower()
        path = self.goals_dir / f"{name}.npy"
        if not name or not path.is_file():
            known = sorted(p.stem for p in self.goals_dir.glob("*.npy"))
            raise LoopAborted(f"no goal cloud and unknown goal_name {request.goal_name!r} "
                              f"(known: {known})")
        return np.load(path).astype(np.float32)

    # --- the three steps, over ROS -------------------------------------------------------
    def capture(self, not_before_ns: int) -> np.ndarray:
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
        if self.writer is not None:
            stamp = self.get_clock().now().nanoseconds
            for topic, msg in self.latest_camera.items():
                self.writer.write(topic, msg, stamp)
            self.writer.write(FUSED_TOPIC, resp.cloud, stamp)
        return cloud_to_arrays(resp.cloud, with_rgb=False).xyz

    def predict(self, state, goal, previous) -> Prediction:
        if not wait_until_ready(self.predict_client, self.server_wait):
            raise LoopAborted("policy service /sculpt/predict_grasps is not available")
        req = PredictGrasps.Request(policy=self.policy, seed=0,
                                    has_previous=previous is not None)
        req.state = arrays_to_cloud(state, self.base_frame, self.get_clock().now().nanoseconds)
        req.goal = arrays_to_cloud(goal, self.base_frame, self.get_clock().now().nanoseconds)
        if previous is not None:
            req.previous = vector_to_grasp(previous)
        resp = wait(self.predict_client.call_async(req), self.predict_timeout, "prediction")
        if not resp.success:
            raise LoopAborted(f"prediction failed: {resp.message}")
        grasps = np.array([grasp_to_vector(g) for g in resp.grasps]).reshape(-1, 5)
        return Prediction(grasps, resp.done, np.zeros((0, 6)), resp.inference_time)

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
        if not self._driver_ready():
            raise LoopAborted("gripper driver /sculpt/execute_grasp is not available")
        goal = ExecuteGrasp.Goal(grasp=vector_to_grasp(grasp), speed_scale=1.0)
        last_sign = [time.monotonic()]
        handle = wait(self.execute_client.send_goal_async(
            goal, feedback_callback=lambda _: last_sign.__setitem__(0, time.monotonic())),
            30.0, "execute_grasp goal")
        if not handle.accepted:
            raise LoopAborted("gripper driver rejected the grasp (busy or e-stop active)")
        result = self._wait_result(handle, last_sign).result
        if self.episode is not None and self.episode.is_cancel_requested and not result.success:
            raise LoopAborted(f"canceled mid-grasp: {result.message}")
        if not result.success:
            raise LoopAborted(f"grasp failed: {result.message}")
        end = self.get_clock().now().nanoseconds
        if self.writer is not None:
            self.writer.write(GRASP_TOPIC, vector_to_grasp(grasp), end)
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
            self.writer = None
            self.episode = goal_handle
            self.episode_start_ns = self.get_clock().now().nanoseconds
            try:
                goal = self.resolve_goal(goal_handle.request)
                self.policy = goal_handle.request.policy
                settings = LoopSettings(**{**self.settings.__dict__})
                if goal_handle.request.max_grasps > 0:
                    settings.max_grasps = int(goal_handle.request.max_grasps)
                if self.record_dir:
                    name = goal_handle.request.goal_name or "goal"
                    path = Path(self.record_dir) / \
                        f"{name}_{datetime.now().strftime('%Y%m%d_%H%M%S')}"
                    self.writer = EpisodeWriter(path)
                    self.writer.write(GOAL_TOPIC, arrays_to_cloud(goal, self.base_frame, 0),
                                      self.get_clock().now().nanoseconds)

                def feedback(rec):
                    goal_handle.publish_feedback(Sculpt.Feedback(
                        grasp_index=rec.index, grasp=vector_to_grasp(rec.grasp),
                        chamfer=rec.chamfer, inference_time=rec.inference_time))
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
                return result
            finally:
                self.episode = None
                if self.writer is not None:
                    self.writer.close()
                    self.writer = None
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
            return result


def main(argv=None):
    raise SystemExit(run_node(SculptLoopNode, argv))


if __name__ == "__main__":
    main()
