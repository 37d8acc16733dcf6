"""gripper_driver with ``backend:=franky`` in its own process, driving a simulated Franka
(franky-sim, served in this test process: tests/helpers/franky_sim.py) through ExecuteGrasp
goals over ROS. What the fingers did is read from the simulator's bodies, not from the driver."""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

pytest.importorskip("franky", reason="needs franky-control")
pytest.importorskip("franky_sim", reason="needs franky-sim")

from sculpt_msgs.action import ExecuteGrasp  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from helpers.cell_graph import cell_variant  # noqa: E402
from helpers.franky_sim import SLOWDOWN, FrankySim, HandSpeedSampler, fingers  # noqa: E402
from helpers.ros_harness import REPO, node_command  # noqa: E402
from sculpt_core.cell_config import load_cell  # noqa: E402
from sculpt_core.conventions import wrap_yaw  # noqa: E402
from sculpt_msgs_py.grasp import vector_to_grasp  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.xdist_group("franky")]
CELL = load_cell()
# The driver runs a cell twice as fast as the shipped one (the speed limit at the shipped speed
# is test_franky_backend.py's): the same code path in half the time.
FAST = {"max_speed": 2 * CELL.workspace.max_speed, "max_gripper_speed": 0.1}
MAX_SPEED = FAST["max_speed"]
YAWS_DEG = (-80, 89)        # both sides of the wrist's wrap (the closing yaw's +-90 deg)


def stop_time(speeds, since: float, threshold: float) -> float | None:
    """Simulated seconds from wall time ``since`` until the hand is first slower than
    ``threshold`` (what follows, e.g. the e-stop release lifting the hand, is not counted)."""
    wall, t, v = speeds.speeds()
    after = np.where(wall >= since)[0]
    below = after[v[after] < threshold]
    return float(t[below[0]] - t[after[0]]) if len(below) else None


def start_driver(launch, sim, ros_client, **params):
    args = ["-p", "backend:=franky", "-p", f"robot_ip:={sim.hostname}",
            "-p", "realtime_config:=ignore"]
    for name, value in params.items():
        args += ["-p", f"{name}:={value}"]
    driver = launch(node_command("gripper_driver", params=REPO / "config" / "gripper_driver.yaml",
                                 ros_args=args), name="gripper_driver")
    client = ros_client.action(ExecuteGrasp, "/sculpt/execute_grasp", timeout=120)
    return driver, client


def send(ros_client, client, grasp, on_phase=None):
    """Send a goal; (goal handle, phases seen list)."""
    phases = []

    def feedback(fb):
        phases.append(fb.feedback.phase)
        if on_phase is not None:
            on_phase(fb.feedback.phase)
    handle = client.send_goal(ExecuteGrasp.Goal(grasp=vector_to_grasp(grasp), speed_scale=1.0),
                              feedback, 30.0)
    return handle, phases


def squeeze_reading(sim, holding: threading.Event, box: dict):
    """On the hold phase: wait for the arm to come to rest, then read the fingers."""
    def on_phase(phase):
        if phase == "hold" and not holding.is_set():
            holding.set()

            def read():
                time.sleep(0.5 * SLOWDOWN)
                box["fingers"] = fingers(sim)
            threading.Thread(target=read, daemon=True).start()
    return on_phase


def squeezes(ros_client, client, sim, yaws_deg):
    """One grasp per yaw; (rows of yaw, closing-axis error deg, xy error mm, width error mm),
    peak hand speed."""
    rows = []
    with HandSpeedSampler(sim) as speeds:
        for i, deg in enumerate(yaws_deg):
            grasp = [0.60 + 0.02 * (i % 3 - 1), 0.01 * (i % 2), 0.13, math.radians(deg), 0.03]
            holding, box = threading.Event(), {}
            handle, _ = send(ros_client, client, grasp, squeeze_reading(sim, holding, box))
            assert handle.accepted
            res = ros_client.wait_future(handle.get_result_async(), 120 * SLOWDOWN)
            assert res.result.success, res.result.message
            mid, yaw, width = box["fingers"]
            rows.append((deg, math.degrees(wrap_yaw(yaw - math.radians(deg))),
                         1000 * float(np.linalg.norm(mid[:2] - grasp[:2])),
                         1000 * (width - grasp[4])))
    return rows, speeds.peak()


def estop_mid_descent(ros_client, client, sim, estop, reset, grasp):
    descending = threading.Event()
    with HandSpeedSampler(sim) as speeds:
        handle, _ = send(ros_client, client, grasp, lambda p: p == "descend" and descending.set())
        assert descending.wait(60 * SLOWDOWN)
        deadline = time.monotonic() + 10 * SLOWDOWN
        while speeds.peak(since=time.monotonic() - 0.05) < 0.3 * MAX_SPEED:
            assert time.monotonic() < deadline, "the descent never got going"
            time.sleep(0.01)
        t_stop = time.monotonic()
        assert ros_client.call(estop, Trigger.Request()).success
        res = ros_client.wait_future(handle.get_result_async(), 60 * SLOWDOWN)
    settle = stop_time(speeds, t_stop, 0.01)
    print(f"\ne-stop mid-descent at {speeds.speed_at(t_stop):.3f} m/s: hand below 10 mm/s "
          f"after {settle} s (robot time), then the release lifts it; result: "
          f"{res.result.message}")
    assert not res.result.success and "e-stop" in res.result.message
    assert settle is not None and settle <= 0.3
    refused, _ = send(ros_client, client, grasp)
    assert not refused.accepted                              # until an operator resets
    assert ros_client.call(reset, Trigger.Request()).success


def cancel_mid_squeeze(ros_client, client, sim, grasp):
    """Fingers open, the hand retreats with its yaw unchanged."""
    holding = threading.Event()
    handle, _ = send(ros_client, client, grasp, lambda p: p == "hold" and holding.set())
    assert handle.accepted and holding.wait(120 * SLOWDOWN)
    time.sleep(0.3 * SLOWDOWN)
    _, yaw_at_squeeze, _ = fingers(sim)
    trace, done = [], threading.Event()

    def watch():                     # (z, yaw, width) while the hand leaves the clay
        while not done.is_set():
            mid, yaw, width = fingers(sim)
            trace.append((mid[2], yaw, width))
            time.sleep(0.02)
    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    ros_client.wait_future(handle.cancel_goal_async(), 10)
    res = ros_client.wait_future(handle.get_result_async(), 120 * SLOWDOWN)
    done.set()
    watcher.join(5)
    sim.settle()
    mid, _, width = fingers(sim)
    near = [(z, yaw) for z, yaw, _ in trace if z < grasp[2] + CELL.workspace.clearance - 0.005]
    twist = max(abs(math.degrees(wrap_yaw(yaw - yaw_at_squeeze))) for _, yaw in near)
    print(f"cancel mid-squeeze: {res.result.message}; while lifting off the clay the yaw "
          f"moved {twist:.2f} deg at most ({len(near)} samples); fingers "
          f"{width * 1000:.1f} mm, hand back at z={mid[2]:.3f} m")
    assert not res.result.success and "canceled" in res.result.message
    assert near and twist < 3.0                        # straight up, no wrist twist
    assert width > CELL.gripper.max_opening - 0.005
    assert mid[2] == pytest.approx(CELL.observation_pose[2], abs=0.01)


def robot_error_until_reset(ros_client, client, sim, driver, reset, grasp):
    recoveries = sim.recoveries
    sim.refuse_moves(True)
    handle, _ = send(ros_client, client, grasp)
    res = ros_client.wait_future(handle.get_result_async(), 60 * SLOWDOWN)
    print(f"\nrefused move -> {res.result.message}")
    assert not res.result.success and "aborted" in res.result.message.lower()
    assert "CommandException" in res.result.message
    sim.refuse_moves(False)
    refused, _ = send(ros_client, client, grasp)
    assert not refused.accepted and driver.alive()           # refused until the reset
    assert sim.recoveries == recoveries                      # nothing recovered by itself
    resp = ros_client.call(reset, Trigger.Request())
    assert resp.success, resp.message
    handle, _ = send(ros_client, client, grasp)
    res = ros_client.wait_future(handle.get_result_async(), 120 * SLOWDOWN)
    assert res.result.success, res.result.message


def test_the_driver_squeezes_stops_cancels_and_fails_on_a_simulated_franka(launch, ros_client,
                                                                          tmp_path):
    """One driver process on one franky-sim robot, goals over ROS: squeezes where and as wide
    as commanded on both sides of the wrist's wrap (each yaw's accuracy at the backend:
    test_franky_backend.py), an e-stop mid-descent refuses goals until reset, a cancel
    mid-squeeze retreats straight up, a robot error fails the goal with franky's message until
    reset."""
    from sensor_msgs.msg import JointState
    joint_states = []
    ros_client.node.create_subscription(JointState, "/joint_states", joint_states.append, 10)
    with FrankySim(realtime=SLOWDOWN) as sim:
        driver, client = start_driver(launch, sim, ros_client,
                                      cell_config=cell_variant(tmp_path, workspace=FAST))
        # the measured arm for robot_state_publisher: franka_description's FR3 names
        ros_client.wait_for(lambda: joint_states, 30, "/joint_states")
        last = joint_states[-1]
        assert list(last.name) == [f"fr3_joint{i}" for i in range(1, 8)] + \
            ["fr3_finger_joint1", "fr3_finger_joint2"]
        assert all(math.isfinite(q) for q in last.position) and last.position[7] > 0
        estop = ros_client.service(Trigger, "/sculpt/estop")
        reset = ros_client.service(Trigger, "/sculpt/reset_estop")
        rows, peak = squeezes(ros_client, client, sim, YAWS_DEG)
        for deg, axis_err, xy_err, width_err in rows:
            print(f"\nyaw {deg:+3d} deg: closing axis {axis_err:+.2f} deg, midpoint xy "
                  f"{xy_err:.2f} mm, width {width_err:+.2f} mm")
        print(f"peak hand speed over {len(rows)} grasps: {peak:.4f} m/s (max_speed {MAX_SPEED})")
        assert all(abs(a) < 3.0 for _, a, _, _ in rows)
        assert all(xy < 5.0 for _, _, xy, _ in rows)
        assert all(abs(w) < 3.0 for _, _, _, w in rows)
        assert peak <= MAX_SPEED * 1.15
        grasp = [0.60, 0.0, 0.13, 0.0, 0.03]      # yaw 0: where the hand rotation wraps
        estop_mid_descent(ros_client, client, sim, estop, reset, grasp)
        cancel_mid_squeeze(ros_client, client, sim, grasp)
        robot_error_until_reset(ros_client, client, sim, driver, reset, grasp)
        assert driver.alive()
