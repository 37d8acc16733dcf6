"""The simulated cell's ROS graph as a command-line tool sees it (sculpt-demo, sculpt-eval --ros):
sim_cell.launch.xml (sculpt_sim) in child processes (bringup), a background rclpy node that keeps the loop's latched states,
and Sculpt goals sent through the loop's action."""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from sculpt_core.paths import config_dir
from sculpt_msgs_py.point_cloud2 import cloud_to_arrays
from sculpt_msgs_py.goal_client import GoalClient
from sculpt_msgs_py.runtime import BackgroundNode, wait_future, wait_until_ready

from sculpt_bringup.bringup import Bringup


class SimGraph:
    """cell = SimGraph(name, overrides, log); cell.start(...); cell.sculpt(...);
    cell.close(). ``states`` collects every state the loop publishes (clear it per goal)."""

    def __init__(self, name: str, overrides: dict | None, log_file, echo: bool = False,
                 launch: str = "sim_cell"):
        self.name = name
        self.bringup = Bringup(launch, overrides, log_file=log_file, echo=echo)
        self.ros: BackgroundNode | None = None
        self.states: list[np.ndarray] = []

    @property
    def node(self):
        return self.ros.node

    def start(self, timeout: float, log_path: Path) -> None:
        """Start the nodes and wait until the Sculpt action is served."""
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import PointCloud2
        from sculpt_msgs.action import Sculpt

        os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE",
                              str(config_dir() / "fastdds_large_data.xml"))
        self.bringup.start()
        self.ros = BackgroundNode(self.name)
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.node.create_subscription(
            PointCloud2, "/sculpt/loop/state",
            lambda m: self.states.append(cloud_to_arrays(m, False).xyz), qos)
        self.Sculpt = Sculpt
        self.sculpt_client = GoalClient(self.node, Sculpt, "/sculpt/sculpt")
        deadline = time.monotonic() + timeout
        while not wait_until_ready(self.sculpt_client, 1.0):
            exited = sorted({name for name, _ in self.bringup.exits})   # respawned or not
            if exited or time.monotonic() > deadline:
                raise RuntimeError(f"the cell did not come up (exited: {exited}); "
                                   f"see {log_path}")

    def sculpt(self, goal_name: str, max_grasps: int, policy: str, on_feedback,
               timeout: float):
        """Run one Sculpt goal to its end; the Sculpt result."""
        goal = self.Sculpt.Goal(goal_name=goal_name, max_grasps=max_grasps, policy=policy)
        try:
            handle = self.sculpt_client.send_goal(goal, on_feedback, 60.0)
        except TimeoutError as exc:
            raise RuntimeError(f"sculpt goal: {exc}") from None
        if not handle.accepted:
            raise RuntimeError("the sculpt loop rejected the goal")
        return wait_future(handle.get_result_async(), timeout, "sculpt result").result

    def close(self) -> dict:
        """Stop the node and the cell; the nodes' exit codes."""
        if self.ros is not None:
            self.ros.close()
        return self.bringup.stop()
