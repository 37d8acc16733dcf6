"""Evaluation episodes through the ROS graph (``sculpt-eval --ros``): the simulated cell is
brought up once (sim_cell.launch.xml, its clay ``--clay``) with every evaluated policy on policy_server, and
each episode is a Sculpt goal after a seeded /sim/reset. Records have the keys of the library
episodes (sculpt_eval.episodes.run_episode), so both kinds go into one results.json and one table."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from sculpt_core.goals import load_goal
from sculpt_msgs_py.grasp import grasp_to_vector
from sculpt_msgs_py.runtime import wait_future, wait_until_ready
from sculpt_core.metrics import chamfer

from .sim_graph import SimGraph


def sculpt_record(res, states: list, grasps: list, times: list, goal_name: str) -> dict:
    """The record of a Sculpt episode run through ROS, from its result, the loop's latched
    states and the feedback's grasps and inference times (the keys of the library episodes).
    Waits up to 10 s for the last state and feedback, in flight when the result comes."""
    n = int(res.grasps_executed)
    deadline = time.monotonic() + 10
    while (len(states) < n + 1 or len(grasps) < n) and time.monotonic() < deadline:
        time.sleep(0.05)
    goal = load_goal(goal_name)
    # The episode's states: the start and one after each grasp, the newest last (a state of
    # the previous episode still in flight may precede them).
    episode = list(states)[-(n + 1):] if len(states) >= n + 1 else None
    return {"grasps": grasps,
            "start_chamfer": chamfer(episode[0], goal) if episode else None,
            "chamfer_per_grasp": [chamfer(s, goal) for s in episode[1:]] if episode else [],
            "n_grasps": n, "failed": not res.success,
            "stop_reason": res.message if res.success else f"aborted: {res.message}",
            "inference_time": float(np.mean(times)) if times else 0.0,
            "final_state": np.round(states[-1], 5).tolist() if states else [],
            "chamfer": res.chamfer, "emd": res.emd, "hausdorff": res.hausdorff}


class RosEpisodes:
    """with RosEpisodes({server_name: spec}, log_path, clay) as ros: ros.run(...)."""

    def __init__(self, policies: dict[str, str], log_path: Path, clay: str = "mpm",
                 start_timeout: float = 300):
        self.policies, self.log_path, self.start_timeout = policies, log_path, start_timeout
        self.clay = clay

    def __enter__(self):
        from rcl_interfaces.srv import SetParameters
        from std_srvs.srv import Trigger

        entries = [f"{name}={spec}" for name, spec in self.policies.items()]
        overrides = {"policy_server": ["-p", f"policies:={entries!r}",
                                       "-p", f"default_policy:={next(iter(self.policies))}"],
                     "fake_hardware": ["-p", f"backend:={self.clay}"]}
        self._log = open(self.log_path, "w")
        self.cell = SimGraph("sculpt_eval", overrides, self._log)
        try:
            self.cell.start(self.start_timeout, self.log_path)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        self.SetParameters, self.Trigger = SetParameters, Trigger
        self.reset_client = self.cell.node.create_client(Trigger, "/sim/reset")
        self.param_client = self.cell.node.create_client(SetParameters,
                                                         "/fake_hardware/set_parameters")
        for client in (self.reset_client, self.param_client):
            wait_until_ready(client, 60)
        return self

    def _reset(self, seed: int) -> None:
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        req = self.SetParameters.Request(parameters=[Parameter(name="seed", value=ParameterValue(
            type=ParameterType.PARAMETER_INTEGER, integer_value=int(seed)))])
        if not wait_future(self.param_client.call_async(req), 30, "set seed").results[0] \
                .successful:
            raise RuntimeError("fake_hardware refused the seed")
        wait_future(self.reset_client.call_async(self.Trigger.Request()), 60, "/sim/reset")

    def run(self, policy: str, goal_name: str, seed: int, max_grasps: int,
            timeout: float = 1800) -> dict:
        self._reset(seed)
        states = self.cell.states
        states.clear()
        grasps, times = [], []

        def on_feedback(msg):
            grasps.append(grasp_to_vector(msg.feedback.grasp).tolist())
            times.append(msg.feedback.inference_time)

        res = self.cell.sculpt(goal_name, max_grasps, policy, on_feedback, timeout)
        if not res.success and not states:
            raise RuntimeError(f"episode failed before any state: {res.message}")
        return {"seed": seed, "start": {"size": None, "yaw": 0.0}, "via": "ros",
                **sculpt_record(res, states, grasps, times, goal_name)}

    def __exit__(self, *exc):
        self.cell.close()
        self._log.close()
