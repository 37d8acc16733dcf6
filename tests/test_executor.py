"""Grasp motion plans and the driver's plan executor on the simulated arm in this process (no
ROS): phases, limits, refusals, cancel, e-stop, the start-up error state, diagnostics."""
import threading
import time

import numpy as np
import pytest

from sculpt_core.cell_config import load_cell
from sculpt_core.arm import BackendError
from sculpt_core.executor import PlanExecutor
from sculpt_core.arm import HandPose
from sculpt_core.cell_config import GraspRejected
from sculpt_core.diagnostics import ERROR, OK, WARN
from sculpt_core.motion import (PHASES, Move, SetWidth, Wait, abort_plan, plan_grasp,
                                release_plan, safe_height)
from sculpt_sim.hardware import LocalArm, SimHardware

GRASP = [0.6, 0.0, 0.13, 0.3, 0.03]


@pytest.fixture
def cell():
    return load_cell()


def make(cell, time_scale=0.0, **kw):
    squeezes = []
    hw = SimHardware(cell, squeezes.append, time_scale)
    return PlanExecutor(LocalArm(hw), cell, log=lambda _: None, **kw), hw, squeezes


def test_a_grasp_runs_its_phases_and_ends_at_the_observation_pose(cell):
    ex, hw, squeezes = make(cell)
    phases = []
    out = ex.execute_grasp(GRASP, feedback=lambda phase, _: phases.append(phase))
    assert out.success and out.message == "executed"
    order = [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p]
    assert order == list(PHASES)
    assert len(squeezes) == 1 and squeezes[0][4] == pytest.approx(0.03)
    assert tuple(hw.pose[:3]) == pytest.approx(cell.observation_pose)
    assert hw.width == pytest.approx(cell.gripper.max_opening)


def test_out_of_limit_grasp_is_rejected_and_nothing_moves(cell):
    ex, hw, squeezes = make(cell)
    before = hw.pose.copy()
    out = ex.execute_grasp([0.9, 0.0, 0.13, 0.0, 0.03])
    assert out.status == "rejected" and "x=0.9000" in out.message
    assert not squeezes and (hw.pose == before).all()


def test_cancel_mid_plan_opens_and_retreats(cell):
    ex, hw, squeezes = make(cell)
    seen = []

    def cancelled():
        return "hold" in seen

    out = ex.execute_grasp(GRASP, cancelled=cancelled, feedback=lambda p, _: seen.append(p))
    assert out.status == "canceled"
    assert hw.width == pytest.approx(cell.gripper.max_opening)
    assert hw.pose[2] == pytest.approx(cell.observation_pose[2])


def test_estop_stops_lifts_and_refuses_until_reset(cell):
    ex, hw, squeezes = make(cell, time_scale=1.0)
    result = {}
    worker = threading.Thread(target=lambda: result.update(out=ex.execute_grasp(GRASP)))
    worker.start()
    time.sleep(0.5)                     # on the way down from the observation pose
    t0 = time.monotonic()
    ex.estop()
    worker.join(30)
    assert time.monotonic() - t0 < 3.0
    out = result["out"]
    assert out.status == "aborted" and "e-stop" in out.message and not squeezes
    assert ex.refusal() and "e-stop" in ex.refusal()
    assert ex.execute_grasp(GRASP).status == "rejected"
    assert ex.reset_estop() == "e-stop cleared"
    hw.time_scale = 0.0
    assert ex.execute_grasp(GRASP).success


def test_a_robot_in_error_at_start_up_is_reported_and_refused_until_reset(cell):
    class Faulty(LocalArm):
        startup_error = "reflex: cartesian_reflex"
        recovered = 0

        def recover(self):
            self.recovered += 1
            return True

    hw = SimHardware(cell, lambda g: None)
    backend = Faulty(hw)
    logs = []
    ex = PlanExecutor(backend, cell, log=logs.append)
    assert "cartesian_reflex" in logs[0] and "reset_estop" in ex.refusal()
    assert "recovered" in ex.reset_estop() and backend.recovered == 1
    assert ex.execute_grasp(GRASP).success


def test_a_backend_error_mid_plan_aborts_safely_with_the_reason(cell):
    class Breaks(LocalArm):
        def set_width(self, width, speed):
            if width < self.hardware.width:         # the squeeze
                raise BackendError("hardware 'set_width' failed: gripper fault")
            return super().set_width(width, speed)

    hw = SimHardware(cell, lambda g: None)
    ex = PlanExecutor(Breaks(hw), cell, log=lambda _: None)
    out = ex.execute_grasp(GRASP)
    assert out.status == "aborted" and "gripper fault" in out.message
    assert hw.pose[2] == pytest.approx(cell.observation_pose[2])      # safe abort ran


def test_grasp_plan_phases_poses_and_limits(cell):
    limits = cell.workspace
    g = [0.6, 0.01, 0.13, 0.4, 0.03]
    plan = plan_grasp(g, cell, speed_scale=0.5)
    phases = [s.phase for s in plan]
    assert [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p] == list(PHASES)
    above = plan[1].pose
    assert (above.x, above.y) == (0.6, 0.01) and above.z == pytest.approx(0.13 + limits.clearance)
    assert above.yaw == pytest.approx(0.4) and not plan[1].guarded
    descend, squeeze, hold = plan[2], plan[3], plan[4]
    assert isinstance(descend, Move) and descend.pose.z == 0.13 and descend.guarded
    assert isinstance(squeeze, SetWidth) and squeeze.squeeze and squeeze.width == 0.03
    assert isinstance(hold, Wait) and hold.duration == limits.hold_time
    assert isinstance(plan[5], SetWidth) and not plan[5].squeeze
    assert plan[5].width == cell.gripper.max_opening
    assert plan[-1].pose.as_tuple()[:3] == tuple(cell.observation_pose)
    assert plan[1].speed == pytest.approx(limits.max_speed * 0.5)
    assert sum(isinstance(s, Move) and s.guarded for s in plan) == 1     # the descent only
    for bad, name in [([0.9, 0, 0.13, 0, 0.03], "x="), ([0.6, 0, 0.05, 0, 0.03], "z="),
                      ([0.6, 0, 0.13, 0, 0.2], "width="), ([0.6, 0, np.nan, 0, 0.03],
                                                            "non-finite")]:
        with pytest.raises(GraspRejected, match=name):
            plan_grasp(bad, cell)
    with pytest.raises(GraspRejected, match="speed_scale"):
        plan_grasp(g, cell, speed_scale=2.0)
    abort = abort_plan(HandPose(0.6, 0.0, 0.13, 0.2), cell)
    assert isinstance(abort[0], SetWidth) and abort[0].width == cell.gripper.max_opening
    assert abort[1].pose.z == pytest.approx(0.13 + limits.clearance)


def test_plan_from_a_hand_left_in_the_clay_opens_and_lifts_straight_up_first(cell):
    left = HandPose(0.58, -0.01, 0.12, 0.7)           # a driver died mid-squeeze here
    plan = plan_grasp([0.6, 0.01, 0.13, 0.4, 0.03], cell, start_pose=left)
    assert isinstance(plan[0], SetWidth) and plan[0].width == cell.gripper.max_opening
    assert isinstance(plan[1], Move) and plan[1].pose == HandPose(0.58, -0.01,
                                                                  safe_height(cell), 0.7)
    assert plan[2:] == plan_grasp([0.6, 0.01, 0.13, 0.4, 0.03], cell)
    up_high = HandPose(*cell.observation_pose, 0.0)
    assert plan_grasp([0.6, 0.01, 0.13, 0.4, 0.03], cell, start_pose=up_high) == \
        plan_grasp([0.6, 0.01, 0.13, 0.4, 0.03], cell)
    release = release_plan(HandPose(0.6, 0.0, 0.13, 0.2), cell)
    assert [type(s) for s in release] == [SetWidth, Move]
    assert release[1].pose.as_tuple() == pytest.approx((0.6, 0.0, 0.13 + cell.workspace.clearance,
                                                        0.2))


def test_driver_statuses_name_connection_estop_and_the_last_grasp(cell):
    ex, hw, _ = make(cell)
    backend, estop, gripper = ex.statuses("gripper_driver", "sim", "sim /sim/hardware")
    assert [s.level for s in (backend, estop, gripper)] == [OK, OK, OK]
    assert gripper.values["width"] == "unknown" and gripper.message == "idle"
    assert ex.execute_grasp(GRASP).success
    ex.execute_grasp([0.9, 0.0, 0.13, 0.0, 0.03])          # refused: counted, not aborted
    gripper = ex.statuses("gripper_driver", "sim", "x")[2]
    assert gripper.values["grasps_succeeded"] == 1 and gripper.values["grasps_rejected"] == 1
    assert gripper.values["width"] == pytest.approx(cell.gripper.max_opening)
    ex.estop()
    estop = ex.statuses("gripper_driver", "sim", "x")[1]
    assert estop.level == ERROR and "e-stop" in estop.message

    class Breaks(LocalArm):
        def set_width(self, width, speed):
            raise BackendError("gripper fault")

    broken = PlanExecutor(Breaks(SimHardware(cell, lambda g: None)), cell, log=lambda _: None)
    assert broken.execute_grasp(GRASP).status == "aborted"
    gripper = broken.statuses("gripper_driver", "sim", "x")[2]
    assert gripper.level == WARN and "gripper fault" in gripper.message
