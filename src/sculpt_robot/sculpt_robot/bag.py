"""Episodes as rosbag2 directories (metadata.yaml + .mcap): the MCAP file written and salvaged
with ``mcap`` (the format's maintained library), finished bags read with ``rosbags``.

Messages are serialised with rclpy's own CDR serialisation, so what is in the bag is exactly
what crossed DDS; rosbags' type store supplies the message definitions (the schemas) and
their type hashes.
Topics of an episode:
  /<cam>/<cam>/depth/color/points   sensor_msgs/PointCloud2  camera clouds (one set per state)
  /sculpt/clay_cloud                 sensor_msgs/PointCloud2  fused cloud of each state
  /sculpt/goal_cloud                 sensor_msgs/PointCloud2  the goal
  /sculpt/executed_grasp             sculpt_msgs/Grasp        each grasp, after it is executed

Crash safety: metadata.yaml and the MCAP summary are written only on close. EpisodeWriter puts
every record in its own chunk and flushes it to the OS, so a recorder killed with SIGKILL
leaves an MCAP file of complete records that only lacks its summary and footer (a torn last
record at worst). ``read_episode`` reads such an unfinished bag with mcap's streaming reader;
``repair_episode`` (``sculpt-bag-repair``) turns it into a finished bag that any rosbag2 reader
opens, keeping the original beside it.
"""
from __future__ import annotations

import argparse
import importlib
import struct
from pathlib import Path

import yaml
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer as McapWriter
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.rosbag2 import Reader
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
    """Appends messages to a new rosbag2 directory: one MCAP file, written with the ``mcap``
    library, and rosbag2's metadata.yaml on close() (or at the end of the with-block)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.mkdir(parents=True)
        self.store = _typestore()
        self.file_name = f"{self.path.name}_0.mcap"
        self.file = open(self.path / self.file_name, "wb")
        # A chunk per record, uncompressed, flushed to the OS after each message: a recorder
        # killed with SIGKILL loses at most the message it was writing (rosbag2 compresses a
        # file only when it is closed; a killed one would leave nothing readable).
        self.writer = McapWriter(self.file, chunk_size=0, compression=CompressionType.NONE)
        self.writer.start(profile="ros2", library="sculpt_robot.bag")
        self.channels: dict[str, int] = {}
        self.schemas: dict[str, int] = {}
        self.topics: dict[str, dict] = {}       # topic -> type and count, for metadata.yaml
        self.first_ns = self.last_ns = None

    def write(self, topic: str, msg, stamp_ns: int) -> None:
        self.write_raw(topic, msgtype_name(msg), serialize_message(msg), stamp_ns)

    def write_raw(self, topic: str, msgtype: str, data: bytes, stamp_ns: int) -> None:
        if topic not in self.channels:
            if msgtype not in self.schemas:
                text, _ = self.store.generate_msgdef(msgtype, ros_version=2)
                self.schemas[msgtype] = self.writer.register_schema(msgtype, "ros2msg",
                                                                    text.encode())
            self.channels[topic] = self.writer.register_channel(topic, "cdr",
                                                                self.schemas[msgtype])
            self.topics[topic] = {"type": msgtype, "count": 0}
        stamp_ns = int(stamp_ns)
        self.writer.add_message(self.channels[topic], stamp_ns, data, stamp_ns)
        self.file.flush()
        self.topics[topic]["count"] += 1
        self.first_ns = stamp_ns if self.first_ns is None else min(self.first_ns, stamp_ns)
        self.last_ns = stamp_ns if self.last_ns is None else max(self.last_ns, stamp_ns)

    def close(self) -> None:
        if self.file.closed:
            return
        self.writer.finish()
        self.file.close()
        self._write_metadata()

    def _write_metadata(self) -> None:
        """rosbag2's metadata.yaml (format version 9, as rosbag2 writes it on Jazzy)."""
        count = sum(t["count"] for t in self.topics.values())
        start = self.first_ns or 0
        duration = {"nanoseconds": (self.last_ns or 0) - start}
        info = {
            "version": 9, "storage_identifier": "mcap", "duration": duration,
            "starting_time": {"nanoseconds_since_epoch": start}, "message_count": count,
            "topics_with_message_count": [{
                "topic_metadata": {"name": topic, "type": t["type"],
                                   "serialization_format": "cdr", "offered_qos_profiles": [],
                                   "type_description_hash": self.store.hash_rihs01(t["type"])},
                "message_count": t["count"]} for topic, t in self.topics.items()],
            "compression_format": "", "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [{"path": self.file_name,
                       "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": duration, "message_count": count}],
            "custom_data": {}, "ros_distro": "jazzy"}
        (self.path / "metadata.yaml").write_text(
            yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def is_finished(path: str | Path) -> bool:
    return (Path(path) / "metadata.yaml").is_file()


def read_episode(path: str | Path, topics=None):
    """Yields (topic, stamp_ns, rclpy message) in time order; unfinished bags (recorder
    killed) up to their last complete message. ``topics``: only these are deserialised (the
    camera clouds are most of an episode's bytes)."""
    path = Path(path)
    wanted = None if topics is None else set(topics)
    if not is_finished(path):
        for topic, msgtype, stamp, raw in scan_unfinished(path):
            if wanted is None or topic in wanted:
                yield topic, stamp, deserialize_message(raw, message_class(msgtype))
        return
    with Reader(path) as reader:
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        classes = {c.id: message_class(c.msgtype) for c in conns}
        for conn, stamp, raw in reader.messages(connections=conns):
            yield conn.topic, stamp, deserialize_message(bytes(raw), classes[conn.id])


def scan_unfinished(path: str | Path):
    """Yields (topic, msgtype, stamp_ns, raw CDR bytes) of every complete message of an
    unfinished episode's MCAP file (no summary or footer, maybe a torn last record), in file
    order (= recording order), read with mcap's streaming reader."""
    files = sorted(Path(path).glob("*.mcap"))
    if not files:
        raise FileNotFoundError(f"{path}: no .mcap file (not an episode directory)")
    schemas, channels = {}, {}
    with open(files[0], "rb") as f:
        records = StreamReader(f, emit_chunks=False).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except (EndOfFile, struct.error):          # the torn last record
                return
            except McapError as exc:
                raise ValueError(f"{files[0]}: {exc}") from None
            if isinstance(record, Schema):
                schemas[record.id] = record.name
            elif isinstance(record, Channel):
                channels[record.id] = (record.topic, schemas[record.schema_id])
            elif isinstance(record, Message):
                topic, msgtype = channels[record.channel_id]
                yield topic, msgtype, record.log_time, bytes(record.data)


def repair_episode(path: str | Path) -> int:
    """Finish an unfinished episode (recorder killed): rewrite its complete messages as a
    finished rosbag2 directory at ``path``; the original moves to ``<path>.unfinished``.
    Returns the number of messages kept; a finished bag is left as it is (returns -1)."""
    path = Path(path)
    if is_finished(path):
        return -1
    original = path.with_name(path.name + ".unfinished")
    path.rename(original)
    count = 0
    with EpisodeWriter(path) as writer:
        for topic, msgtype, stamp, raw in scan_unfinished(original):
            writer.write_raw(topic, msgtype, raw, stamp)
            count += 1
    return count


def repair_main(argv=None) -> None:
    parser = argparse.ArgumentParser(
        description="Finish episode bags whose recorder was killed (no metadata.yaml).")
    parser.add_argument("paths", nargs="+", type=Path)
    for path in parser.parse_args(argv).paths:
        kept = repair_episode(path)
        print(f"{path}: " + ("already finished" if kept < 0 else f"repaired, {kept} messages"))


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

