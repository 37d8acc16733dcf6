"""FrankyBackend against franky-sim: a MuJoCo FR3 + Franka hand behind the libfranka protocol,
served in this process (tests/helpers/franky_sim.py). No mocks: franky-control talks to the
simulated robot over TCP/UDP; what the fingers really did is read from the simulator's bodies.

Figures are printed (pytest -s shows them). The simulated robot's own O_T_EE reports the
*desired* pose (franky-sim aliases a pinocchio frame reference), so every accuracy check here
uses the MuJoCo bodies, after the arm has come to rest.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

pytest.importorskip("franky", reason="needs franky-control")
pytest.importorskip("franky_sim", reason="needs franky-sim")

# franky-sim serves on fixed ports: one simulated robot at a time (one pytest-xdist worker).
pytestmark = pytest.mark.xdist_group("franky")

from helpers.franky_sim import SLOWDOWN, FrankySim, HandSpeedSampler, fingers  # noqa: E402
from sculpt_core.arm import HandPose  # noqa: E402
from sculpt_core.motion import Move, SetWidth, Wait  # noqa: E402
from sculpt_robot.franky_backend import BackendError, FrankyBackend, per_axis_speed  # noqa: E402

MAX_SPEED = 0.10                    # the cell's (config/cell.yaml workspace.max_speed)
MAX_GRIPPER_SPEED = 0.05
MAX_OPENING = 0.08
TCP = (0.0, 0.0, 0.1034)            # Franka hand fingertip centre (franky-sim pads: 0.1029)
Z_FLOOR = 0.11
SAFE = (0.60, 0.0, 0.30, 0.0)       # above the stage, clear of everything
BLOCK = ("block", (0.50, -0.18, 0.06), (0.03, 0.03, 0.06))     # a rigid "clay", top z=0.12
SPEED_TOLERANCE = 1.15


def wrap(a):
    return (a + math.pi / 2) % math.pi - math.pi / 2


def make_backend(cell, **kw):
    kw.setdefault("home_gripper", True)
    return FrankyBackend(cell.hostname, max_speed=MAX_SPEED, max_gripper_speed=MAX_GRIPPER_SPEED,
                         max_opening=MAX_OPENING, tcp_from_flange=TCP, z_floor=Z_FLOOR,
                         realtime_config="ignore", **kw)


def reading(state):
    """(pose tuple, width) of an ArmState."""
    return state.pose.as_tuple(), state.width


def run_in_thread(fn):
    """Start fn() in a thread; returns (thread, box) with box['result'] or box['error']."""
    box = {}

    def run():
        try:
            box["result"] = fn()
        except BaseException as exc:     # handed to the test
            box["error"] = exc

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th, box


# -- no simulator ------------------------------------------------------------------------------

def test_per_axis_speed_makes_the_path_speed():
    # franky limits each of x, y, z (start-pose frame) separately: a diagonal needs less.
    assert per_axis_speed([0, 0, -0.1], 0.1) == pytest.approx(0.1)
    assert per_axis_speed([0.1, 0.1, 0.1], 0.1) == pytest.approx(0.1 / math.sqrt(3))
    assert per_axis_speed([0.1, 0.05, 0], 0.1) == pytest.approx(0.1 * 0.1 / math.hypot(0.1, 0.05))
    assert per_axis_speed([0, 0, 0], 0.1) == pytest.approx(0.1)


# -- own simulators (run first: no second simulation loop shares the GIL with them) ------------

def test_startup_error_is_reported_latched_and_cleared_only_by_recover():
    with FrankySim(realtime=SLOWDOWN) as cell:
        cell.inject_errors(["joint_position_limits_violation"])
        backend = make_backend(cell, home_gripper=False)
        try:
            assert "joint_position_limits_violation" in backend.startup_error
            assert backend.connected and backend.fault
            before = fingers(cell)[0]
            with pytest.raises(BackendError, match="operator reset"):
                backend.move(HandPose(0.55, 0.0, 0.45, 0.0), 0.05)
            assert np.linalg.norm(fingers(cell)[0] - before) < 1e-4       # nothing moved
            assert cell.recoveries == 0                                  # nothing recovered
            assert backend.state().pose is not None                      # reporting works
            backend.recover()                                            # the operator's reset
            assert cell.recoveries == 1
            assert backend.startup_error is None and backend.fault is None
            backend.move(HandPose(0.55, 0.0, 0.45, 0.0), 0.05)
        finally:
            backend.close()


def test_server_lost_mid_move_raises_backend_error_without_recovery():
    with FrankySim(realtime=SLOWDOWN) as cell:
        backend = make_backend(cell, home_gripper=False)
        try:
            th, box = run_in_thread(lambda: backend.move(HandPose(0.55, 0.0, 0.35, 0.0), 0.05))
            time.sleep(0.5)
            cell.stop_server()
            th.join(15)
            assert not th.is_alive()
            err = box.get("error")
            print(f"\nserver lost mid-move -> {err!r} (franky type {err.franky_type})")
            assert isinstance(err, BackendError)
            assert err.franky_type in ("NetworkException", "ControlException")
            assert err.franky_message and err.franky_message in str(err)
            assert not backend.connected
            with pytest.raises(BackendError, match="not connected"):
                backend.move(HandPose(*SAFE), 0.05)
            assert cell.recoveries == 0
            with pytest.raises(BackendError, match="cannot connect"):   # recover() reconnects
                backend.recover()
        finally:
            backend.close()


# -- the shared cell ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def cell():
    t0 = time.monotonic()
    with FrankySim(obstacles=[BLOCK], realtime=SLOWDOWN) as c:
        c.backend = make_backend(c, collision_thresholds={"torque": [25.0] * 7,
                                                          "force": [35.0] * 6})
        print(f"\nfranky-sim + backend up in {time.monotonic() - t0:.1f} s "
              f"(homed max width {c.backend.gripper_max_width * 1000:.1f} mm)")
        yield c
        c.backend.close()


def go(cell, pose, speed=MAX_SPEED, guarded=False):
    out = cell.backend.move(HandPose(*pose), speed, guarded)
    cell.settle()
    return reading(out)


def test_start_up_configures_the_fingertip_frame(cell):
    b = cell.backend
    assert b.connected and b.startup_error is None and b.fault is None
    F_T_EE = np.asarray(b.robot.state.F_T_EE.matrix)
    assert np.allclose(F_T_EE[:3, 3], TCP, atol=1e-6)
    # EE axes are the hand's: the hand sits -45 deg about the flange z axis
    assert math.degrees(math.atan2(F_T_EE[1, 0], F_T_EE[0, 0])) == pytest.approx(-45, abs=0.01)
    go(cell, SAFE)
    mid, _, _ = fingers(cell)
    pose, width = reading(b.state())
    print(f"\nTCP vs simulated pad midpoint: {np.round((np.array(pose[:3]) - mid) * 1000, 2)} mm")
    assert np.linalg.norm(np.array(pose[:3]) - mid) < 0.002


def test_move_below_the_floor_is_refused_before_anything_moves(cell):
    go(cell, SAFE)
    before = fingers(cell)[0]
    with HandSpeedSampler(cell) as s:
        with pytest.raises(BackendError, match="below the floor"):
            cell.backend.move(HandPose(0.60, 0.0, Z_FLOOR - 0.001, 0.0), 0.05)
        time.sleep(0.1)
    assert s.peak() < 1e-3
    assert np.linalg.norm(fingers(cell)[0] - before) < 1e-4
    assert cell.backend.fault is None


def test_closing_axis_follows_the_commanded_yaw(cell):
    errors = {}
    # ordered by hand rotation so the wrist turns little between them; 89 and -80 deg lie on
    # both sides of the closing yaw's wrap
    for deg in (0, 45, 89, -80):
        yaw = math.radians(deg)
        pose, _ = go(cell, (0.60, 0.0, 0.30, yaw))
        mid, axis, _ = fingers(cell)
        errors[deg] = math.degrees(wrap(axis - yaw))
        assert abs(math.degrees(wrap(pose[3] - yaw))) < 0.5           # read-back convention
        assert np.linalg.norm(mid[:2] - [0.60, 0.0]) < 0.005
    print("\nclosing-axis error per yaw (deg): "
          + ", ".join(f"{k:+d}: {v:+.2f}" for k, v in errors.items()))
    assert all(abs(e) < 3.0 for e in errors.values()), errors


def _plan(grasp):
    """The project's plan for one squeeze (sculpt_core.motion, the cell's speeds)."""
    from sculpt_core.cell_config import load_cell
    from sculpt_core.motion import plan_grasp
    cell = load_cell()
    assert cell.workspace.max_speed == MAX_SPEED
    return plan_grasp(grasp, cell, start_pose=HandPose(*SAFE)), "sculpt_core.motion"


@pytest.fixture(scope="module")
def squeeze(cell):
    """One whole approach/descend/squeeze/hold/release/retreat sequence, measured."""
    grasp = (0.62, 0.03, 0.13, math.radians(40), 0.03)
    steps, source = _plan(grasp)
    go(cell, SAFE)
    out = {"grasp": grasp, "source": source}
    t0 = time.monotonic()
    with HandSpeedSampler(cell) as s:
        for step in steps:
            if isinstance(step, Wait):
                time.sleep(min(step.duration, 0.5))
            elif isinstance(step, Move):
                cell.backend.move(step.pose, step.speed, step.guarded)
            elif isinstance(step, SetWidth):
                cell.backend.set_width(step.width, step.speed)
                if step.squeeze:
                    cell.settle()
                    out["fingers"] = fingers(cell)
                    out["backend_width"] = cell.backend.state().width
    out["peak"], out["duration"] = s.peak(), time.monotonic() - t0
    return out


def test_squeeze_lands_where_commanded(squeeze):
    x, y, _, yaw, width = squeeze["grasp"]
    mid, axis, w = squeeze["fingers"]
    xy_err = float(np.linalg.norm(mid[:2] - [x, y]))
    print(f"\nsqueeze ({squeeze['source']}): midpoint xy error {xy_err * 1000:.2f} mm, width "
          f"{w * 1000:.2f} mm for {width * 1000:.1f} (backend reads "
          f"{squeeze['backend_width'] * 1000:.2f}), axis error "
          f"{math.degrees(wrap(axis - yaw)):+.2f} deg, sequence {squeeze['duration']:.1f} s")
    assert xy_err < 0.005
    assert abs(w - width) < 0.003
    assert abs(math.degrees(wrap(axis - yaw))) < 3.0


def test_hand_never_exceeds_max_speed_in_the_sequence(squeeze):
    print(f"\npeak hand speed over the sequence {squeeze['peak']:.4f} m/s "
          f"(max_speed {MAX_SPEED})")
    assert squeeze["peak"] <= MAX_SPEED * SPEED_TOLERANCE


def test_speed_is_limited_absolutely_on_a_diagonal(cell):
    go(cell, (0.52, -0.08, 0.30, math.radians(45)))
    with HandSpeedSampler(cell) as s:           # 3-D diagonal, hand turned, 5x the max asked
        cell.backend.move(HandPose(0.68, 0.08, 0.15, math.radians(45)), 0.5)
    print(f"\ndiagonal at speed=0.5: peak hand speed {s.peak():.4f} m/s (max_speed {MAX_SPEED})")
    assert s.peak() <= MAX_SPEED * SPEED_TOLERANCE
    assert s.peak() >= MAX_SPEED * 0.85         # and not needlessly slow
    cell.settle()


def test_stop_during_descent_stops_the_hand(cell):
    go(cell, SAFE)
    with HandSpeedSampler(cell) as s:
        th, box = run_in_thread(lambda: cell.backend.move(HandPose(0.60, 0.0, 0.13, 0.0),
                                                          MAX_SPEED, guarded=True))
        deadline = time.monotonic() + 5 * SLOWDOWN
        while s.peak(since=time.monotonic() - 0.05) < 0.8 * MAX_SPEED:
            assert time.monotonic() < deadline, "the descent never got going"
            time.sleep(0.01)
        t_stop = time.monotonic()
        cell.backend.stop()
        th.join(5 * SLOWDOWN)
        time.sleep(0.6 * SLOWDOWN)
    err = box.get("error")
    assert isinstance(err, BackendError) and err.stopped, box
    before = s.speed_at(t_stop)
    settle = {thr: s.settle_time(t_stop, thr) for thr in (0.01, 0.005, 0.002)}
    z = fingers(cell)[0][2]
    print(f"\nstop at {before:.3f} m/s: hand below 10/5/2 mm/s after "
          + "/".join("never" if v is None else f"{v:.3f}" for v in settle.values())
          + f" s (robot time); stopped at z={z:.3f} m")
    assert before > 0.05
    assert settle[0.01] is not None and settle[0.01] <= 0.3
    assert z > 0.13 + 0.02                      # well short of the target
    assert cell.backend.fault is None           # a stop is no fault: the next move runs
    go(cell, SAFE)


def test_stop_interrupts_a_gripper_move(cell):
    cell.backend.set_width(MAX_OPENING, MAX_GRIPPER_SPEED)
    th, box = run_in_thread(lambda: cell.backend.set_width(0.0, 0.01))
    time.sleep(0.3 * SLOWDOWN)
    cell.backend.stop()
    w_stop = fingers(cell)[2]
    th.join(5 * SLOWDOWN)
    time.sleep(0.3 * SLOWDOWN)
    err = box.get("error")
    assert isinstance(err, BackendError) and err.stopped, box
    w = fingers(cell)[2]
    print(f"\ngripper stopped at {w_stop * 1000:.1f} mm, {w * 1000:.1f} mm 0.3 s later")
    assert abs(w - w_stop) < 0.002 and w > 0.01
    cell.backend.set_width(MAX_OPENING, MAX_GRIPPER_SPEED)   # still works


def test_refused_move_raises_latches_and_needs_recover(cell):
    go(cell, SAFE)
    b = cell.backend
    b.set_width(0.04, MAX_GRIPPER_SPEED)
    recoveries = cell.recoveries
    cell.refuse_moves(True)
    try:
        with pytest.raises(BackendError) as info:
            b.move(HandPose(0.60, 0.0, 0.25, 0.0), MAX_SPEED)
    finally:
        cell.refuse_moves(False)
    err = info.value
    print(f"\nrefused move -> {err}")
    assert err.franky_type == "CommandException"
    assert "Move command aborted" in str(err)
    assert b.fault                                              # latched, not recovered
    before = fingers(cell)[0]
    with pytest.raises(BackendError, match="operator reset"):
        b.move(HandPose(0.60, 0.0, 0.25, 0.0), MAX_SPEED)
    assert np.linalg.norm(fingers(cell)[0] - before) < 1e-4
    assert cell.recoveries == recoveries                        # nothing recovered by itself
    with pytest.raises(BackendError, match="squeeze refused"):      # no squeeze while faulted
        b.set_width(0.02, MAX_GRIPPER_SPEED)
    b.set_width(MAX_OPENING, MAX_GRIPPER_SPEED)                     # an abort can still open
    assert fingers(cell)[2] > MAX_OPENING - 0.005
    b.recover()
    assert cell.recoveries == recoveries + 1 and b.fault is None
    go(cell, SAFE)


def test_contact_on_descent_aborts_it(cell):
    (x, y, cz), (_, _, hz) = BLOCK[1], BLOCK[2]
    top = cz + hz
    go(cell, (x, y, 0.22, 0.0))
    cell.backend.set_width(0.02, MAX_GRIPPER_SPEED)   # pads over the block
    with pytest.raises(BackendError, match="contact") as info:
        cell.backend.move(HandPose(x, y, top, 0.0), MAX_SPEED / 2, guarded=True)
    cell.settle()
    z = fingers(cell)[0][2]
    force = cell.in_sim_thread(lambda s: cell.contact_force())
    print(f"\ncontact -> {info.value}; pads centre at z={z:.4f} (block top {top}), "
          f"residual contact force {np.round(force, 1)} N")
    assert info.value.contact and cell.backend.fault is None
    assert z > top + 0.0085                         # pad bottoms (8.5 mm below) stay above
    assert np.linalg.norm(force) < 2.0              # backed off: contact relieved
    go(cell, (x, y, 0.22, 0.0))
    go(cell, SAFE)


def test_descent_reaction_takes_either_force_sign(cell):
    # the estimate's sign convention does not matter: |F_z - F_z(start)| is what counts
    go(cell, SAFE)
    cell.backend.set_width(MAX_OPENING, MAX_GRIPPER_SPEED)

    def push():
        time.sleep(0.4 * SLOWDOWN)
        cell.inject_force(-15.0)

    th = threading.Thread(target=push, daemon=True)
    th.start()
    try:
        with pytest.raises(BackendError, match="contact") as info:
            cell.backend.move(HandPose(0.60, 0.0, 0.18, 0.0), MAX_SPEED / 2, guarded=True)
    finally:
        th.join()
        cell.inject_force(0.0)
    assert info.value.contact and info.value.pose[2] > 0.18 + 0.02
    go(cell, SAFE)
