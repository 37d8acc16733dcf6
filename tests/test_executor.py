"""The driver's plan executor on the simulated arm in this process (no ROS): phases, refusals,
cancel, e-stop and the start-up error state."""
import threading
import time

import pytest

from sculpt_msgs_py.cell_config import load_cell
from sculpt_robot.backends import BackendError
from sculpt_robot.executor import PlanExecutor
from sculpt_robot.motion import PHASES
from sculpt_sim.hardware import LocalBackend, SimHardware

GRASP = [0.6, 0.0, 0.13, 0.3, 0.03]


@pytest.fixture
def cell():
    return load_cell()


def make(cell, time_scale=0.0, **kw):
    squeezes = []
    hw = SimHardware(cell, squeezes.append, time_scale)
    return PlanExecutor(LocalBackend(hw), cell, log=lambda _: None, **kw), hw, squeezes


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
    class Faulty(LocalBackend):
        startup_error = "reflex: cartesian_reflex"
        recovered = 0

        def recover(self):
            self.recovered += 1

    hw = SimHardware(cell, lambda g: None)
    backend = Faulty(hw)
    logs = []
    ex = PlanExecutor(backend, cell, log=logs.append)
    assert "cartesian_reflex" in logs[0] and "reset_estop" in ex.refusal()
    assert "recovered" in ex.reset_estop() and backend.recovered == 1
    assert ex.execute_grasp(GRASP).success


def test_a_backend_error_mid_plan_aborts_safely_with_the_reason(cell):
    class Breaks(LocalBackend):
        def command(self, command, *a, **kw):
            if command == "grasp":
                raise BackendError("hardware 'grasp' failed: gripper fault")
            return super().command(command, *a, **kw)

    hw = SimHardware(cell, lambda g: None)
    ex = PlanExecutor(Breaks(hw), cell, log=lambda _: None)
    out = ex.execute_grasp(GRASP)
    assert out.status == "aborted" and "gripper fault" in out.message
    assert hw.pose[2] == pytest.approx(cell.observation_pose[2])      # safe abort ran
