"""franky_sim: a simulated Franka (franky-sim: a MuJoCo FR3 with a Franka hand behind the
libfranka network protocol) for rehearsing the real configuration without an arm.

gripper_driver with ``backend:=franky robot_ip:=<hostname> realtime_config:=ignore`` drives it
exactly as it drives a real robot; fake_hardware in ``follow`` mode keeps the simulated clay and
cameras in step with the squeezes the driver reports (launch/franky_sim_cell.launch.xml).
Parameters: FrankySimParameters (config/franky_sim.yaml documents them).
"""
from __future__ import annotations

from dataclasses import dataclass

from rclpy.node import Node

from sculpt_core.schema import setting
from sculpt_msgs_py.parameters import declare_parameters
from sculpt_msgs_py.runtime import run_node


@dataclass(frozen=True)
class FrankySimParameters:
    hostname: str = setting("127.0.0.1", description="the address the simulated robot and "
                            "gripper servers bind (ports 1337, 1338)")
    slowdown: float = setting(1.5, minimum=1.0, description="wall seconds per simulated "
                              "second: slack for the 1 kHz loop on shared cores")


class FrankyArm(Node):
    def __init__(self):
        super().__init__("franky_sim")
        p = declare_parameters(self, FrankySimParameters)
        hostname, slowdown = p.hostname, p.slowdown
        try:
            from franky_sim import SimulationServer
            from franky_sim.mujoco_simulator import MujocoSimulator
        except ImportError as exc:
            raise RuntimeError("franky_sim needs the franky-sim package") from exc
        self.sim = MujocoSimulator()
        self.sim.init()
        self.robot = self.sim.add_robot()
        self.server = SimulationServer(self.sim, hostname_candidates=[hostname])
        self.server.init()
        self.server.run_async(slowdown if slowdown > 1.0 else True)
        self.get_logger().info(f"simulated Franka (franky-sim) on {self.robot.hostname}, "
                               f"slowdown {slowdown}")

    def close(self) -> None:
        self.server.cleanup()
        if not self.sim.is_cleaned_up:
            self.sim.cleanup()


def main(argv=None):
    raise SystemExit(run_node(FrankyArm, argv, threads=1))


if __name__ == "__main__":
    main()
