"""cloud_fusion in a real process, fed by a camera publisher process."""
import sys
import threading
import time
from pathlib import Path

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from sculpt_msgs.srv import CaptureCloud

from ros_harness import REPO, node_command
from sculpt_msgs_py.point_cloud2 import cloud_to_arrays, ns_to_stamp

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
    launch(fusion_node("camera_timeout:=2.0"), name="fuse_others")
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


def test_malformed_clouds_dropped_with_warning_node_keeps_serving(launch, ros_client):
    launch(PUBLISHER + ["--malformed", "cam4"])
    node = launch(fusion_node())
    client = ros_client.service(CaptureCloud, "/sculpt/capture")
    for _ in range(3):
        resp = capture(ros_client, client, now_ns(ros_client), 5.0)
        assert resp.success, resp.message
    ros_client.wait_for(lambda: "dropping cloud on /cam4/camera/depth/color/points" in
                        node.output(), 10.0, "malformed-cloud warning")
    assert "row_step" in node.output()
    assert node.alive()


def test_bad_parameter_stops_the_node_with_its_name(launch):
    node = launch(fusion_node("missing_camera:=sometimes"))
    node.proc.wait(30)
    assert node.proc.returncode == 1 and "missing_camera" in node.output()
