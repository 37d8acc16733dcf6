"""What the nodes delegate to, tested without processes: the capture wait (cloud_fusion), the
episode recorder (sculpt_loop), the camera streams and replay (fake_hardware)."""
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from sculpt_core.cell_config import load_cell
from sculpt_msgs_py.grasp import vector_to_grasp
from sculpt_msgs_py.point_cloud2 import arrays_to_cloud, cloud_to_arrays
from sculpt_core.diagnostics import ERROR, OK, WARN
from sculpt_perception.capture import wait_for_group
from sculpt_perception.ingest import IngestStats
from sculpt_perception.sync import CloudSynchronizer
from sculpt_robot.bag import GOAL_TOPIC, GRASP_TOPIC, is_finished, read_episode
from sculpt_robot.recorder import EpisodeRecorder
from sculpt_sim.camera_streams import CameraStreams, RecordedEpisode, cell_with_depth_mode

REPO = Path(__file__).resolve().parents[1]
S = 1_000_000_000


class Clock:
    def __init__(self):
        self.t = 10 * S

    def __call__(self):
        return self.t


def synchroniser(clock, names=("a", "b"), timeout_s=1.0):
    return CloudSynchronizer(list(names), int(0.05 * S), int(timeout_s * S))


def test_capture_waits_for_every_camera_after_not_before():
    clock = Clock()
    sync = synchroniser(clock)
    sync.add("a", 9 * S, "old-a", clock())
    sync.add("b", 9 * S, "old-b", clock())

    def later():
        time.sleep(0.2)
        sync.add("a", 11 * S, "new-a", clock())
        sync.add("b", 11 * S + 1000, "new-b", clock())
    threading.Thread(target=later).start()
    t0 = time.monotonic()
    wait = wait_for_group(sync, 10 * S, 5.0, "fuse_others", clock, 1.0)
    assert 0.15 < time.monotonic() - t0 < 2.0
    assert wait.group.members == {"a": "new-a", "b": "new-b"} and not wait.group.missing


def test_capture_refuses_at_once_on_a_dead_camera_or_fuses_the_others():
    clock = Clock()
    sync = synchroniser(clock)
    sync.add("a", 11 * S, "a", clock())
    clock.t += 2 * S                         # b never sent: dead after 1 s; a still fresh
    sync.add("a", 12 * S, "a2", clock())
    t0 = time.monotonic()
    refused = wait_for_group(sync, 10 * S, 5.0, "refuse", clock, 1.0)
    assert time.monotonic() - t0 < 0.5 and refused.group is None
    assert "refused: no cloud for 1.0 s from b" in refused.reason
    fused = wait_for_group(sync, 10 * S, 5.0, "fuse_others", clock, 1.0)
    assert fused.group.members == {"a": "a2"} and fused.group.missing == ["b"]


def test_a_camera_not_heard_from_yet_is_dead_only_after_the_timeout():
    clock = Clock()
    sync = CloudSynchronizer(["a", "b"], int(0.05 * S), S, start_ns=clock())
    sync.add("a", 11 * S, "a", clock())
    assert sync.dead(clock()) == []                  # just started: b may still come
    clock.t += 2 * S
    assert sync.dead(clock()) == ["a", "b"]


def test_capture_times_out_with_the_reason():
    clock = Clock()
    sync = synchroniser(clock)
    sync.add("a", 9 * S, "stale", clock())
    sync.add("b", 9 * S, "stale", clock())
    wait = wait_for_group(sync, 10 * S, 0.3, "fuse_others", clock, 1.0)
    assert wait.group is None and "no camera clouds stamped after 10.000 s" in wait.reason


def test_capture_short_of_min_cameras_waits_then_fails_with_the_reason():
    clock = Clock()
    sync = synchroniser(clock, names=("a", "b", "c"))
    sync.add("a", 11 * S, "a", clock())
    sync.add("b", 11 * S, "b", clock())
    clock.t += 2 * S                               # c dead; a and b fresh again
    sync.add("a", 12 * S, "a2", clock())
    sync.add("b", 12 * S, "b2", clock())
    t0 = time.monotonic()
    short = wait_for_group(sync, 10 * S, 0.3, "fuse_others", clock, 1.0, min_cameras=3)
    assert time.monotonic() - t0 >= 0.29 and short.group is None     # waited for c
    assert short.reason == ("only 2 of 3 cameras (a, b; missing: c), fewer than "
                            "min_cameras=3")
    enough = wait_for_group(sync, 10 * S, 0.3, "fuse_others", clock, 1.0, min_cameras=2)
    assert enough.group.members == {"a": "a2", "b": "b2"} and enough.group.missing == ["c"]


def test_ingest_counts_every_frame_it_does_not_fuse():
    stats = IngestStats({"cam1": "/cam1/cam1/depth/color/points"})
    for seq, t in ((1, 0.0), (2, 0.1), (5, 0.4), (9, 0.8), (10, 0.9)):  # 3 and 2 skipped
        stats.taken("cam1", int(t * S), seq)
        stats.stored("cam1", int(t * S))
    stats.used("cam1", int(0.9 * S), 1234)            # the other 4 taken ones superseded
    stats.malformed("cam1", "row_step too small")
    totals = stats.totals()["cam1"]
    assert totals == {"published": 10, "taken": 5, "used": 1, "skipped": 5, "superseded": 4,
                      "malformed": 1}
    (status,) = stats.statuses("cloud_fusion", int(1.0 * S))
    assert status.level == OK and status.values["rate_hz"] == pytest.approx(10.0)
    assert status.values["dropped"] == 10 and status.values["points_after_crop"] == 1234
    stats.taken("cam1", int(1.0 * S), 3)              # the camera driver restarted; 1, 2 lost
    assert stats.totals()["cam1"]["published"] == 13
    assert stats.totals()["cam1"]["skipped"] == 7
    late = stats.statuses("cloud_fusion", int(3.5 * S))[0]      # silent for 2.5 s
    assert late.level == WARN and "last cloud 2.5 s ago" in late.message
    assert stats.statuses("cloud_fusion", int(9 * S))[0].level == ERROR
    never = IngestStats({"cam2": "/cam2/cam2/depth/color/points"}).statuses("n", S)[0]
    assert never.level == ERROR and "no cloud received on /cam2/cam2" in never.message


def test_recorder_writes_goal_states_grasps_and_repairs_what_a_crash_left(tmp_path):
    cell = load_cell()
    cloud = arrays_to_cloud(np.random.default_rng(0).normal(size=(64, 3)), cell.base_frame, 1)
    cams = {cam.topic: arrays_to_cloud(np.ones((8, 3)), cam.frame_id, 1)
            for cam in cell.cameras[:2]}
    rec = EpisodeRecorder(tmp_path)
    first = rec.start("x", cloud, 1)
    rec.state(cams, cloud, 2)
    rec.grasp(vector_to_grasp([0.6, 0.0, 0.13, 0.1, 0.03]), 3)
    second = rec.start("x", cloud, 4)          # same second: a new directory, nothing lost
    rec.close()
    assert first != second and is_finished(first) and is_finished(second)
    topics = [t for t, _, _ in read_episode(first)]
    assert topics[0] == GOAL_TOPIC and topics[-1] == GRASP_TOPIC and len(topics) == 5
    # An episode left without metadata (recorder killed) is repaired by the next recorder.
    (first / "metadata.yaml").unlink()
    logs = []
    EpisodeRecorder(tmp_path, logs.append)
    assert is_finished(first) and (tmp_path / f"{first.name}.unfinished").is_dir()
    assert any("repaired unfinished episode" in m for m in logs)


def test_camera_streams_publish_each_cameras_frame_and_mute_on_request():
    cell = cell_with_depth_mode(load_cell(), "424x240", 3.0)
    streams = CameraStreams(cell, organized=True)
    n = 424 * 240
    views = {c.name: (np.full((n, 3), 0.3, np.float32), np.zeros((n, 3), np.uint8))
             for c in cell.cameras}
    streams.show_rendered(views)
    out = streams.stamped(stamp := arrays_to_cloud(np.zeros((1, 3)), "f", 5).header.stamp)
    assert [i for i, _ in out] == [0, 1, 2, 3]
    msg = out[1][1]
    assert msg.header.frame_id == cell.cameras[1].frame_id and (msg.width, msg.height) == \
        (424, 240) and msg.header.stamp == stamp
    assert streams.mute("cam2, cam4") == "" and [i for i, _ in streams.stamped(stamp)] == [0, 2]
    assert "unknown cameras ['cam9']" in streams.mute("cam9")
    assert streams.muted == {"cam2", "cam4"}                   # a refused change keeps the old
    with pytest.raises(ValueError, match="camera resolution"):
        cell_with_depth_mode(cell, "320x240", 3.0)


def test_recorded_episode_replays_one_state_per_squeeze():
    cell = load_cell()
    episode = RecordedEpisode(REPO / "tests" / "fixtures" / "replay_x",
                              [c.topic for c in cell.cameras])
    first = {t: cloud_to_arrays(m, False).xyz for t, m in episode.cameras().items()}
    assert len(first) == 4
    assert episode.advance() == 1 and episode.advance() == 2 and episode.advance() == 2
    last = episode.cameras()
    topic = next(iter(first))
    assert not np.array_equal(first[topic], cloud_to_arrays(last[topic], False).xyz)


# --- cloud_fusion's library: frames in, the clay cloud out, captures answered ---------------

@pytest.fixture(scope="module")
def camera_frames():
    from sculpt_perception_tools.bench import render_messages
    return render_messages(load_cell())


def test_cloud_fusion_fuses_each_group_once_counts_every_frame_and_answers_captures(
        camera_frames):
    from sculpt_perception.fusion import FusionConfig
    from sculpt_perception.fusion_service import CloudFusion, FusionParameters
    cell = load_cell()
    clock, warnings = Clock(), []
    fusion = CloudFusion(FusionConfig.from_cell(cell), FusionParameters(),
                         [c.topic for c in cell.cameras], clock,
                         lambda kind, message: warnings.append((kind, message)))
    assert fusion.latest_cloud() is None                      # nothing heard yet
    for k, (cam, msg) in enumerate(zip(cell.cameras, camera_frames)):
        msg.header.stamp.sec, msg.header.stamp.nanosec = 10, 1000 * k
        fusion.frame(cam.name, msg, sequence=1)
    cloud = fusion.latest_cloud()
    assert cloud_to_arrays(cloud).xyz.shape == (2048, 3)
    assert cloud.header.frame_id == cell.base_frame
    assert fusion.latest_cloud() is None                      # the same group: published once
    # A frame in another frame id is dropped, counted and warned about; the others still fuse.
    bad = camera_frames[1]
    bad.header.frame_id = "world"
    fusion.frame(cell.cameras[1].name, bad, sequence=3)        # sequence 2 never arrived
    bad.header.frame_id = cell.cameras[1].frame_id
    counts = fusion.ingest.totals()[cell.cameras[1].name]
    assert counts["malformed"] == 1 and counts["skipped"] == 1 and counts["used"] == 1
    assert warnings and warnings[-1][0] == "malformed" and "frame_id 'world'" in \
        warnings[-1][1]
    # A capture after the frames' stamps: refreshed frames fused and published once.
    published = []

    def take():
        for k, (cam, msg) in enumerate(zip(cell.cameras, camera_frames)):
            msg.header.stamp.sec = 11
            fusion.frame(cam.name, msg, sequence=4)

    ok, message, cloud = fusion.capture(10_500_000_000, 2.0, take, lambda: True,
                                        published.append)
    assert ok and message.startswith("fused cam1, cam2, cam3, cam4") and published == [cloud]
    assert fusion.latest_cloud() is None                      # the capture published it
    statuses = {s.name: s for s in fusion.statuses("cloud_fusion")}
    assert statuses["cloud_fusion: fusion"].level == OK
    assert statuses["cloud_fusion: fusion"].values["captures_succeeded"] == 1
    # Short of min_cameras: the capture fails at its deadline naming the cameras it had.
    clock.t += 20 * S
    ok, message, cloud = fusion.capture(clock.t, 0.05, lambda: None, lambda: True,
                                        published.append)
    assert not ok and cloud is None and "no camera clouds stamped after" in message
    assert {s.name: s for s in fusion.statuses("cloud_fusion")}[
        "cloud_fusion: fusion"].level == WARN
    # A recalibration (cam2 2 cm off) is fused with from the next group on.
    moved = cell.camera("cam2").base_from_camera.copy()
    moved[:3, 3] += [0.0, 0.02, 0.0]
    fusion.use_extrinsics({"cam2": moved})
    assert np.allclose(fusion.cfg.camera("cam2").base_from_camera, moved)
    with pytest.raises(ValueError, match="unknown camera"):
        fusion.use_extrinsics({"cam9": moved})
