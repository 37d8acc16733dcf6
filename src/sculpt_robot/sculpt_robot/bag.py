"""Episodes as rosbag2 directories (metadata.yaml + .mcap), written and read with `rosbags`.

Messages are serialised with rclpy's own CDR serialisation, so what is in the bag is exactly
what crossed DDS; rosbags supplies the rosbag2 container and the message definitions.
Topics of an episode:
  /<cam>/camera/depth/color/points   sensor_msgs/PointCloud2  camera clouds (one set per state)
  /sculpt/clay_cloud                 sensor_msgs/PointCloud2  fused cloud of each state
  /sculpt/goal_cloud                 sensor_msgs/PointCloud2  the goal
  /sculpt/executed_grasp             sculpt_msgs/Grasp        each grasp, after it is executed
"""
from __future__ import annotations

import importlib
from pathlib import Path

from rclpy.serialization import deserialize_message, serialize_message
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

GRASP_TOPIC = "/sculpt/executed_grasp"
FUSED_TOPIC = "/sculpt/clay_cloud"
GOAL_TOPIC = "/sculpt/goal_cloud"


def _typestore():
    store = get_typestore(Stores.ROS2_JAZZY)
    msg_dir = Path(__file__).resolve().parents[2] / "sculpt_msgs" / "msg"
    if not msg_dir.is_dir():       # installed: the definitions are in the ament share dir
        from ament_index_python.packages import get_package_share_directory
        msg_dir = Path(get_package_share_directory("sculpt_msgs")) / "msg"
    types = {}
    for path in msg_dir.glob("*.msg"):
        types.update(get_types_from_msg(path.read_text(), f"sculpt_msgs/msg/{path.stem}"))
    store.register(types)
    return store


def msgtype_name(msg) -> str:
    module = type(msg).__module__.split(".")[0]
    return f"{module}/msg/{type(msg).__name__}"


def message_class(msgtype: str):
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


class EpisodeWriter:
    """Appends messages to a new rosbag2 directory; close() (or the with-block) finalises it."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.store = _typestore()
        # No file compression: rosbag2 compresses a file only when it is closed, so a killed
        # recorder would leave nothing readable.
        self.writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.connections = {}

    def write(self, topic: str, msg, stamp_ns: int) -> None:
        if topic not in self.connections:
            self.connections[topic] = self.writer.add_connection(topic, msgtype_name(msg),
                                                                 typestore=self.store)
        self.writer.write(self.connections[topic], int(stamp_ns), serialize_message(msg))

    def close(self) -> None:
        self.writer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_episode(path: str | Path):
    """Yields (topic, stamp_ns, rclpy message) in time order."""
    with Reader(Path(path)) as reader:
        classes = {c.id: message_class(c.msgtype) for c in reader.connections}
        for conn, stamp, raw in reader.messages():
            yield conn.topic, stamp, deserialize_message(bytes(raw), classes[conn.id])


def episode_states(path: str | Path, camera_topics: list[str]):
    """Group an episode into states: [{'cameras': {topic: msg}, 'fused': msg|None,
    'grasp_after': Grasp|None}], split at each executed grasp."""
    states = [{"cameras": {}, "fused": None, "grasp_after": None}]
    goal = None
    for topic, _, msg in read_episode(path):
        if topic == GRASP_TOPIC:
            states[-1]["grasp_after"] = msg
            states.append({"cameras": {}, "fused": None, "grasp_after": None})
        elif topic in camera_topics:
            states[-1]["cameras"][topic] = msg
        elif topic == FUSED_TOPIC:
            states[-1]["fused"] = msg
        elif topic == GOAL_TOPIC:
            goal = msg
    if not states[-1]["cameras"] and states[-1]["fused"] is None and len(states) > 1:
        states.pop()
    return states, goal

