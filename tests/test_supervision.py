"""The simulated cell as `bringup` runs it (sim_cell.launch.xml, real processes), killed as a
cell's parts die: the policy server SIGKILLed after the first grasp, the driver SIGKILLed
mid-squeeze, the whole cell stopped mid-squeeze (its episode's bag closed); and the driver
killed on franky_sim_cell (the franky driver on a simulated FR3). Each
dead node ends the running episode as aborted, naming it; it respawns and the next episode
works; stopping is ordered and SIGKILLs nobody. (What bringup does with the launch file's
attributes: test_launch.py.)"""
import os
import signal
import time

import pytest
from action_msgs.msg import GoalStatus

from helpers.cell_graph import hardware_state, sculpt, start_sculpt, wait_cameras_live
from helpers.ros_harness import SMOKE_CLAY, VENV_BIN
from sculpt_bringup.bringup import Bringup
from sculpt_robot.bag import is_finished

pytestmark = [pytest.mark.ros, pytest.mark.fault]
OPEN, OBSERVATION_Z = 0.08, 0.425
# Short timeouts so that each fault shows within seconds; ~6 s a grasp.
LOOP = ["-p", "execute_stall_timeout:=6.0", "-p", "policy_ping_timeout:=3.0",
        "-p", "predict_timeout:=15.0", "-p", "capture_timeout:=5.0", "-p", "server_wait:=20.0"]
# Compact with two DDIM steps: chunks of 4 grasps and no stop token on the first state in 60 of
# 60 samples (one step says stop in about half), so grasps are queued when its server dies.
COMPACT = ["-p", "policies:=['compact=models/compact?sampler=ddim&steps=2&consensus=1']",
           "-p", "default_policy:=compact", "-p", "warmup:=false"]


def kill(cell: Bringup, name: str) -> float:
    os.killpg(cell.procs[name].pid, signal.SIGKILL)
    return time.monotonic()


def wait_squeezing(ros_client, timeout=120):
    """Poll the sim arm until the fingers are closed on the clay."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pose, width = hardware_state(ros_client)
        if width < OPEN - 1e-3 and pose[2] < 0.2:
            return
        time.sleep(0.05)
    raise TimeoutError("the arm never squeezed")


def result_of(ros_client, handle, timeout=120):
    return ros_client.wait_future(handle.get_result_async(), timeout)


def rehearse_the_protocol(ros_client, env, out, void_reason="clay knocked off the stage"):
    """`sculpt-eval --cell` on the running cell, a scripted operator on its topics: it resets
    the clay (/sim/reset) when asked, voids the first episode with a reason and keeps the next;
    the tables count the void one and score the kept one."""
    import json
    import subprocess

    from rclpy.qos import DurabilityPolicy, QoSProfile
    from std_msgs.msg import String
    from std_srvs.srv import Trigger
    prompts = []
    ros_client.node.create_subscription(
        String, "/sculpt/eval/prompt", lambda m: prompts.append(m.data),
        QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    answer = ros_client.node.create_publisher(String, "/sculpt/eval/operator", 10)
    reset = ros_client.service(Trigger, "/sim/reset")
    evaluation = subprocess.Popen(
        [str(VENV_BIN / "sculpt-eval"), "--cell", "--out", str(out), "--shapes", "x",
         "--runs", "1", "--max-grasps", "1", "--policy", "diffusion (M)=compact"],
        env=env, stdout=open(out.parent / "cell_eval.log", "w"), stderr=subprocess.STDOUT)
    answered, deadline = 0, time.monotonic() + 240
    while evaluation.poll() is None and time.monotonic() < deadline:
        if len(prompts) > answered:
            question = prompts[answered]
            answered += 1
            if question.startswith("Reset the clay"):
                assert ros_client.call(reset, Trigger.Request()).success
                reply = "ready"
            else:
                reply = f"void {void_reason}" if answered == 2 else "keep"
            answer.publish(String(data=reply))
        time.sleep(0.1)
    assert evaluation.wait(timeout=30) == 0, (out.parent / "cell_eval.log").read_text()
    [first, second] = json.loads((out / "results.json").read_text())["x"]["diffusion (M)"]
    assert first["void"] == void_reason and second["void"] is None
    assert second["n_grasps"] == 1 and second["via"] == "cell" and second["final_state"]
    table = (out / "tables.md").read_text()
    assert f"| diffusion (M) | {second['chamfer']:.4f}" in table
    assert f"1 (0; 1 void: {void_reason})" in table
    assert (out / "cd_curves.png").is_file() and (out / "final_shapes.png").is_file()
    assert answered == 4


def test_the_cell_survives_a_dead_policy_server_and_driver_and_stops_in_order(
        ros_domain, ros_client, tmp_path):
    _, env = ros_domain
    log = open(tmp_path / "bringup.log", "w")
    record = tmp_path / "episodes"
    cell = Bringup("sim_cell", {
        "fake_hardware": SMOKE_CLAY + ["-p", "time_scale:=0.5", "-p", "camera_rate:=2.0"],
        "policy_server": COMPACT, "sculpt_loop": LOOP + [
            "-p", "min_grasps:=8", "-p", "seed:=7", "-p", f"record_dir:={record}"],
    }, env=env, log_file=log, echo=False)
    cell.start()
    try:
        wait_cameras_live(ros_client)
        # The policy server dies after the first grasp: nothing it planned runs after.
        handle, feedback = start_sculpt(ros_client, "x", 8)
        ros_client.wait_for(lambda: feedback, 180, "first grasp")
        killed = kill(cell, "policy_server")
        executed_at_kill = len(feedback)
        res = result_of(ros_client, handle)
        aborted_s = time.monotonic() - killed
        assert res.status == GoalStatus.STATUS_ABORTED
        assert "policy_server" in res.result.message, res.result.message
        assert res.result.grasps_executed <= executed_at_kill + 1
        result, _ = sculpt(ros_client, "x", 1)        # waits for the respawned server
        assert result.success, result.message
        assert cell.processes["policy_server"].starts == 2
        print(f"\n[supervision] policy_server killed: episode aborted after {aborted_s:.1f} s "
              f"({res.result.message!r}); next episode done {time.monotonic() - killed:.1f} s "
              "after the kill")

        # The driver dies mid-squeeze: the episode aborts naming it; the respawned driver
        # lifts out of the clay before its first grasp.
        handle, _ = start_sculpt(ros_client, "x", 5)
        wait_squeezing(ros_client)
        killed = kill(cell, "gripper_driver")
        res = result_of(ros_client, handle, 60)
        aborted_s = time.monotonic() - killed
        assert res.status == GoalStatus.STATUS_ABORTED
        assert "gripper_driver silent" in res.result.message, res.result.message
        result, _ = sculpt(ros_client, "x", 1)
        assert result.success and result.grasps_executed == 1, result.message
        assert cell.processes["gripper_driver"].starts == 2
        pose, width = hardware_state(ros_client)
        assert width == pytest.approx(OPEN) and pose[2] == pytest.approx(OBSERVATION_Z)
        print(f"[supervision] gripper_driver killed mid-squeeze: episode aborted after "
              f"{aborted_s:.1f} s; next episode done {time.monotonic() - killed:.1f} s after")

        # Stopped mid-squeeze: the loop ends the episode with the reason and closes its bag,
        # the driver opens and retreats before it exits, nobody is SIGKILLed.
        handle, _ = start_sculpt(ros_client, "x", 5)
        wait_squeezing(ros_client)
        result = handle.get_result_async()        # asked before the loop is gone
        t0 = time.monotonic()
        codes = cell.stop()
        stop_s = time.monotonic() - t0
        res = ros_client.wait_future(result, 10)
        assert res.status == GoalStatus.STATUS_ABORTED
        assert res.result.message.startswith("sculpt_loop shutting down: "), res.result.message
        assert "fingers opened and retreated" in res.result.message
        assert codes == {name: 0 for name in cell.processes}, codes
        episodes = sorted(record.iterdir())
        assert len(episodes) == 5 and all(map(is_finished, episodes))  # the last one closed
        #                                                                 by the loop's stop
        print(f"[supervision] stopped mid-squeeze in {stop_s:.1f} s: {res.result.message!r}; "
              f"exit codes {codes}")
    finally:
        cell.stop()
        log.close()


@pytest.mark.xdist_group("franky")          # franky-sim serves on fixed ports of 127.0.0.1
def test_the_franky_sim_cell_survives_a_dead_driver(ros_domain, ros_client, tmp_path):
    """The driver's drill on franky_sim_cell: the real driver code path on a simulated FR3
    (franky_sim, whose exit would stop the cell), fake_hardware following its squeezes; the
    respawned driver reconnects to the robot and the next episode works. (A dead policy server
    is the loop's and the policy's affair, the same on every cell: the test above.)"""
    pytest.importorskip("franky_sim", reason="needs franky-sim")
    from helpers.franky_sim import SLOWDOWN
    _, env = ros_domain
    log = open(tmp_path / "bringup.log", "w")
    cell = Bringup("franky_sim_cell", {
        "fake_hardware": SMOKE_CLAY + ["-p", "camera_rate:=2.0"], "policy_server": COMPACT,
        # a move of the simulated arm at half speed reports once, at its start: 15 s of silence
        # is a dead driver, not a slow one
        "sculpt_loop": LOOP + ["-p", "execute_stall_timeout:=15.0", "-p", "min_grasps:=8",
                               "-p", "seed:=7"],
    }, arguments={"slowdown": str(SLOWDOWN)}, env=env, log_file=log, echo=False)
    cell.start()
    try:
        wait_cameras_live(ros_client)
        # The driver dies during a grasp (the second of the episode, under way 2 s).
        handle, feedback = start_sculpt(ros_client, "x", 5)
        ros_client.wait_for(lambda: feedback, 300, "first grasp")
        time.sleep(2.0)
        killed = kill(cell, "gripper_driver")
        res = result_of(ros_client, handle, 120)
        aborted_s = time.monotonic() - killed
        assert res.status == GoalStatus.STATUS_ABORTED
        assert "gripper_driver" in res.result.message, res.result.message
        result, _ = sculpt(ros_client, "x", 1, timeout=300)
        assert result.success and result.grasps_executed == 1, result.message
        assert cell.processes["gripper_driver"].starts == 2
        print(f"[supervision, franky-sim] gripper_driver killed mid-grasp: aborted after "
              f"{aborted_s:.1f} s ({res.result.message!r}); next episode done "
              f"{time.monotonic() - killed:.1f} s after the kill")
        rehearse_the_protocol(ros_client, env, tmp_path / "cell_eval")
        t0 = time.monotonic()
        codes = cell.stop()
        assert codes == {name: 0 for name in cell.processes}, codes
        print(f"[supervision, franky-sim] stopped in {time.monotonic() - t0:.1f} s: {codes}")
    finally:
        cell.stop()
        log.close()
