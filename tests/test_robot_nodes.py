"""gripper_driver with the sim backend (fake_hardware) in real processes."""
import threading
import time

import pytest
from action_msgs.msg import GoalStatus
from rclpy.task import Future
from sculpt_msgs.action import ExecuteGrasp
from sculpt_msgs.srv import HardwareCommand
from std_srvs.srv import Trigger

from helpers.cell_graph import hardware_state
from helpers.ros_harness import REPO, SMOKE_CLAY, node_command
from sculpt_msgs_py.grasp import vector_to_grasp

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


def test_grasp_phases_a_refused_limit_and_a_goal_whose_answer_is_lost(launch, ros_client):
    """One driver on the simulated arm: a grasp runs its phases in order and ends at the
    observation pose; a grasp outside the workspace is refused naming the limit (nothing
    moves, the next one runs); a goal accepted by a driver whose answer never reaches us (a
    restarted driver, not yet matched) is followed by its feedback to the driver's real
    result."""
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

    _, res = ros_client.run_action(
        client, ExecuteGrasp.Goal(grasp=vector_to_grasp([0.9, 0.0, 0.13, 0.0, 0.03])))
    assert not res.result.success and "x=0.9000" in res.result.message
    assert "workspace limit" in res.result.message
    assert hardware_state(ros_client) == (pose, width)             # nothing moved

    goal = ExecuteGrasp.Goal(grasp=vector_to_grasp(GRASP), speed_scale=1.0)
    goal_id, _answer, fed = client.send_goal_request(goal)
    lost = []
    followed = client.follow(goal_id, Future(), fed, 30.0, on_lost=lambda: lost.append(True))
    assert lost and followed.accepted and not followed.answered
    assert followed.goal_id == goal_id
    res = ros_client.wait_future(followed.get_result_async(), 60)
    assert res.status == GoalStatus.STATUS_SUCCEEDED and res.result.success
    with pytest.raises(TimeoutError, match="no answer within 0.5 s"):   # no answer, no feedback
        client.follow(goal_id, Future(), threading.Event(), 0.5)
    answered = client.send_goal(goal, lambda _: None, 30.0, on_lost=lambda: lost.append(False))
    assert answered.accepted and answered.answered and lost == [True]
    res = ros_client.wait_future(answered.get_result_async(), 60)
    assert res.result.success


def test_cancel_then_estop_mid_grasp(launch, ros_client):
    """Cancel mid-squeeze: fingers open, retreated. E-stop mid-approach: stopped at once where
    it was, goals refused until reset, then executed."""
    start_cell(launch, 0.5, ros_client)
    client = ros_client.action(ExecuteGrasp, "/sculpt/execute_grasp", timeout=60)
    squeezing = threading.Event()
    goal = ExecuteGrasp.Goal(grasp=vector_to_grasp(GRASP), speed_scale=1.0)
    handle = client.send_goal(
        goal, lambda fb: fb.feedback.phase == "squeeze" and squeezing.set(), 30.0)
    assert squeezing.wait(30), "never reached the squeeze"
    ros_client.wait_future(handle.cancel_goal_async(), 10)
    res = ros_client.wait_future(handle.get_result_async(), 60)
    assert not res.result.success and "canceled" in res.result.message
    pose, width = hardware_state(ros_client)
    assert width == pytest.approx(0.08)                  # fingers open
    assert pose[2] == pytest.approx(0.425)               # retreated to the observation pose

    estop = ros_client.service(Trigger, "/sculpt/estop")
    reset = ros_client.service(Trigger, "/sculpt/reset_estop")
    moving = threading.Event()
    handle = client.send_goal(ExecuteGrasp.Goal(grasp=vector_to_grasp(GRASP)),
                              lambda fb: fb.feedback.phase == "approach" and moving.set(), 30.0)
    assert moving.wait(30)
    time.sleep(0.25)                                     # on the way down from 0.425 m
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
