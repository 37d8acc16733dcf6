"""The five cell nodes as real processes, for graph and fault tests."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from sculpt_msgs.action import Sculpt
from sculpt_msgs.srv import HardwareCommand

from helpers.ros_harness import REPO, SMOKE_CLAY, node_command
from sculpt_msgs_py.point_cloud2 import cloud_to_arrays

CONFIG = REPO / "config"
HEURISTIC = ["-p", "policies:=['heuristic=heuristic:radial']", "-p", "default_policy:=heuristic"]
NODES = ("fake_hardware", "cloud_fusion", "policy_server", "gripper_driver", "sculpt_loop")


def launch_node(launch, name: str, args=()):
    """One cell node from its config/ YAML; fake_hardware with the smoke-test clay unless
    ``args`` name another backend."""
    args = (SMOKE_CLAY if name == "fake_hardware" else []) + list(args)
    return launch(node_command(name, params=CONFIG / f"{name}.yaml", ros_args=args), name=name)


def launch_graph(launch, fake_args=(), **node_args) -> dict:
    """Start the graph; node_args: extra ROS args per node (policy_server defaults to the
    heuristic). Returns {name: NodeProcess}."""
    node_args.setdefault("policy_server", HEURISTIC)
    node_args["fake_hardware"] = list(fake_args) + list(node_args.get("fake_hardware", []))
    return {name: launch_node(launch, name, node_args.get(name, [])) for name in NODES}


def collect_states(ros_client) -> list:
    states = []
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    ros_client.node.create_subscription(
        PointCloud2, "/sculpt/loop/state",
        lambda m: states.append(cloud_to_arrays(m, False).xyz), qos)
    return states


def sculpt(ros_client, goal_name, max_grasps, timeout=300):
    client = ros_client.action(Sculpt, "/sculpt/sculpt", timeout=120)
    feedback = []
    handle, res = ros_client.run_action(
        client, Sculpt.Goal(goal_name=goal_name, max_grasps=max_grasps),
        timeout=timeout, feedback=lambda fb: feedback.append(fb.feedback))
    assert handle.accepted
    return res.result, feedback


def start_sculpt(ros_client, goal_name, max_grasps):
    """Send a Sculpt goal without waiting: (goal handle, feedback list)."""
    client = ros_client.action(Sculpt, "/sculpt/sculpt", timeout=120)
    feedback = []
    handle = client.send_goal(Sculpt.Goal(goal_name=goal_name, max_grasps=max_grasps),
                              lambda fb: feedback.append(fb.feedback), 30.0)
    assert handle.accepted
    return handle, feedback


def hardware_state(ros_client):
    """(pose [x, y, z, yaw], finger width) of the simulated arm."""
    client = getattr(ros_client, "hardware_client", None)
    if client is None:          # one client, discovered once (polling loops call this often)
        client = ros_client.hardware_client = ros_client.service(HardwareCommand,
                                                                 "/sim/hardware", timeout=60)
    resp = ros_client.call(client, HardwareCommand.Request(command="state"))
    return list(resp.pose), resp.width


def cell_variant(directory, **sections):
    """A copy of config/cell.yaml with some values changed (``workspace={"hold_time": 0.0}``),
    written to ``directory``; its path, for a node's ``cell_config``."""
    import yaml

    from sculpt_core.cell_config import load_cell, load_cell_dict
    raw = load_cell_dict("cell.yaml")
    for section, values in sections.items():
        raw[section] = {**raw[section], **values}
    path = directory / "cell_variant.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    load_cell(path)                     # still a valid cell
    return path


def wait_cameras_live(ros_client, timeout=120.0) -> None:
    """Until cloud_fusion reports all four cameras OK on /diagnostics (fake_hardware renders
    its first clouds seconds after it starts: a goal sent earlier finds no camera)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sculpt_core.diagnostics import OK
    from sculpt_msgs_py.diagnostics_ros import from_diagnostic_array
    levels = {}
    ros_client.node.create_subscription(
        DiagnosticArray, "/diagnostics",
        lambda m: levels.update({s.name: s.level for s in from_diagnostic_array(m)}), 10)
    ros_client.wait_for(lambda: all(levels.get(f"cloud_fusion: cam{i}") == OK
                                    for i in range(1, 5)), timeout, "four cameras live")

