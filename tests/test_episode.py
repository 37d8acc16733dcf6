"""A Sculpt episode's parts without ROS (sculpt_core.episode): the sampler seeds, the watchdog
of a grasp in progress, the server-restart check, the outcome the action reports and what
/diagnostics shows; the loop node only wires them."""
import math

import numpy as np
import pytest

from sculpt_core.diagnostics import OK, WARN
from sculpt_core.episode import (EndpointWatch, EpisodeMonitor, EpisodeOutcome, GraspWatchdog,
                                 prediction_seed)
from sculpt_core.loop import LoopAborted, LoopResult


def test_prediction_seeds_follow_the_episode_seed_or_stay_random():
    assert [prediction_seed(7, k) for k in (1, 2, 15)] == [7001, 7002, 7015]
    assert prediction_seed(0, 3) == 0                     # 0: random sampling


def test_the_watchdog_aborts_a_silent_driver_and_an_overrun():
    now = [0.0]
    dog = GraspWatchdog(stall_timeout=5.0, total_timeout=12.0, clock=lambda: now[0])
    now[0] = 4.9
    dog.check()                                          # within the stall timeout
    dog.alive()                                          # feedback at 4.9
    now[0] = 9.8
    dog.check()
    now[0] = 10.0
    with pytest.raises(LoopAborted, match="gripper_driver silent for 5.0 s"):
        dog.check()
    dog.alive()
    now[0] = 12.5
    with pytest.raises(LoopAborted, match="no result within 12.0 s"):
        dog.check()


def test_a_server_is_renewed_when_its_endpoints_are_new():
    watch = EndpointWatch()
    assert not watch.renewed({b"a"})                      # first sight: nothing to compare
    assert not watch.renewed({b"a"})
    assert not watch.renewed(set())                       # gone: not a new one
    assert watch.renewed({b"b"})                          # restarted: a new endpoint
    assert not watch.renewed({b"b"})


def test_outcomes_carry_the_metrics_of_the_last_state():
    finished = LoopResult(grasps=[object(), object()], stop_reason="policy done",
                          metrics={"chamfer": 0.01, "emd": 0.02, "hausdorff": 0.03})
    ok = EpisodeOutcome.finished(finished)
    assert ok.success and (ok.status, ok.message, ok.grasps_executed) == \
        ("succeeded", "policy done", 2)
    assert (ok.chamfer, ok.emd, ok.hausdorff) == (0.01, 0.02, 0.03)
    canceled = EpisodeOutcome.finished(LoopResult(stop_reason="canceled",
                                                  metrics={"chamfer": 0.01, "hausdorff": 0.1}))
    assert canceled.status == "canceled" and math.isnan(canceled.emd)
    error = LoopAborted("capture failed: no cameras")
    error.partial = LoopResult(grasps=[object()], metrics={"chamfer": 0.02, "emd": 0.03,
                                                          "hausdorff": 0.04})
    aborted = EpisodeOutcome.failed(error, cancel_requested=False)
    assert (aborted.status, aborted.message, aborted.grasps_executed, aborted.chamfer) == \
        ("aborted", "capture failed: no cameras", 1, 0.02)
    early = EpisodeOutcome.failed(LoopAborted("no goal cloud"), cancel_requested=True)
    assert early.status == "canceled" and early.grasps_executed == 0
    assert math.isnan(early.chamfer)                      # nothing measured: not 0


def test_the_monitor_reports_the_step_the_goal_and_the_last_episode():
    monitor = EpisodeMonitor()
    episode, servers = monitor.statuses("sculpt_loop", {"capture": True, "policy": True,
                                                        "driver": True})
    assert episode.level == OK and episode.message == "idle" and servers.level == OK
    monitor.start("x", "", 5)
    monitor.state, monitor.grasp_index = "executing", 2
    episode, servers = monitor.statuses("sculpt_loop", {"capture": True, "policy": False,
                                                        "driver": True})
    assert episode.message == "executing (goal x, 2 grasps done)"
    assert episode.values["policy"] == "(server default)"
    assert servers.level == WARN and servers.message == "not reachable: policy"
    monitor.end(EpisodeOutcome("aborted", "prediction failed: NaN", 2, 0.02))
    episode, _ = monitor.statuses("sculpt_loop", {})
    assert episode.level == WARN and "aborted: prediction failed" in episode.message
    assert episode.values["last_grasps"] == 2 and monitor.predictions == 0
    np.testing.assert_allclose(episode.values["last_chamfer"], 0.02)
