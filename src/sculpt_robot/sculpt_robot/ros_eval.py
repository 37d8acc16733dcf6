"""Evaluation episodes through the ROS graph (``sculpt-eval --ros``): the simulated cell is
brought up once (bringup_sim.yaml) with every evaluated policy on policy_server, and each
episode is a Sculpt goal after a seeded /sim/reset. Records have the keys of the library
episodes (evaluate.run_episode), so both kinds go into one results.json and one table."""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from sculpt_msgs_py.grasp import grasp_to_vector
from sculpt_msgs_py.paths import config_dir
from sculpt_msgs_py.point_cloud2 import cloud_to_arrays
from sculpt_msgs_py.runtime import (BackgroundNode, make_action_client, wait_future,
                                    wait_until_ready)

from .bringup import Bringup


class RosEpisodes:
    """with RosEpisodes({server_name: spec}, log_path) as ros: ros.run(...)."""

    def __init__(self, policies: dict[str, str], log_path: Path, start_timeout: float = 300):
        self.policies, self.log_path, self.start_timeout = policies, log_path, start_timeout

    def __enter__(self):
        from rcl_interfaces.srv import SetParameters
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import PointCloud2
        from sculpt_msgs.action import Sculpt
        from std_srvs.srv import Trigger

        entries = [f"{name}={spec}" for name, spec in self.policies.items()]
        overrides = {"policy_server": ["-p", f"policies:={entries!r}",
                                       "-p", f"default_policy:={next(iter(self.policies))}"]}
        os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE",
                              str(config_dir() / "fastdds_large_data.xml"))
        self._log = open(self.log_path, "w")
        self.cell = Bringup("bringup_sim.yaml", overrides, log_file=self._log, echo=False)
        self.cell.start()
        self.ros = BackgroundNode("sculpt_eval")
        node = self.ros.node
        self.states: list[np.ndarray] = []
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(PointCloud2, "/sculpt/loop/state",
                                 lambda m: self.states.append(cloud_to_arrays(m, False).xyz),
                                 qos)
        self.Sculpt, self.SetParameters, self.Trigger = Sculpt, SetParameters, Trigger
        self.sculpt_client = make_action_client(node, Sculpt, "/sculpt/sculpt")
        self.reset_client = node.create_client(Trigger, "/sim/reset")
        self.param_client = node.create_client(SetParameters, "/fake_hardware/set_parameters")
        deadline = time.monotonic() + self.start_timeout
        while not wait_until_ready(self.sculpt_client, 1.0):
            if self.cell.dead() or time.monotonic() > deadline:
                self.__exit__(None, None, None)
                raise RuntimeError(f"the cell did not come up (dead: {self.cell.dead()}); "
                                   f"see {self.log_path}")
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
        self.states.clear()
        grasps, times = [], []

        def on_feedback(msg):
            grasps.append(grasp_to_vector(msg.feedback.grasp).tolist())
            times.append(msg.feedback.inference_time)

        goal = self.Sculpt.Goal(goal_name=goal_name, max_grasps=max_grasps, policy=policy)
        handle = wait_future(self.sculpt_client.send_goal_async(
            goal, feedback_callback=on_feedback), 60, "sculpt goal")
        if not handle.accepted:
            raise RuntimeError("the sculpt loop rejected the goal")
        res = wait_future(handle.get_result_async(), timeout, "sculpt result").result
        if not res.success and not self.states:
            raise RuntimeError(f"episode failed before any state: {res.message}")
        deadline = time.monotonic() + 10        # the last state and feedback are in flight
        while (len(self.states) < res.grasps_executed + 1 or len(grasps) <
               res.grasps_executed) and time.monotonic() < deadline:
            time.sleep(0.05)
        return {"seed": seed, "grasps": grasps, "n_grasps": int(res.grasps_executed),
                "stop_reason": res.message if res.success else f"aborted: {res.message}",
                "failed": not res.success, "via": "ros",
                "inference_time": float(np.mean(times)) if times else 0.0,
                "final_state": np.round(self.states[-1], 5).tolist(),
                "chamfer": res.chamfer, "emd": res.emd, "hausdorff": res.hausdorff}

    def __exit__(self, *exc):
        self.ros.close()
        self.cell.stop()
        self._log.close()
