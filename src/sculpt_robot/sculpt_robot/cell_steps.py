"""The loop's three steps over ROS, for the sculpt_loop node: capture (cloud_fusion),
predict (policy_server), execute (gripper_driver), every wait bounded, every failure a
LoopAborted naming the server and the reason.

Captured states go out latched on /sculpt/loop/state and, with a recorder, into the episode
with the camera clouds behind them. The fused cloud of a capture goes to the policy as received
(no decode/encode round trip) and the goal is encoded once per episode. A grasp is watched: a
driver that sends neither feedback nor result for ``execute_stall_timeout`` is down; a driver
seen restarted since the last grasp is given time to match us; a goal whose accept answer a
restarted driver dropped is followed by its feedback.
"""
from __future__ import annotations

import threading
from typing import Callable

import numpy as np
from sculpt_msgs.action import ExecuteGrasp
from sculpt_msgs.srv import PredictGrasps

from sculpt_core.episode import EndpointWatch, EpisodeMonitor, GraspWatchdog, prediction_seed
from sculpt_core.loop import LoopAborted, Observation
from sculpt_core.prediction import Prediction
from sculpt_msgs_py.cell_clients import CameraCache, CaptureClient, CaptureFailed
from sculpt_msgs_py.goal_client import GoalClient
from sculpt_msgs_py.grasp import grasp_to_vector, vector_to_grasp
from sculpt_msgs_py.point_cloud2 import arrays_to_cloud, cloud_to_arrays
from sculpt_msgs_py.runtime import DISCOVERY_SETTLE_S, LATCHED, wait_future, wait_until_ready

from .loop_parameters import StepTimeouts

PREDICT_SERVICE = "/sculpt/predict_grasps"
EXECUTE_ACTION = "/sculpt/execute_grasp"
STATE_TOPIC = "/sculpt/loop/state"


def _wait(future, timeout: float, what: str):
    try:
        return wait_future(future, timeout, what)
    except TimeoutError as exc:
        raise LoopAborted(str(exc)) from None


class CellSteps:
    def __init__(self, node, timeouts: StepTimeouts, base_frame: str, monitor: EpisodeMonitor,
                 camera_topics=(), callback_group=None):
        from sensor_msgs.msg import PointCloud2
        self.node, self.timeouts, self.base_frame = node, timeouts, base_frame
        self.monitor = monitor
        self.capture_client = CaptureClient(node, callback_group)
        self.predict_client = node.create_client(PredictGrasps, PREDICT_SERVICE,
                                                 callback_group=callback_group)
        self.grasps = GoalClient(node, ExecuteGrasp, EXECUTE_ACTION, callback_group)
        self.cameras = CameraCache(node, camera_topics, callback_group) if camera_topics \
            else None
        self.state_pub = node.create_publisher(PointCloud2, STATE_TOPIC, LATCHED)
        self.driver = EndpointWatch()
        self.policy = EndpointWatch()
        self.recorder = None          # the running episode's EpisodeRecorder, or None
        self.on_executed = lambda grasp: None     # each grasp the driver executed
        # whether the running episode is to end (its cancel, or the node's shutdown)
        self.cancel_requested: Callable[[], bool] = lambda: False
        self.seed = 0                 # the episode's seed (0: random sampling)

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def reachable(self) -> dict[str, bool]:
        return {"capture": self.capture_client.ready(),
                "policy": self.predict_client.service_is_ready(),
                "driver": self.grasps.server_is_ready()}

    def message(self, cloud: Observation):
        """The cloud as a PointCloud2 in the base frame (encoded once, then kept)."""
        if cloud.message is None:
            cloud.message = arrays_to_cloud(cloud.xyz, self.base_frame, self.now_ns())
        return cloud.message

    # --- the three steps -----------------------------------------------------------------
    def capture(self, not_before_ns: int) -> Observation:
        self.monitor.state = "capturing"
        # The first state too must be taken after the goal arrived (never a stale cloud).
        not_before_ns = max(int(not_before_ns), self.monitor.start_ns)
        try:
            cloud = self.capture_client.capture(not_before_ns, self.timeouts.capture,
                                                self.timeouts.server_wait)
        except CaptureFailed as exc:
            raise LoopAborted(str(exc)) from None
        self.state_pub.publish(cloud)
        if self.recorder is not None:
            self.recorder.state(self.cameras.snapshot() if self.cameras else {}, cloud,
                                self.now_ns())
        return Observation(cloud_to_arrays(cloud, with_rgb=False).xyz, cloud)

    def predict(self, state: Observation, goal: Observation, previous) -> Prediction:
        self.monitor.state = "predicting"
        if not wait_until_ready(self.predict_client, self.timeouts.server_wait):
            raise LoopAborted(f"policy_server ({PREDICT_SERVICE}) is not available")
        if self.monitor.predictions == 0:
            self.policy = EndpointWatch()         # the server this episode's plans come from
        self._same_policy_server()
        self.monitor.predictions += 1
        request = PredictGrasps.Request(
            policy=self.monitor.policy, seed=prediction_seed(self.seed, self.monitor.predictions),
            has_previous=previous is not None, state=self.message(state),
            goal=self.message(goal))
        if previous is not None:
            request.previous = vector_to_grasp(previous)
        response = _wait(self.predict_client.call_async(request), self.timeouts.predict,
                         "policy_server prediction")
        if not response.success:
            raise LoopAborted(f"prediction failed: {response.message}")
        grasps = np.array([grasp_to_vector(g) for g in response.grasps]).reshape(-1, 5)
        return Prediction(grasps, response.done, np.zeros((0, 6)), response.inference_time)

    def confirm_policy(self) -> None:
        """Ping the policy server (an empty request, answered at once with success=false)."""
        self._same_policy_server()
        try:
            wait_future(self.predict_client.call_async(PredictGrasps.Request()),
                        self.timeouts.policy_ping, "policy ping")
        except TimeoutError:
            raise LoopAborted(f"policy_server not answering within "
                              f"{self.timeouts.policy_ping} s; the rest of its chunk is not "
                              "executed") from None

    def _same_policy_server(self) -> None:
        """LoopAborted when another policy_server process answers than the one this episode
        started with (a respawned one): its plans were for the states the dead one saw. The
        server's identity: the DDS GIDs of its reply writer (rr/<service>Reply, the ROS 2 DDS
        naming of a service's topics)."""
        endpoints = {bytes(info.endpoint_gid) for info in self.node.get_publishers_info_by_topic(
            f"rr{PREDICT_SERVICE}Reply", no_mangle=True)}
        if self.policy.renewed(endpoints):
            raise LoopAborted("policy_server restarted mid-episode (a new process answers "
                              f"{PREDICT_SERVICE}); nothing more of this episode's plan runs")

    def execute_grasp(self, grasp) -> int:
        self.monitor.state = "executing"
        if not self._driver_ready():
            raise LoopAborted(f"gripper_driver ({EXECUTE_ACTION}) is not available")
        watchdog = GraspWatchdog(self.timeouts.execute_stall, self.timeouts.execute)
        try:
            goal = self.grasps.send_goal(
                ExecuteGrasp.Goal(grasp=vector_to_grasp(grasp), speed_scale=1.0),
                lambda _: watchdog.alive(), 30.0, on_lost=lambda: self.node.get_logger().warning(
                    "execute_grasp: the driver's goal response was lost (a restarted driver "
                    "not yet matched); following the goal by its feedback"))
        except TimeoutError as exc:
            raise LoopAborted(f"execute_grasp {exc}") from None
        if not goal.accepted:
            raise LoopAborted("gripper_driver rejected the grasp (busy or e-stop active)")
        try:
            result = self._wait_result(goal, watchdog).result
        finally:
            self.grasps.forget(goal.goal_id)
        if self.cancel_requested() and not result.success:
            raise LoopAborted(f"canceled mid-grasp: {result.message}")
        if not result.success:
            raise LoopAborted(f"grasp failed: {result.message}")
        end = self.now_ns()
        if self.recorder is not None:
            self.recorder.grasp(vector_to_grasp(grasp), end)
        self.on_executed(grasp)
        return end


    def _driver_ready(self) -> bool:
        """Ready, and settled when the driver is new (restarted): a stale entry of a killed
        driver keeps the client 'ready' while the new one has not yet matched us."""
        if not self.grasps.wait_until_ready(self.timeouts.server_wait):
            return False
        endpoints = {bytes(info.endpoint_gid) for info in
                     self.node.get_publishers_info_by_topic(f"{EXECUTE_ACTION}/_action/status")}
        if self.driver.renewed(endpoints):
            threading.Event().wait(DISCOVERY_SETTLE_S)
        return True

    def _wait_result(self, goal, watchdog: GraspWatchdog):
        """The grasp's result; LoopAborted when the driver goes silent or the grasp
        overruns; a cancel of the episode cancels the grasp (the driver opens and retreats)."""
        future = goal.get_result_async()
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        cancel_sent = False
        while not done.wait(0.1):
            if not cancel_sent and self.cancel_requested():
                goal.cancel_goal_async()
                cancel_sent = True
                watchdog.alive()
            watchdog.check()
        return future.result()
