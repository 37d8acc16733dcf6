"""An action client made of the action's own services and feedback topic, through public
rclpy API only, safe to call from any thread.

An action ``NAME`` is, on the wire, three services (``NAME/_action/send_goal``,
``NAME/_action/get_result``, ``NAME/_action/cancel_goal``) and two topics (feedback, status).
rclpy's ActionClient registers a request's future only after sending it, so a response that
the executor handles in between is dropped ("Ignoring unexpected goal response") and the
caller waits for ever; rclpy's service clients register under a lock and do not lose one.
This client sends goals, fetches results and cancels through those service clients and
takes feedback from the topic, so a goal whose accept answer is lost (a just-restarted server
that has not matched our reader yet) is still followed: its feedback names its goal id.

    client = GoalClient(node, ExecuteGrasp, "/sculpt/execute_grasp")
    goal = client.send_goal(ExecuteGrasp.Goal(...), feedback=cb, timeout=30.0)
    goal.accepted; goal.get_result_async() -> future of (status, result); goal.cancel_goal_async()
"""
from __future__ import annotations

import threading
import time
import uuid

from action_msgs.msg import GoalInfo
from action_msgs.srv import CancelGoal
from rclpy.qos import QoSProfile, ReliabilityPolicy
from unique_identifier_msgs.msg import UUID

from .runtime import wait_until_ready

# A second's grace after feedback before a goal counts as accepted without its answer, so that
# an answer that is only late is still the one used.
LOST_ANSWER_GRACE_S = 1.0


class Goal:
    """A goal sent through a GoalClient: ``accepted``, its result and cancel as futures."""

    def __init__(self, client: "GoalClient", goal_id: UUID, accepted: bool,
                 answered: bool = True):
        self.client, self.goal_id, self.accepted = client, goal_id, accepted
        self.answered = answered          # False: accepted as its feedback showed

    def get_result_async(self):
        """Future of the GetResult response: ``.status`` (action_msgs/GoalStatus) and
        ``.result``; the server answers when the goal ends."""
        request = self.client.types.GetResultService.Request(goal_id=self.goal_id)
        return self.client.result_client.call_async(request)

    def cancel_goal_async(self):
        request = CancelGoal.Request(goal_info=GoalInfo(goal_id=self.goal_id))
        return self.client.cancel_client.call_async(request)


class GoalClient:
    def __init__(self, node, action_type, name: str, callback_group=None):
        self.types = action_type.Impl
        self.name = name
        self.send_client = node.create_client(self.types.SendGoalService,
                                              f"{name}/_action/send_goal",
                                              callback_group=callback_group)
        self.result_client = node.create_client(self.types.GetResultService,
                                                f"{name}/_action/get_result",
                                                callback_group=callback_group)
        self.cancel_client = node.create_client(CancelGoal, f"{name}/_action/cancel_goal",
                                                callback_group=callback_group)
        self._callbacks: dict[bytes, object] = {}
        self._fed: dict[bytes, threading.Event] = {}
        self._lock = threading.Lock()
        node.create_subscription(self.types.FeedbackMessage, f"{name}/_action/feedback",
                                 self._on_feedback,
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
                                 callback_group=callback_group)

    def server_is_ready(self) -> bool:
        return all(c.service_is_ready() for c in
                   (self.send_client, self.result_client, self.cancel_client))

    def wait_for_server(self, timeout_sec: float) -> bool:
        deadline = time.monotonic() + timeout_sec
        for c in (self.send_client, self.result_client, self.cancel_client):
            if not c.wait_for_service(timeout_sec=max(0.0, deadline - time.monotonic())):
                return False
        return True

    def wait_until_ready(self, timeout: float) -> bool:
        return wait_until_ready(self, timeout)

    def _on_feedback(self, msg) -> None:
        key = bytes(msg.goal_id.uuid)
        with self._lock:
            callback, fed = self._callbacks.get(key), self._fed.get(key)
        if fed is not None:
            fed.set()
        if callback is not None:
            callback(msg)

    def send_goal(self, goal, feedback=None, timeout: float = 30.0, on_lost=None) -> Goal:
        """Send a goal; the Goal once the server answered, or once its feedback showed it
        running while the answer never came (``on_lost()`` is called then). TimeoutError when
        neither comes within ``timeout`` seconds."""
        return self.follow(*self.send_goal_request(goal, feedback), timeout, on_lost)

    def send_goal_request(self, goal, feedback=None):
        """Send a goal with a fresh id: (goal id, future of the accept answer, event set on
        its first feedback), for ``follow``."""
        goal_id = UUID(uuid=list(uuid.uuid4().bytes))
        key = bytes(goal_id.uuid)
        fed = threading.Event()
        with self._lock:
            self._fed[key] = fed
            if feedback is not None:
                self._callbacks[key] = feedback
        future = self.send_client.call_async(
            self.types.SendGoalService.Request(goal_id=goal_id, goal=goal))
        return goal_id, future, fed

    def follow(self, goal_id: UUID, answer, fed: threading.Event, timeout: float,
               on_lost=None) -> Goal:
        """The goal as the ``answer`` future says, or, while it is pending, as accepted once
        ``fed`` (its feedback) is set and a second's grace passed."""
        answered = threading.Event()
        answer.add_done_callback(lambda _: answered.set())
        deadline = time.monotonic() + timeout
        while not answered.wait(0.05):
            if fed.is_set() and not answered.wait(LOST_ANSWER_GRACE_S):
                if on_lost is not None:
                    on_lost()
                return Goal(self, goal_id, accepted=True, answered=False)
            if time.monotonic() > deadline:
                self.forget(goal_id)
                raise TimeoutError(f"goal: no answer within {timeout} s")
        accepted = bool(answer.result().accepted)
        if not accepted:
            self.forget(goal_id)
        return Goal(self, goal_id, accepted)

    def forget(self, goal_id: UUID) -> None:
        """Stop taking feedback for a goal (it ended)."""
        key = bytes(goal_id.uuid)
        with self._lock:
            self._callbacks.pop(key, None)
            self._fed.pop(key, None)
