"""gripper_driver with the sim backend (fake_hardware) in real processes."""
import threading
import time
import uuid

import pytest
from action_msgs.msg import GoalStatus
from rclpy.task import Future
from sculpt_msgs.action import ExecuteGrasp
from sculpt_msgs.srv import HardwareCommand
from std_srvs.srv import Trigger
from unique_identifier_msgs.msg import UUID

from cell_graph import hardware_state
from ros_harness import REPO, SMOKE_CLAY, node_command
from sculpt_msgs_py.grasp import vector_to_grasp
from sculpt_msgs_py.runtime import followed_handle, send_goal_followed

pytestmark = pytest.mark.ros
CONFIG = REPO / "config"
GRASP = [0.6, 0.0, 0.13, 0.3, 0.03]


def start_cell(launch, time_scale, ros_client):
    launch(node_command("fake_hardware", params=CONFIG / "fake_hardware.yaml",
                        ros_args=[*SMOKE_CLAY, "-p", f"time_scale:={time_scale}",
                                  "-p", "camera_rate:=0.5"]))
    driver = launch(node_command("gripper_driver", params=CONFIG / "gripper_driver.yaml"))
    ros_client.service(HardwareCommand, "/sim/hardware", timeout=60)
    return driver


def test_phases_in_order_and_result(launch, ros_client):
    start_cell(launch, 0.0, ros_client)
    client = ros_client.action(ExecuteGrasp, "/sculpt/execute_grasp", timeout=60)
    phases = []
    handle, res = ros_client.run_action(
        client, ExecuteGrasp.Goal(grasp=vector_to_grasp(GRASP), speed_scale=1.0),
        feedback=lambda fb: phases.append(fb.feedback.phase))
    assert res.result.success and res.result.duration >= 1.0        # 1 s hold
    ros_client.wait_for(lambda: phases and phases[-1] == "retreat", 5, "feedback")
    order = [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p]
    assert order == ["approach", "descend", "squeeze", "hold", "release", "retreat"]
    pose, width = hardware_state(ros_client)
    assert width == pytest.approx(0.08) and pose[2] == pytest.approx(0.425)


def test_goal_followed_by_its_feedback_when_its_answer_is_lost(launch, ros_client):
    """A restarted driver can accept a goal and drop its answer (not yet matched to the loop):
    the handle built from the goal's feedback still gets the driver's real result."""
    start_cell(launch, 0.0, ros_client)
    client = ros_client.action(ExecuteGrasp, "/sculpt/execute_grasp", timeout=60)
    goal = ExecuteGrasp.Goal(grasp=vector_to_grasp(GRASP), speed_scale=1.0)
    goal_id, fed, lost = UUID(uuid=list(uuid.uuid4().bytes)), threading.Event(), []
    client.send_goal_async(goal, feedback_callback=lambda _: fed.set(), goal_uuid=goal_id)
    never_answered = Future()
    handle = followed_handle(client, never_answered, goal_id, fed, 30.0,
                             on_lost=lambda: lost.append(True))
    assert lost and handle.accepted and handle.goal_id == goal_id
    res = ros_client.wait_future(handle.get_result_async(), 60)
    assert res.status == GoalStatus.STATUS_SUCCEEDED and res.result.success
    with pytest.raises(TimeoutError, match="no answer within 0.5 s"):   # no answer, no feedback
        followed_handle(client, Future(), UUID(uuid=list(uuid.uuid4().bytes)),
                        threading.Event(), 0.5)
    # Answered: the server's own handle, and nothing reported lost.
    handle = send_goal_followed(client, goal, lambda _: None, 30.0,
                                on_lost=lambda: lost.append(False))
    assert handle.accepted and lost == [True]
    res = ros_client.wait_future(handle.get_result_async(), 60)
    assert res.result.success


def test_out_of_limit_grasp_rejected_with_the_limit(launch, ros_client):
    start_cell(launch, 0.0, ros_client)
    client = ros_client.action(ExecuteGrasp, "/sculpt/execute_grasp", timeout=60)
    _, res = ros_client.run_action(
        client, ExecuteGrasp.Goal(grasp=vector_to_grasp([0.9, 0.0, 0.13, 0.0, 0.03])))
    assert not res.result.success and "x=0.9000" in res.result.message
    assert "workspace limit" in res.result.message
    _, res = ros_client.run_action(client, ExecuteGrasp.Goal(grasp=vector_to_grasp(GRASP)))
    assert res.result.success


def test_cancel_mid_grasp_leaves_fingers_open_and_retreated(launch, ros_client):
    start_cell(launch, 1.0, ros_client)
    client = ros_client.action(ExecuteGrasp, "/sculpt/execute_grasp", timeout=60)
    descending = threading.Event()
    goal = ExecuteGrasp.Goal(grasp=vector_to_grasp(GRASP), speed_scale=1.0)
    handle = ros_client.wait_future(client.send_goal_async(
        goal, feedback_callback=lambda fb: fb.feedback.phase == "squeeze" and descending.set()),
        30)
    assert descending.wait(30), "never reached the squeeze"
    ros_client.wait_future(handle.cancel_goal_async(), 10)
    res = ros_client.wait_future(handle.get_result_async(), 60)
    assert not res.result.success and "canceled" in res.result.message
    pose, width = hardware_state(ros_client)
    assert width == pytest.approx(0.08)                  # fingers open
    assert pose[2] == pytest.approx(0.425)               # retreated to the observation pose


def test_estop_stops_and_refuses_goals_until_reset(launch, ros_client):
    start_cell(launch, 1.0, ros_client)
    client = ros_client.action(ExecuteGrasp, "/sculpt/execute_grasp", timeout=60)
    estop = ros_client.service(Trigger, "/sculpt/estop")
    reset = ros_client.service(Trigger, "/sculpt/reset_estop")
    moving = threading.Event()
    handle = ros_client.wait_future(client.send_goal_async(
        ExecuteGrasp.Goal(grasp=vector_to_grasp(GRASP)),
        feedback_callback=lambda fb: fb.feedback.phase == "approach" and moving.set()), 30)
    assert moving.wait(30)
    time.sleep(0.5)
    t0 = time.monotonic()
    assert ros_client.call(estop, Trigger.Request()).success
    res = ros_client.wait_future(handle.get_result_async(), 30)
    assert time.monotonic() - t0 < 3.0                   # stopped at once, not at move end
    assert not res.result.success and "e-stop" in res.result.message
    pose, _ = hardware_state(ros_client)
    assert pose[2] > 0.25                                # stopped where it was, up high
    refused, _ = ros_client.run_action(client, ExecuteGrasp.Goal(grasp=vector_to_grasp(GRASP)))
    assert not refused.accepted
    assert ros_client.call(reset, Trigger.Request()).success
    ok, res = ros_client.run_action(client, ExecuteGrasp.Goal(grasp=vector_to_grasp(GRASP)),
                                    timeout=120)
    assert ok.accepted and res.result.success
