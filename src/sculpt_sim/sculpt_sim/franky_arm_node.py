"""franky_sim: a simulated Franka (franky-sim: a MuJoCo FR3 with a Franka hand behind the
libfranka network protocol) for rehearsing the real configuration without an arm.

gripper_driver with ``backend:=franky robot_ip:=<hostname> realtime_config:=ignore`` drives it
exactly as it drives a real robot; fake_hardware in ``follow`` mode keeps the simulated clay and
cameras in step with the squeezes the driver reports (launch/franky_sim_cell.launch.xml).
Parameters: ``hostname`` (the address the robot and gripper servers bind, ports 1337/1338),
``slowdown`` (wall seconds per simulated second: slack for the 1 kHz loop on shared cores).
"""
from __future__ import annotations

from rclpy.node import Node

from sculpt_msgs_py.runtime import run_node


class FrankyArm(Node):
    def __init__(self):
        super().__init__("franky_sim")
        hostname = self.declare_parameter("hostname", "127.0.0.1").value
        slowdown = self.declare_parameter("slowdown", 1.5).value
        if not slowdown >= 1.0:
            raise ValueError(f"parameter slowdown must be >= 1, got {slowdown!r}")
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
