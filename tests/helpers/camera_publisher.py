"""Publishes four rendered D415 clouds of a green block on the stage, as realsense-ros would.

    camera_publisher.py [--rate HZ] [--silent cam2] [--stop-after cam3=2.0] [--malformed cam4]
"""
import argparse
import sys

from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2

from sculpt_core.cell_config import load_cell
from sculpt_msgs_py.runtime import run_node
from sculpt_perception_tools.bench import render_messages


class CameraPublisher(Node):
    def __init__(self, args):
        super().__init__("camera_publisher")
        cell = load_cell()
        self.args = args
        self.clouds = render_messages(cell)
        self.cams = cell.cameras
        self.pubs = [self.create_publisher(PointCloud2, c.topic, qos_profile_sensor_data)
                     for c in self.cams]
        self.start = self.get_clock().now()
        self.count = 0
        self.create_timer(1.0 / args.rate, self.tick)

    def tick(self):
        now = self.get_clock().now()
        elapsed = (now - self.start).nanoseconds / 1e9
        stop_after = dict(s.split("=") for s in self.args.stop_after)
        self.count += 1
        for cam, pub, msg in zip(self.cams, self.pubs, self.clouds):
            name = cam.name
            if name in self.args.silent or elapsed > float(stop_after.get(name, 1e9)):
                continue
            msg.header.stamp = now.to_msg()
            if name in self.args.malformed and self.count % 2:
                bad = PointCloud2(header=msg.header, height=1, width=msg.width * msg.height,
                                  fields=msg.fields, point_step=msg.point_step,
                                  row_step=msg.row_step, data=bytes(16))
                pub.publish(bad)
                continue
            pub.publish(msg)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--rate", type=float, default=10.0)
    parser.add_argument("--silent", nargs="*", default=[])
    parser.add_argument("--stop-after", nargs="*", default=[])
    parser.add_argument("--malformed", nargs="*", default=[])
    args, ros_args = parser.parse_known_args()
    raise SystemExit(run_node(lambda: CameraPublisher(args), [sys.argv[0], *ros_args]))


if __name__ == "__main__":
    main()
