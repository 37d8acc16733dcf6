"""sculpt_loop's parameters, one schema (declared by the node, documented in
config/sculpt_loop.yaml); no ROS."""
from __future__ import annotations

from dataclasses import dataclass, replace

from sculpt_core.loop import LoopSettings
from sculpt_core.schema import Text, setting



@dataclass(frozen=True)
class StepTimeouts:
    capture: float            # s a capture may wait for its clouds
    predict: float            # s for a prediction's answer
    execute: float            # s for a whole grasp
    server_wait: float        # s for a server to appear
    execute_stall: float      # s without driver feedback mid-grasp = driver down
    policy_ping: float        # s for the policy to answer before each queued grasp


@dataclass(frozen=True)
class LoopParameters:
    cell_config: str = setting("cell.yaml", description="the cell config (workspace limits, "
                               "base frame, cameras)")
    max_grasps: int = setting(15, minimum=1, description="stop after this many grasps when the "
                              "goal's max_grasps is 0")
    min_grasps: int = setting(0, minimum=0, description="a stop token before this many grasps "
                              "is ignored and the policy asked again")
    replan_each_grasp: bool = setting(False, description="execute only each chunk's first "
                                      "grasp (false: the whole chunk, as the reference)")
    cd_threshold: float = setting(0.0, minimum=0.0, unit="m", description="stop when the "
                                  "Chamfer distance to the goal is below (0 = off)")
    seed: int = setting(0, minimum=0, description="0: random sampling; N: prediction k of an "
                        "episode uses seed N*1000+k")
    capture_timeout: float = setting(10.0, above=0.0, unit="s",
                                     description="how long a capture may wait for its clouds")
    predict_timeout: float = setting(60.0, above=0.0, unit="s",
                                     description="how long a prediction may take")
    execute_timeout: float = setting(120.0, above=0.0, unit="s",
                                     description="how long a whole grasp may take")
    server_wait: float = setting(30.0, above=0.0, unit="s", description="how long to wait for "
                                 "the capture, policy and driver servers to appear")
    execute_stall_timeout: float = setting(30.0, above=0.0, unit="s", description="no driver "
                                           "feedback this long mid-grasp = driver down: abort")
    policy_ping_timeout: float = setting(5.0, above=0.0, unit="s", description="the policy must "
                                         "answer this fast before each queued grasp of a chunk")
    record_dir: Text = setting("", description="record each episode as a rosbag2 directory "
                               "here ('' = no recording)")
    goals_dir: Text = setting("", description="goal clouds by name ('' = config/goals)")
    compute_emd: bool = setting(True, description="report the EMD (an exact assignment, "
                                "0.4-0.9 s) with the result")
    min_goal_points: int = setting(64, minimum=1, description="a goal cloud in the request needs "
                                   "this many finite points")
    max_goal_points: int = setting(200_000, minimum=1, description="and declares at most this "
                                   "many")
    diagnostics_period: float = setting(1.0, above=0.0, unit="s",
                                        description="between /diagnostics messages")

    def check(self, key: str) -> None:
        from sculpt_core.schema import ConfigError
        if self.min_goal_points > self.max_goal_points:
            raise ConfigError(f"{key}.min_goal_points: at most max_goal_points "
                              f"({self.max_goal_points}), got {self.min_goal_points}")

    def loop_settings(self, max_grasps: int = 0) -> LoopSettings:
        """The loop's settings for one goal (its max_grasps, when > 0, wins)."""
        settings = LoopSettings(max_grasps=self.max_grasps, min_grasps=self.min_grasps,
                                replan_each_grasp=self.replan_each_grasp,
                                cd_threshold=self.cd_threshold)
        return replace(settings, max_grasps=int(max_grasps)) if max_grasps > 0 else settings

    def timeouts(self) -> StepTimeouts:
        return StepTimeouts(self.capture_timeout, self.predict_timeout, self.execute_timeout,
                            self.server_wait, self.execute_stall_timeout,
                            self.policy_ping_timeout)
