"""The paper's protocol on a running cell (``sculpt-eval --cell``): the real cell, or its
franky-sim rehearsal, through ROS only; nothing is launched and nothing simulated is assumed.

Per goal and run: the operator is asked to reset the clay (a fresh block, centred and fixed to
the stage) and says when it is done; the Sculpt action runs with the named policy (served by
the cell's policy_server); the loop records the episode (its ``record_dir``); the final state
is scored; the operator keeps the episode or marks it void with a reason (clay knocked off the
stage, a person in the cell). A void episode is counted with its reason and run again.

The operator answers at the terminal or on ``/sculpt/eval/operator`` (std_msgs/String:
``ready``, ``keep``, ``void <reason>``), so a pendant or another program can; the question
stands latched on ``/sculpt/eval/prompt``. Records have the keys of the simulated episodes
(sculpt_eval.episodes), so the same tables, confusion matrix, overshoot and plots follow.
"""
from __future__ import annotations

import queue
import sys
import threading
import time
from dataclasses import dataclass

from .ros_episodes import sculpt_record

OPERATOR_TOPIC, PROMPT_TOPIC = "/sculpt/eval/operator", "/sculpt/eval/prompt"


@dataclass(frozen=True)
class Answer:
    kind: str            # ready | keep | void
    reason: str = ""


def parse_answer(text: str) -> Answer | None:
    """'' or 'ready' -> ready; 'keep'; 'void <reason>' (a reason is required); else None."""
    words = text.strip().split(maxsplit=1)
    if not words or words[0].lower() in ("ready", "y", "yes"):
        return Answer("ready")
    head = words[0].lower()
    if head == "keep":
        return Answer("keep")
    if head == "void" and len(words) == 2 and words[1].strip():
        return Answer("void", words[1].strip())
    return None


class OperatorGate:
    """Answers from any source (the terminal, the ROS topic) in one queue; ``ask`` publishes
    the question and waits for an answer of an expected kind."""

    def __init__(self, publish_prompt, terminal: bool = True, log=print):
        self.answers: queue.Queue = queue.Queue()
        self.publish_prompt, self.log = publish_prompt, log
        if terminal and sys.stdin is not None and sys.stdin.isatty():
            threading.Thread(target=self._read_terminal, daemon=True).start()

    def _read_terminal(self):
        for line in sys.stdin:
            self.put(line)

    def put(self, text: str) -> None:
        answer = parse_answer(text)
        if answer is None:
            self.log(f"operator: not understood: {text.strip()!r} (ready | keep | "
                     "void <reason>)")
        else:
            self.answers.put(answer)

    def ask(self, question: str, kinds: tuple, timeout: float) -> Answer:
        self.publish_prompt(question)
        self.log(question)
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no operator answer within {timeout:g} s to: {question}")
            try:
                answer = self.answers.get(timeout=min(left, 1.0))
            except queue.Empty:
                continue
            if answer.kind in kinds:
                return answer
            if kinds == ("ready",) and answer.kind == "keep":
                return Answer("ready")               # a pendant's single button
            self.log(f"operator: {answer.kind} is not an answer to this question")


class CellEpisodes:
    """with CellEpisodes(timeout) as cell: cell.run(policy, goal_name, run, max_grasps)."""

    def __init__(self, operator_timeout: float = 3600.0, terminal: bool = True,
                 sculpt_timeout: float = 1800.0):
        self.operator_timeout, self.sculpt_timeout = operator_timeout, sculpt_timeout
        self.terminal = terminal

    def __enter__(self):
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from sensor_msgs.msg import PointCloud2
        from sculpt_msgs.action import Sculpt
        from std_msgs.msg import String

        from sculpt_msgs_py.goal_client import GoalClient
        from sculpt_msgs_py.point_cloud2 import cloud_to_arrays
        from sculpt_msgs_py.runtime import BackgroundNode, wait_until_ready
        self.ros = BackgroundNode("sculpt_eval_cell")
        node = self.ros.node
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.states: list = []
        node.create_subscription(PointCloud2, "/sculpt/loop/state",
                                 lambda m: self.states.append(cloud_to_arrays(m, False).xyz),
                                 latched)
        prompts = node.create_publisher(String, PROMPT_TOPIC, latched)
        self.gate = OperatorGate(lambda text: prompts.publish(String(data=text)), self.terminal)
        node.create_subscription(String, OPERATOR_TOPIC, lambda m: self.gate.put(m.data), 10)
        self.Sculpt = Sculpt
        self.client = GoalClient(node, Sculpt, "/sculpt/sculpt")
        if not wait_until_ready(self.client, 60.0):
            self.ros.close()
            raise RuntimeError("no cell: /sculpt/sculpt (sculpt_loop) is not served")
        return self

    def run(self, policy: str, goal_name: str, run: int, max_grasps: int) -> dict:
        from sculpt_msgs_py.grasp import grasp_to_vector
        from sculpt_msgs_py.runtime import wait_future
        self.gate.ask(f"Reset the clay for goal {goal_name!r}, policy {policy!r}, run "
                      f"{run + 1}; then answer 'ready'", ("ready",), self.operator_timeout)
        self.states.clear()
        grasps, times = [], []

        def on_feedback(msg):
            grasps.append(grasp_to_vector(msg.feedback.grasp).tolist())
            times.append(msg.feedback.inference_time)

        goal = self.Sculpt.Goal(goal_name=goal_name, max_grasps=max_grasps, policy=policy)
        handle = self.client.send_goal(goal, on_feedback, 60.0)
        if not handle.accepted:
            raise RuntimeError("the sculpt loop rejected the goal (another episode running?)")
        res = wait_future(handle.get_result_async(), self.sculpt_timeout, "sculpt").result
        record = sculpt_record(res, self.states, grasps, times, goal_name)
        verdict = self.gate.ask(
            f"Episode {goal_name!r} run {run + 1} ended ({res.message}; CD {res.chamfer:.4f} "
            "m): answer 'keep', or 'void <reason>'", ("keep", "void"), self.operator_timeout)
        return {"seed": None, "run": run, "via": "cell", "start": None, **record,
                "void": verdict.reason if verdict.kind == "void" else None}

    def __exit__(self, *exc):
        self.ros.close()
