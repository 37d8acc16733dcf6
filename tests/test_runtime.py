"""The node plumbing of sculpt_msgs_py.runtime, in this process: taking a subscription's newest
message outside any executor, the one place the project uses rclpy's internal take path (it
fails here first if an rclpy update changes that path)."""
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2

from helpers.ros_harness import next_domain_id
from sculpt_msgs_py.point_cloud2 import arrays_to_cloud, cloud_to_arrays
from sculpt_msgs_py.runtime import take_newest

import numpy as np

NEWEST = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                    reliability=ReliabilityPolicy.BEST_EFFORT)


def test_take_newest_reads_a_reader_no_executor_spins():
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=next_domain_id())
    try:
        pub_node = Node("publisher", context=context)
        sub_node = Node("unspun", context=context)       # no executor ever spins it
        publisher = pub_node.create_publisher(PointCloud2, "/cam/points", NEWEST)
        subscription = sub_node.create_subscription(PointCloud2, "/cam/points",
                                                    lambda msg: None, NEWEST)
        assert take_newest(subscription) is None                  # nothing yet
        deadline = time.monotonic() + 10
        while subscription.handle.get_publisher_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        clouds = [np.full((8, 3), k, np.float32) + 0.1 for k in range(3)]
        for k, xyz in enumerate(clouds):
            publisher.publish(arrays_to_cloud(xyz, "cam_optical_frame", k + 1))
            time.sleep(0.05)
        taken = None
        while taken is None and time.monotonic() < deadline:
            taken = take_newest(subscription)
            time.sleep(0.02)
        assert taken is not None, "nothing taken from the reader"
        msg, info = taken
        # depth 1: the newest frame only, with the publisher's sequence number
        np.testing.assert_array_equal(cloud_to_arrays(msg, False).xyz, clouds[-1])
        assert info["publication_sequence_number"] == 3
        assert take_newest(subscription) is None                  # taken once
    finally:
        rclpy.shutdown(context=context)
