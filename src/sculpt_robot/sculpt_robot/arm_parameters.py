"""Which arm a node drives or watches, and how: the parameters gripper_driver and teach
share (one schema, no ROS), and the driver's own."""
from __future__ import annotations

from dataclasses import dataclass

from sculpt_core.schema import FloatList, Text, setting

BACKENDS = ("sim", "franky")


@dataclass(frozen=True)
class ArmParameters:
    cell_config: str = setting("cell.yaml", description="the cell config: workspace limits, "
                               "speeds, hold time, observation pose, fingertip frame")
    backend: str = setting("sim", choices=BACKENDS, description="sim: fake_hardware's "
                           "HardwareCommand service; franky: a Franka through franky-control")
    hardware_service: str = setting("/sim/hardware", description="sim backend: the hardware "
                                    "service")
    robot_ip: str = setting("172.16.0.2", description="franky backend: the robot's FCI address")
    realtime_config: str = setting("enforce", choices=("enforce", "ignore"), description=(
        "franky backend: enforce (a real-time kernel) | ignore (simulated robots, non-RT "
        "kernels)"))
    connect_timeout: float = setting(30.0, above=0.0, unit="s", description="franky backend: "
                                     "keep trying this long to reach a robot that is not up yet")
    command_timeout: float = setting(60.0, above=0.0, unit="s",
                                     description="sim backend: per hardware command")


@dataclass(frozen=True)
class DriverParameters(ArmParameters):
    home_gripper: bool = setting(True, description="franky backend: home the gripper at start-up"
                                 " (false when clay may be between the fingers)")
    collision_torque_thresholds: FloatList = setting(
        default_factory=lambda: [20.0, 20.0, 18.0, 18.0, 16.0, 14.0, 12.0], unit="Nm",
        description="franky backend: collision torque thresholds per joint (7)")
    collision_force_thresholds: FloatList = setting(
        default_factory=lambda: [20.0, 20.0, 20.0, 25.0, 25.0, 25.0], unit="N, N, N, Nm, Nm, Nm",
        description="franky backend: Cartesian collision thresholds (force xyz, torque xyz)")
    descent_contact_force: float = setting(10.0, above=0.0, unit="N", description="franky "
                                           "backend: contact along z on a descent aborts it")
    max_joint_dynamics_factor: float = setting(0.2, above=0.0, maximum=1.0, description=(
        "franky backend: cap on the velocity/acceleration/jerk factors of every motion"))
    squeeze_topic: str = setting("/sculpt/squeezed", description="each squeeze (measured pose "
                                 "and width) is published here, for follow-mode simulators")
    estop_release: bool = setting(True, description="after an e-stop: open the fingers and lift "
                                  "straight up off the clay")
    diagnostics_period: float = setting(1.0, above=0.0, unit="s",
                                        description="between /diagnostics messages")
    tf_period: float = setting(0.2, above=0.0, unit="s", description=(
        "between measured-state reads that publish the fingertip frame on /tf and, on the "
        "franky backend, /joint_states"))
    arm_id: str = setting("fr3", description="franka_description's arm_id of the arm in use "
                          "(fr3, fp3, panda): /joint_states names <arm_id>_joint1..7 and "
                          "<arm_id>_finger_joint1/2")
    shutdown_wait: float = setting(30.0, above=0.0, unit="s", description="at SIGINT / SIGTERM "
                                   "mid-grasp: the longest wait for its safe abort before exit")

    def check(self, key: str) -> None:
        from sculpt_core.schema import ConfigError
        if len(self.collision_torque_thresholds) != 7:
            raise ConfigError(f"{key}.collision_torque_thresholds: 7 values (one per joint, "
                              f"Nm), got {len(self.collision_torque_thresholds)}")
        if len(self.collision_force_thresholds) != 6:
            raise ConfigError(f"{key}.collision_force_thresholds: 6 values (force xyz N, torque"
                              f" xyz Nm), got {len(self.collision_force_thresholds)}")

    def franky_options(self) -> dict:
        """What FrankyBackend takes beyond the address and the real-time setting."""
        return {"home_gripper": self.home_gripper,
                "collision_thresholds": {"torque": list(self.collision_torque_thresholds),
                                         "force": list(self.collision_force_thresholds)},
                "descent_contact_force": self.descent_contact_force,
                "max_joint_dynamics_factor": self.max_joint_dynamics_factor}


@dataclass(frozen=True)
class TeachParameters(ArmParameters):
    """The teach node's: the arm it watches (never commands) and the demonstration rules."""

    command_timeout: float = setting(5.0, above=0.0, unit="s",
                                     description="sim backend: per state request")
    record_dir: Text = setting("", description=(
        "required: one rosbag2 episode per demonstration is written here"))
    shape: str = setting("demo", description="episode name prefix (x, line, cone); settable "
                         "live")
    goal: Text = setting("", description="'' = the demonstration's final state; else a goal "
                         "name from goals_dir (settable live)")
    goals_dir: Text = setting("", description="goal clouds by name ('' = config/goals)")
    poll_rate: float = setting(20.0, above=0.0, unit="Hz", description="hand pose and finger "
                               "width samples")
    close_threshold: float = setting(0.05, above=0.0, unit="m", description=(
        "fingers closing below this start a squeeze (wider ones: /sculpt/teach/mark)"))
    release_margin: float = setting(0.005, above=0.0, unit="m", description=(
        "opening this much past the tightest ends the squeeze"))
    clear_z: float = setting(-1.0, unit="m", description=(
        "the cloud after waits until the hand is this high (< 0: the cell's safe height)"))
    capture_timeout: float = setting(10.0, above=0.0, unit="s",
                                     description="for each /sculpt/capture")
    diagnostics_period: float = setting(1.0, above=0.0, unit="s",
                                        description="between /diagnostics messages")

    def check(self, key: str) -> None:
        from sculpt_core.schema import ConfigError
        if not self.record_dir:
            raise ConfigError(f"{key}.record_dir: required (where episodes are written)")
