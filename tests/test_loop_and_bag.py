"""The loop library's stop rules, and crash-safe episode bags (recorder killed)."""
import os
import subprocess
import sys

import numpy as np
import pytest
from mcap_ros2.reader import read_ros2_messages
from rosbags.rosbag2 import Reader

from sculpt_msgs_py.point_cloud2 import cloud_to_arrays
from sculpt_core.prediction import Prediction
from sculpt_robot.bag import (FUSED_TOPIC, GRASP_TOPIC, is_finished, read_episode,
                              repair_episode, scan_unfinished)
from sculpt_core.loop import LoopAborted, LoopSettings, sculpt

GOAL = np.random.default_rng(0).normal(0, 0.02, (256, 3))


def fake_cell():
    """capture/predict/execute over a list: every prediction is a chunk of 3 grasps."""
    executed = []
    state = [GOAL + 0.01]
    grasp = np.array([0.6, 0.0, 0.13, 0.1, 0.03])

    def capture(_):
        return state[0]

    def predict(s, g, previous):
        return Prediction(np.stack([grasp] * 3), False, np.zeros((0, 6)), 0.01)

    def execute(g):
        executed.append(g)
        state[0] = state[0] * 0.99
        return len(executed)

    return executed, capture, predict, execute


def test_chunk_stops_when_its_policy_is_gone():
    executed, capture, predict, execute = fake_cell()
    calls = []

    def confirm():
        calls.append(len(executed))
        if len(executed) >= 2:
            raise LoopAborted("policy server not answering")

    with pytest.raises(LoopAborted, match="not answering") as info:
        sculpt(GOAL, capture, predict, execute, LoopSettings(max_grasps=9),
               with_emd=False, confirm_policy=confirm)
    assert len(executed) == 2 and calls == [1, 2]   # before each queued grasp, not the first
    assert len(info.value.partial.grasps) == 2 and info.value.partial.metrics["chamfer"] > 0


def test_chunks_run_whole_while_the_policy_answers():
    executed, capture, predict, execute = fake_cell()
    out = sculpt(GOAL, capture, predict, execute, LoopSettings(max_grasps=7), with_emd=False,
                 confirm_policy=lambda: None)
    assert len(executed) == 7 and out.stop_reason == "max_grasps (7)"


RECORDER = """
import os, sys, numpy as np
from sculpt_robot.bag import EpisodeWriter, FUSED_TOPIC, GRASP_TOPIC
from sculpt_msgs_py.point_cloud2 import arrays_to_cloud
from sculpt_msgs_py.grasp import vector_to_grasp
w = EpisodeWriter(sys.argv[1])
for i in range(4):
    w.write(FUSED_TOPIC, arrays_to_cloud(np.full((2048, 3), i, np.float32), "panda_link0", i),
            10 * i)
    w.write(GRASP_TOPIC, vector_to_grasp([0.6, 0, 0.13, 0.1, 0.01 * (i + 1)]), 10 * i + 1)
os.kill(os.getpid(), 9)
"""


def test_a_stop_token_before_min_grasps_is_asked_again():
    """The policy says done on the fresh block, then on every state: with min_grasps 2 the
    loop executes the chunks' grasps and asks again until two grasps are done."""
    executed, capture, _, execute = fake_cell()
    grasp = np.array([0.6, 0.0, 0.13, 0.1, 0.03])
    answers = iter([Prediction(np.zeros((0, 5)), True, np.zeros((0, 6)), 0.0),
                    Prediction(grasp[None], True, np.zeros((0, 6)), 0.0),
                    Prediction(grasp[None], True, np.zeros((0, 6)), 0.0),
                    Prediction(np.zeros((0, 5)), True, np.zeros((0, 6)), 0.0)])
    out = sculpt(GOAL, capture, lambda *a: next(answers), execute,
                 LoopSettings(max_grasps=9, min_grasps=2), with_emd=False)
    assert len(executed) == 2 and out.stop_reason == "policy done"
    # Default 0: the first stop token is taken.
    out = sculpt(GOAL, capture, lambda *a: Prediction(np.zeros((0, 5)), True, np.zeros((0, 6)),
                                                     0.0), execute, LoopSettings(), with_emd=False)
    assert len(out.grasps) == 0 and out.stop_reason == "policy done"
    # A policy that only ever says done before min_grasps is an abort with the reason.
    with pytest.raises(LoopAborted, match="stop token before min_grasps"):
        sculpt(GOAL, capture, lambda *a: Prediction(np.zeros((0, 5)), True, np.zeros((0, 6)),
                                                    0.0), execute, LoopSettings(min_grasps=1),
               with_emd=False)


def test_killed_recorder_leaves_a_readable_bag_that_repairs(tmp_path):
    path = tmp_path / "episode"
    proc = subprocess.run([sys.executable, "-c", RECORDER, str(path)])
    assert proc.returncode == -9 and not is_finished(path)
    messages = list(read_episode(path))
    assert [t for t, _, _ in messages] == [FUSED_TOPIC, GRASP_TOPIC] * 4
    assert messages[-1][2].width == pytest.approx(0.04)
    assert cloud_to_arrays(messages[-2][2]).xyz[0, 0] == 3.0
    # A torn last record (killed mid-write) loses only that message.
    mcap = next(path.glob("*.mcap"))
    os.truncate(mcap, mcap.stat().st_size - 60)     # into the last chunk, past its index
    assert len(list(scan_unfinished(path))) == 7
    assert repair_episode(path) == 7 and is_finished(path)
    assert (tmp_path / "episode.unfinished").is_dir()
    with Reader(path) as reader:                   # rosbags, a rosbag2 reader
        assert reader.message_count == 7
    repaired = list(read_episode(path))
    assert [t for t, _, _ in repaired] == [FUSED_TOPIC, GRASP_TOPIC] * 3 + [FUSED_TOPIC]
    # mcap-ros2-support decodes it from the schemas in the file alone
    decoded = list(read_ros2_messages(str(next(path.glob("*.mcap")))))
    assert [m.channel.topic for m in decoded] == [t for t, _, _ in repaired]
    assert [m.ros_msg.width for m in decoded if m.channel.topic == GRASP_TOPIC] == \
        [msg.width for t, _, msg in repaired if t == GRASP_TOPIC]
    assert repair_episode(path) == -1            # finished bags are left alone
