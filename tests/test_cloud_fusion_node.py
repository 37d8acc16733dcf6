"""cloud_fusion in a real process, fed by a camera publisher process."""
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from diagnostic_msgs.msg import DiagnosticArray
from sculpt_msgs.srv import CaptureCloud

from helpers.ros_harness import REPO, SMOKE_CLAY, next_domain_id, node_command, ros_environment
from sculpt_core.cell_config import load_cell
from sculpt_core.diagnostics import ERROR, OK, WARN
from sculpt_msgs_py.diagnostics_ros import from_diagnostic_array
from sculpt_msgs_py.point_cloud2 import cloud_to_arrays, ns_to_stamp
from sculpt_perception.virtual_camera import box_surface_samples
from sculpt_core.metrics import chamfer

pytestmark = pytest.mark.ros
PUBLISHER = [sys.executable, str(Path(__file__).parent / "helpers" / "camera_publisher.py")]
PARAMS = REPO / "config" / "cloud_fusion.yaml"


def fusion_node(*overrides):
    ros_args = []
    for o in overrides:
        ros_args += ["-p", o]
    return node_command("cloud_fusion", params=PARAMS, ros_args=ros_args)


def capture(ros_client, client, not_before_ns, timeout):
    req = CaptureCloud.Request(not_before=ns_to_stamp(not_before_ns), timeout=timeout)
    return ros_client.call(client, req, timeout=timeout + 20)


def now_ns(ros_client):
    return ros_client.node.get_clock().now().nanoseconds


def test_publishes_latched_clay_cloud_and_captures_after_a_time(launch, ros_client):
    launch(PUBLISHER)
    node = launch(fusion_node())
    client = ros_client.service(CaptureCloud, "/sculpt/capture")
    t0 = now_ns(ros_client)
    resp = capture(ros_client, client, t0, 5.0)
    assert resp.success, resp.message
    arrays = cloud_to_arrays(resp.cloud)
    assert arrays.xyz.shape == (2048, 3) and arrays.frame_id == "panda_link0"
    assert arrays.stamp_ns > t0 and arrays.rgb is not None
    # The publisher's scene (a block, realsense-ros layout and names) fuses within the stated
    # error: Chamfer < 6 mm to the block's true surface (its bottom is the synthesised base).
    cell = load_cell()
    size = np.array(cell.clay.size)
    centre = [*cell.stage.centre, cell.stage.top_z + size[2] / 2]
    faces, _ = box_surface_samples(centre, size)            # all but the bottom face
    top = faces[faces[:, 2] > cell.stage.top_z + size[2] - 1e-6]
    truth = np.concatenate([faces, top - [0.0, 0.0, size[2]]])
    assert chamfer(arrays.xyz, truth) < 0.006
    # A late joiner gets the last published cloud (transient local).
    time.sleep(0.5)
    got = threading.Event()
    clouds = []
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    ros_client.node.create_subscription(
        PointCloud2, "/sculpt/clay_cloud", lambda m: (clouds.append(m), got.set()), qos)
    assert got.wait(10.0), "no latched cloud"
    assert clouds[0].width * clouds[0].height == 2048
    # Nothing stamped after a time in the future: a clear failure after the timeout.
    start = time.monotonic()
    resp = capture(ros_client, client, now_ns(ros_client) + int(60e9), 0.5)
    assert not resp.success and "no camera clouds stamped after" in resp.message
    assert 0.4 < time.monotonic() - start < 5.0
    assert node.alive()


def test_dead_camera_fused_around_or_refused(launch, ros_client):
    # 2 Hz and a 2 s timeout: on 2 loaded cores four 10 Hz VGA streams lag past a short timeout,
    # and the live cameras must not be taken for dead ones.
    launch(PUBLISHER + ["--rate", "2", "--stop-after", "cam2=1.0"])
    launch(fusion_node("camera_timeout:=2.0", "min_cameras:=3"), name="fuse_others")
    client = ros_client.service(CaptureCloud, "/sculpt/capture")
    time.sleep(4.0)                                   # cam2 stopped at 1 s, stale after 3 s
    resp = capture(ros_client, client, now_ns(ros_client), 5.0)
    assert resp.success and "missing: " in resp.message, resp.message
    missing = resp.message.split("missing: ", 1)[1].rstrip(")").split(", ")
    assert "cam2" in missing and len(missing) < 4, resp.message
    assert cloud_to_arrays(resp.cloud).xyz.shape == (2048, 3)


def test_dead_camera_refused_when_configured(launch, ros_client):
    launch(PUBLISHER + ["--silent", "cam3"])
    launch(fusion_node("missing_camera:=refuse"))
    client = ros_client.service(CaptureCloud, "/sculpt/capture")
    resp = capture(ros_client, client, now_ns(ros_client), 1.5)
    assert not resp.success and "refused" in resp.message and "cam3" in resp.message


def test_capture_with_fewer_than_min_cameras_fails_with_the_reason(launch, ros_client):
    launch(PUBLISHER + ["--silent", "cam3"])
    launch(fusion_node("missing_camera:=fuse_others", "min_cameras:=4"))
    statuses = {}
    ros_client.node.create_subscription(
        DiagnosticArray, "/diagnostics",
        lambda m: statuses.update({s.name: s for s in from_diagnostic_array(m)}), 10)
    ros_client.wait_for(lambda: all(f"cloud_fusion: cam{i}" in statuses and statuses[
        f"cloud_fusion: cam{i}"].level == OK for i in (1, 2, 4)), 60, "three cameras live")
    client = ros_client.service(CaptureCloud, "/sculpt/capture")
    # Short of min_cameras the capture waits to its deadline, then names the cameras it had:
    # 10 s, so that each live camera has sent a frame by then even on loaded cores (at 5 s a
    # live one was missed, twice in the two-worker suite).
    resp = capture(ros_client, client, now_ns(ros_client), 10.0)
    assert not resp.success, resp.message
    assert "only 3 of 4 cameras" in resp.message and "missing: cam3" in resp.message
    assert "fewer than min_cameras=4" in resp.message
    # /diagnostics: per camera, and the fusion (the failed capture).
    ros_client.wait_for(lambda: int(statuses["cloud_fusion: fusion"].values[
        "captures_failed"]) == 1, 10, "diagnostics after the capture")
    cam1, cam3 = statuses["cloud_fusion: cam1"], statuses["cloud_fusion: cam3"]
    assert float(cam1.values["rate_hz"]) > 1.0, cam1
    assert int(cam1.values["published"]) > 0 and int(cam1.values["taken"]) > 0
    assert cam3.level == ERROR and "no cloud received on /cam3/cam3" in cam3.message
    fusion = statuses["cloud_fusion: fusion"]
    assert fusion.level == WARN and "fewer than min_cameras=4" in fusion.message


def test_malformed_clouds_dropped_with_warning_node_keeps_serving(launch, ros_client):
    launch(PUBLISHER + ["--malformed", "cam4"])
    node = launch(fusion_node())
    client = ros_client.service(CaptureCloud, "/sculpt/capture")
    for _ in range(3):
        resp = capture(ros_client, client, now_ns(ros_client), 5.0)
        assert resp.success, resp.message
    ros_client.wait_for(lambda: "dropping cloud on /cam4/cam4/depth/color/points" in
                        node.output(), 10.0, "malformed-cloud warning")
    assert "row_step" in node.output()
    assert node.alive()


def test_bad_parameter_stops_the_node_with_its_name(launch):
    node = launch(fusion_node("missing_camera:=sometimes"))
    node.proc.wait(30)
    assert node.proc.returncode == 1 and "missing_camera" in node.output()


def test_ingest_benchmark_runs_short(tmp_path):
    """The camera-rate benchmark (sculpt-bench-ingest), short: it runs and prints its figures
    (the figures themselves are for the note, never asserted)."""
    env = ros_environment(next_domain_id(), tmp_path)
    run = subprocess.run([sys.executable, "-m", "sculpt_perception_tools.bench_ingest", "--rates",
                          "15", "--duration", "2"], env=env, capture_output=True, text=True,
                         timeout=240)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    line = next(l for l in run.stdout.splitlines() if l.strip().startswith("15.0 Hz"))
    complete, requested = map(int, re.search(r"captures (\d+)/(\d+)", line).groups())
    assert requested >= 2 and complete >= 1, run.stdout
    assert re.search(r"frames: \d+ published, \d+ taken, \d+ fused", run.stdout), run.stdout


def test_aligned_depth_clouds_fuse_only_where_the_cell_expects_the_colour_frame(
        launch, ros_client, tmp_path):
    # realsense-ros with align_depth.enable: clouds in camN_color_optical_frame (here with NaN
    # holes, the other invalid-depth option). The default cell expects the depth frame.
    cell_text = (REPO / "config" / "cell.yaml").read_text()
    colour_cell = tmp_path / "cell_colour.yaml"
    colour_cell.write_text(cell_text.replace("_depth_optical_frame", "_color_optical_frame"))
    launch(node_command("fake_hardware", params=REPO / "config" / "fake_hardware.yaml",
                        ros_args=[*SMOKE_CLAY, "-p", "align_depth:=true",
                                  "-p", "invalid_depth:=nan", "-p", "camera_rate:=2.0"]))
    refusing = launch(fusion_node())
    client = ros_client.service(CaptureCloud, "/sculpt/capture")
    ros_client.wait_for(lambda: "frame_id 'cam1_color_optical_frame', expected "
                        "'cam1_depth_optical_frame'" in refusing.output(), 60, "frame warning")
    resp = capture(ros_client, client, now_ns(ros_client), 2.0)
    assert not resp.success
    refusing.stop()
    accepting = launch(fusion_node(f"cell_config:={colour_cell}"))
    ros_client.wait_for(lambda: "fusing 4 cameras" in accepting.output(), 30, "second node")
    client = ros_client.service(CaptureCloud, "/sculpt/capture")
    time.sleep(1.0)                     # the stopped node's service must not take the request
    resp = capture(ros_client, client, now_ns(ros_client), 5.0)
    assert resp.success and "missing" not in resp.message, resp.message
    assert cloud_to_arrays(resp.cloud).xyz.shape == (2048, 3)
