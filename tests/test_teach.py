"""Kinesthetic teaching: the per-grasp state machine (sculpt_robot.teach) on a real episode
recorder, and the same session observing a simulated Franka through the franky backend. (The
teach node recording demonstrations that a scripted operator gives the simulated cell is the
data loop's first step: tests/test_data_loop.py.)"""
import math
import time

import numpy as np
import pytest

from helpers.ros_harness import REPO
from sculpt_core.conventions import yaw_difference
from sculpt_msgs_py.grasp import grasp_to_vector
from sculpt_msgs_py.point_cloud2 import arrays_to_cloud, cloud_to_arrays
from sculpt_robot.bag import episode_states, is_finished
from sculpt_robot.recorder import EpisodeRecorder
from sculpt_robot.teach import ArmSample, TeachError, TeachSession, TeachSettings

CONFIG = REPO / "config"
CLEAR_Z = 0.3
HOME = (0.6, 0.0, 0.425, 0.0)


def cloud(value: float, stamp_ns: int = 0):
    return arrays_to_cloud(np.full((64, 3), value, np.float32), "panda_link0", stamp_ns)


class Cell:
    """What the session needs from the cell: captures (a cloud whose points say which capture
    it was) and a clock; records every not_before it was asked for."""

    def __init__(self, fail_next: int = 0):
        self.not_before, self.fail_next, self.now = [], fail_next, 10_000

    def capture(self, not_before_ns):
        self.not_before.append(not_before_ns)
        if self.fail_next:
            self.fail_next -= 1
            raise TeachError("capture failed: no camera clouds")
        return {}, cloud(float(len(self.not_before)), not_before_ns)

    def clock(self):
        self.now += 1
        return self.now


def session(tmp_path, cell, **settings):
    settings.setdefault("clear_z", CLEAR_Z)
    return TeachSession(EpisodeRecorder(tmp_path / "demos"), cell.capture,
                        TeachSettings(**settings), clock=cell.clock)


def feed(s, cell, samples):
    """Feed (pose, width) samples stamped by the cell's clock; the RecordedGrasps that came
    out."""
    out = []
    for pose, width in samples:
        cell.last_sample = cell.clock()
        got = s.observe(ArmSample(cell.last_sample, tuple(pose), width))
        if got is not None:
            out.append(got)
    return out


def squeeze(at, widths, yaw=0.3, drift=None):
    """Samples of one squeeze at xyz `at`: down from home, the widths, up to home."""
    x, y, z = at
    drift = drift or [(0.0, 0.0)] * len(widths)
    return ([(HOME, 0.08), ((x, y, z + 0.08, yaw), 0.08)] +
            [((x + dx, y + dy, z, yaw), w) for w, (dx, dy) in zip(widths, drift)] +
            [((x, y, z, yaw), 0.08), ((x, y, z + 0.08, yaw), 0.08), (HOME, 0.08)])


def grasps_in_bag(path):
    states, goal = episode_states(path, [])
    return ([grasp_to_vector(s["grasp_after"]) for s in states if s["grasp_after"]],
            [cloud_to_arrays(s["fused"]).xyz[0, 0] for s in states], goal)


def test_grasp_is_the_tightest_squeeze_taken_on_release_and_recorded_when_clear(tmp_path):
    cell = Cell()
    s = session(tmp_path, cell)
    path = s.start("x", 500)
    # Closing 0.06 -> 0.031 (at +1 mm) -> 0.030 (at +2 mm, the tightest) -> the clay pushes
    # back to 0.032 while the hand drifts: the grasp is where and how tight it was at 0.030.
    samples = squeeze((0.62, 0.01, 0.12), [0.06, 0.031, 0.030, 0.030, 0.032],
                      drift=[(0, 0), (0.001, 0), (0.002, 0), (0.004, 0.003), (0.005, 0.004)])
    events, stamps = [], []
    for i, (pose, width) in enumerate(samples):
        stamps.append(cell.clock())
        events.append(s.observe(ArmSample(stamps[-1], pose, width)))
        if i == 7:          # fingers open (released) but the hand still over the clay
            assert s.phase == "recording" and cell.not_before == [500]
    recorded = [e for e in events if e is not None]
    assert len(recorded) == 1 and events[-1] is recorded[0]     # once the hand is clear
    g = recorded[0]
    np.testing.assert_allclose(g.grasp, [0.622, 0.01, 0.12, 0.3, 0.030])
    assert g.trigger == "threshold" and g.index == 1
    # The cloud after is from camera clouds taken once the hand was clear (the last sample).
    assert cell.not_before == [500, stamps[-1]]
    assert g.recorded_ns > g.released_ns and s.phase == "guiding"
    s.end(None, cell.clock())
    assert is_finished(path)
    grasps, states, goal = grasps_in_bag(path)
    np.testing.assert_allclose(grasps, [g.grasp])
    assert states == [1.0, 2.0]                     # before, after
    assert cloud_to_arrays(goal).xyz[0, 0] == 2.0   # no goal named: the final state


def test_yaw_is_wrapped_by_the_convention(tmp_path):
    cell = Cell()
    s = session(tmp_path, cell)
    s.start("x", 0)
    (g,) = feed(s, cell, squeeze((0.6, 0.0, 0.12), [0.03], yaw=math.pi / 2 + 0.1))
    assert g.grasp[3] == pytest.approx(-math.pi / 2 + 0.1)


def test_threshold_is_the_trigger_and_mark_takes_wider_squeezes(tmp_path):
    cell = Cell()
    s = session(tmp_path, cell, close_threshold=0.05)
    s.start("cone", 0)
    with pytest.raises(TeachError, match="no squeeze"):
        s.mark(1)                                   # nothing squeezed yet
    # A squeeze to 0.062 never goes below the threshold: no grasp by itself...
    wide = squeeze((0.6, 0.0, 0.13), [0.07, 0.062, 0.062])
    assert feed(s, cell, wide[:-2]) == [] and s.phase == "guiding"
    # ...but it is one when the operator marks it (after the release here: the tightest).
    np.testing.assert_allclose(s.mark(2), [0.6, 0.0, 0.13, 0.3, 0.062])
    with pytest.raises(TeachError, match="still being recorded"):
        s.mark(3)
    assert feed(s, cell, wide[-2:-1]) == []         # not clear yet
    (g,) = feed(s, cell, wide[-1:])
    # The clouds after are taken after the first sample with the hand clear of the clay.
    assert g.trigger == "mark" and cell.not_before[-1] == cell.last_sample
    # A mark during a squeeze, with the fingers still closed, waits for them to open.
    closing = squeeze((0.61, 0.0, 0.13), [0.07, 0.065])
    feed(s, cell, closing[:4])
    s.mark(4)
    assert feed(s, cell, [((0.61, 0.0, 0.4, 0.3), 0.065)]) == []     # high, fingers closed
    (g2,) = feed(s, cell, [((0.61, 0.0, 0.4, 0.3), 0.08)])
    assert g2.grasp[4] == pytest.approx(0.065) and cell.not_before[-1] == cell.last_sample
    assert len(s.grasps) == 2


def lift(at, width, yaw=0.3):
    """The hand rising from the clay at `at` to HOME with the fingers at `width`."""
    x, y, z = at
    return [((x, y, z + dz, yaw), width) for dz in (0.02, 0.08, 0.2)] + [(HOME[:3] + (yaw,),
                                                                          width)]


def descend(at, width, yaw=0.3):
    x, y, z = at
    return [((x, y, z + dz, yaw), width) for dz in (0.2, 0.08, 0.02)]


A, B = (0.6, 0.0, 0.12), (0.63, 0.02, 0.12)


@pytest.mark.parametrize("operator, samples, expected", [
    # Lifts before opening: up with the fingers at 20 mm, then opens at the top, past the
    # release margin and on to fully open: one grasp, at the squeeze.
    ("lifts before opening",
     [(HOME, 0.08)] + descend(A, 0.08) + [((*A, 0.3), 0.02)] + lift(A, 0.02)
     + [((*HOME[:3], 0.3), w) for w in (0.026, 0.03, 0.045, 0.06, 0.08)], [A]),
    # Opens only part-way (to 35 mm, below the 50 mm threshold) between squeezes, pausing
    # there: two grasps, at A and B, none while the fingers open or wait.
    ("opens part-way",
     [(HOME, 0.08)] + descend(A, 0.08) + [((*A, 0.3), 0.02), ((*A, 0.3), 0.035)]
     + lift(A, 0.035) + [((*HOME[:3], 0.3), 0.035)] * 5 + descend(B, 0.035)
     + [((*B, 0.3), 0.022), ((*B, 0.3), 0.035)] + lift(B, 0.035), [A, B]),
    # Squeezes twice at the same place on purpose (lifting clear in between): two grasps.
    ("squeezes twice at one place",
     [(HOME, 0.08)] + descend(A, 0.08) + [((*A, 0.3), 0.02), ((*A, 0.3), 0.04)]
     + lift(A, 0.04) + descend(A, 0.04) + [((*A, 0.3), 0.018), ((*A, 0.3), 0.04)]
     + lift(A, 0.04), [A, A]),
])
def test_one_grasp_per_squeeze_whatever_the_operator_does_between(tmp_path, operator,
                                                                   samples, expected):
    cell = Cell()
    s = session(tmp_path, cell)
    s.start("x", 0)
    recorded = feed(s, cell, samples)
    assert [tuple(np.round(g.grasp[:3], 6)) for g in recorded] == expected, operator
    assert s.phase == "guiding"


def test_end_with_a_named_goal_or_the_final_state(tmp_path):
    cell = Cell()
    s = session(tmp_path, cell)
    with pytest.raises(TeachError, match="no demonstration"):
        s.end(None, 0)
    first = s.start("x", 0)
    with pytest.raises(TeachError, match="running"):
        s.start("x", 1)
    with pytest.raises(TeachError, match="at least one"):
        s.end(None, 2)
    samples = squeeze((0.6, 0.0, 0.12), [0.04]) + squeeze((0.6, 0.0, 0.12), [0.026])
    assert len(feed(s, cell, samples[:-3])) == 1
    with pytest.raises(TeachError, match="squeeze is in progress"):
        s.end(None, 3)                              # fingers closed on the second grasp
    assert feed(s, cell, samples[-3:-1]) == []
    with pytest.raises(TeachError, match="still being recorded"):
        s.end(None, 3)                              # the second grasp's cloud is not taken
    assert len(feed(s, cell, samples[-1:])) == 1
    s.end(cloud(7.0), cell.clock())
    grasps, states, goal = grasps_in_bag(first)
    assert [round(g[4], 3) for g in grasps] == [0.04, 0.026]
    assert states == [1.0, 2.0, 3.0] and cloud_to_arrays(goal).xyz[0, 0] == 7.0
    # The next demonstration is a new episode; its goal is its own final state.
    second = s.start("x", cell.clock())
    assert second != first
    feed(s, cell, squeeze((0.6, 0.0, 0.12), [0.03]))
    s.end(None, cell.clock())
    _, states, goal = grasps_in_bag(second)
    assert states == [4.0, 5.0] and cloud_to_arrays(goal).xyz[0, 0] == 5.0


def test_a_failed_capture_after_is_retried(tmp_path):
    cell = Cell()
    s = session(tmp_path, cell)
    s.start("x", 0)
    cell.fail_next = 1
    samples = squeeze((0.6, 0.0, 0.12), [0.03])
    with pytest.raises(TeachError, match="capture failed"):
        feed(s, cell, samples)
    assert s.phase == "recording"
    (g,) = feed(s, cell, [(HOME, 0.08)])
    assert g.index == 1 and cell.not_before[-1] == cell.not_before[-2]   # same release time


def test_failed_first_capture_leaves_no_episode(tmp_path):
    cell = Cell(fail_next=1)
    s = session(tmp_path, cell)
    with pytest.raises(TeachError):
        s.start("x", 0)
    assert s.phase == "idle" and not list(tmp_path.glob("demos/*"))


# --- the teach node on the simulated cell ------------------------------------------------------

# --- the franky path: the same session observing a (simulated) Franka --------------------------

@pytest.mark.xdist_group("franky")       # franky-sim's fixed ports: one robot at a time
def test_session_observes_a_franka_through_the_franky_backend(tmp_path):
    """franky-sim stands in for the arm; a thread drives it where the operator's hands would
    (hand-guiding itself cannot be simulated), the session sees only the backend's read-back
    ("state": fingertip pose by the cell's convention, finger width), as the node's poll does."""
    pytest.importorskip("franky", reason="needs franky-control")
    pytest.importorskip("franky_sim", reason="needs franky-sim")
    import threading
    from helpers.franky_sim import SLOWDOWN, FrankySim
    from sculpt_core.arm import HandPose
    from sculpt_robot.franky_backend import FrankyBackend
    target = (0.55, 0.05, 0.20, 0.4, 0.03)
    safe = (0.55, 0.05, 0.32, 0.4)
    with FrankySim(realtime=SLOWDOWN) as sim:
        backend = FrankyBackend(sim.hostname, max_speed=0.1, max_gripper_speed=0.05,
                                max_opening=0.08, tcp_from_flange=(0.0, 0.0, 0.1034),
                                z_floor=0.11, realtime_config="ignore", home_gripper=True)
        try:
            backend.move(HandPose(*safe), 0.1)
            cell = Cell()
            s = session(tmp_path, cell, clear_z=0.30)
            s.start("x", cell.clock())
            done, recorded = threading.Event(), []

            def operator():
                try:
                    backend.move(HandPose(*target[:4]), 0.1)
                    backend.set_width(target[4], 0.05)          # the squeeze
                    time.sleep(0.5)
                    backend.set_width(0.08, 0.05)
                    backend.move(HandPose(*safe), 0.1)
                finally:
                    done.set()
            thread = threading.Thread(target=operator, daemon=True)
            thread.start()
            after_done = 0
            while after_done < 3:               # until the operator is done, and 3 more
                after_done += done.is_set()
                state = backend.state()
                got = s.observe(ArmSample(cell.clock(), state.pose.as_tuple(), state.width))
                recorded += [got] if got else []
                time.sleep(0.05)
            thread.join(30)
        finally:
            backend.close()
    assert len(recorded) == 1, "no grasp recorded from the franky read-back"
    g = recorded[0].grasp
    print(f"\nfranky read-back grasp {np.round(g, 4).tolist()} for commanded {list(target)}")
    np.testing.assert_allclose(g[:3], target[:3], atol=0.003)
    assert yaw_difference(g[3], target[3]) < math.radians(1.0)
    assert g[4] == pytest.approx(target[4], abs=0.003)
