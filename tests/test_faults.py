"""Faults during a sculpt episode, in real processes: a camera unplugged, cancel and e-stop
mid-squeeze, in one cell; the recording process killed with SIGKILL. (The policy server and
the driver killed, as bringup supervises them: test_supervision.py. A camera fused around when min_cameras allows is
cloud_fusion's: tests/test_cloud_fusion_node.py; the capture rules: test_node_libraries.py.)"""
import time

import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from action_msgs.msg import GoalStatus
from mcap_ros2.reader import read_ros2_messages
from rosbags.rosbag2 import Reader
from std_srvs.srv import Trigger

from helpers.cell_graph import (hardware_state, launch_graph, launch_node, sculpt, start_sculpt,
                                wait_cameras_live)
from sculpt_robot.bag import episode_states, is_finished, read_episode

pytestmark = [pytest.mark.ros, pytest.mark.fault]
CAMERAS = [f"/cam{i}/cam{i}/depth/color/points" for i in range(1, 5)]
# Short timeouts so that each fault shows within seconds.
LOOP = ["-p", "execute_stall_timeout:=6.0", "-p", "policy_ping_timeout:=3.0",
        "-p", "predict_timeout:=15.0", "-p", "capture_timeout:=5.0", "-p", "server_wait:=5.0"]
SLOW_ARM = ["-p", "time_scale:=0.5", "-p", "camera_rate:=2.0"]     # ~6 s per grasp
OPEN, OBSERVATION_Z, CLEARANCE = 0.08, 0.425, 0.08


def wait_result(ros_client, handle, timeout=120):
    return ros_client.wait_future(handle.get_result_async(), timeout)


def wait_squeezing(ros_client, timeout=120):
    """Poll the sim arm until the fingers are closed on the clay (hold phase); its pose."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pose, width = hardware_state(ros_client)
        if width < OPEN - 1e-3 and pose[2] < 0.2:
            return pose
        time.sleep(0.05)
    raise TimeoutError("the arm never squeezed")


def set_parameter(ros_client, node: str, name: str, value: str):
    client = ros_client.service(SetParameters, f"/{node}/set_parameters")
    req = SetParameters.Request(parameters=[Parameter(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_STRING, string_value=value))])
    assert ros_client.call(client, req).results[0].successful


def test_a_camera_unplugged_then_cancel_then_estop_mid_squeeze(launch, ros_client):
    """In one cell: a camera unplugged mid-episode aborts it naming the camera; a Sculpt goal
    canceled mid-squeeze opens and retreats; the next one e-stopped mid-squeeze opens and
    lifts straight up, and goals are refused until reset."""
    # 5 s (10 periods at 2 Hz): a live camera delayed by the loaded cores is not refused (at
    # 3 s, with a training sharing the 2 cores, all four were refused before the first grasp).
    launch_graph(launch, SLOW_ARM, cloud_fusion=["-p", "missing_camera:=refuse",
                                                 "-p", "camera_timeout:=5.0"],
                 sculpt_loop=LOOP)
    wait_cameras_live(ros_client)
    handle, feedback = start_sculpt(ros_client, "x", 6)
    ros_client.wait_for(lambda: feedback, 120, "first grasp")
    set_parameter(ros_client, "fake_hardware", "muted_cameras", "cam2")
    res = wait_result(ros_client, handle)
    assert res.status == GoalStatus.STATUS_ABORTED
    assert "capture failed" in res.result.message and "cam2" in res.result.message
    assert 1 <= res.result.grasps_executed < 6 and res.result.chamfer > 0
    set_parameter(ros_client, "fake_hardware", "muted_cameras", "")
    time.sleep(3.0)      # cam2 publishes again (2 Hz) before the next capture refuses it

    handle, _ = start_sculpt(ros_client, "x", 5)
    wait_squeezing(ros_client)
    ros_client.wait_future(handle.cancel_goal_async(), 10)
    res = wait_result(ros_client, handle, 60)
    assert res.status == GoalStatus.STATUS_CANCELED and "canceled" in res.result.message
    pose, width = hardware_state(ros_client)
    assert width == pytest.approx(OPEN) and pose[2] == pytest.approx(OBSERVATION_Z)

    handle, _ = start_sculpt(ros_client, "x", 5)
    squeeze = wait_squeezing(ros_client)
    estop = ros_client.service(Trigger, "/sculpt/estop")
    assert ros_client.call(estop, Trigger.Request()).success
    res = wait_result(ros_client, handle, 60)
    assert res.status == GoalStatus.STATUS_ABORTED and "e-stop" in res.result.message
    pose, width = hardware_state(ros_client)
    assert width == pytest.approx(OPEN)
    assert pose[:2] == pytest.approx(squeeze[:2]) and \
        pose[2] == pytest.approx(squeeze[2] + CLEARANCE)            # straight up, no further
    result, _ = sculpt(ros_client, "x", 1)
    assert not result.success and "e-stop" in result.message
    reset = ros_client.service(Trigger, "/sculpt/reset_estop")
    assert ros_client.call(reset, Trigger.Request()).success
    result, _ = sculpt(ros_client, "x", 1)
    assert result.success


def test_recorder_killed_bag_readable_and_repaired(launch, ros_client, tmp_path):
    record = tmp_path / "episodes"
    procs = launch_graph(launch, ["-p", "camera_rate:=2.0"],
                         sculpt_loop=LOOP + ["-p", f"record_dir:={record}"])
    wait_cameras_live(ros_client)
    handle, feedback = start_sculpt(ros_client, "x", 8)
    # Feedback for grasp 3 means the state after grasp 2 was observed and recorded; at grasp 2's
    # feedback that capture could still be under way (seen once under CI load).
    ros_client.wait_for(lambda: len(feedback) >= 3, 180, "three grasps")
    procs["sculpt_loop"].kill()
    [episode] = list(record.iterdir())
    assert not is_finished(episode)
    states, goal = episode_states(episode, CAMERAS)
    assert goal is not None
    complete = [s for s in states if s["fused"] is not None and len(s["cameras"]) == 4]
    assert len(complete) >= 3 and sum(s["grasp_after"] is not None for s in states) >= 2
    scanned = len(list(read_episode(episode)))
    launch_node(launch, "sculpt_loop", LOOP + ["-p", f"record_dir:={record}"])
    ros_client.wait_for(lambda: is_finished(episode), 60, "repair at start-up")
    assert (record / f"{episode.name}.unfinished").is_dir()          # original kept
    with Reader(episode) as reader:                                  # any rosbag2 reader
        assert reader.message_count == scanned
        # beside the clouds: the cameras' TF chains, the fingertip frame, the diagnostics
        assert {"/tf_static", "/tf", "/diagnostics"} <= set(reader.topics), reader.topics
    decoded = read_ros2_messages(str(next(episode.glob("*.mcap"))))   # and mcap's
    assert sum(1 for _ in decoded) == scanned
