"""Episodes as rosbag2 directories (metadata.yaml + .mcap), written and read with `rosbags`.

Messages are serialised with rclpy's own CDR serialisation, so what is in the bag is exactly
what crossed DDS; rosbags supplies the rosbag2 container and the message definitions.
Topics of an episode:
  /<cam>/<cam>/depth/color/points   sensor_msgs/PointCloud2  camera clouds (one set per state)
  /sculpt/clay_cloud                 sensor_msgs/PointCloud2  fused cloud of each state
  /sculpt/goal_cloud                 sensor_msgs/PointCloud2  the goal
  /sculpt/executed_grasp             sculpt_msgs/Grasp        each grasp, after it is executed

Crash safety: rosbag2 writes metadata.yaml and the MCAP summary only on close, and rosbags
buffers messages in a 1 MB chunk. EpisodeWriter closes a chunk after every message and flushes
it to the OS, so a recorder killed with SIGKILL leaves an MCAP file of complete chunks that
only lacks its summary and footer (a torn last record at worst). ``read_episode`` reads such
an unfinished bag by scanning its records; ``repair_episode`` (``sculpt-bag-repair``) turns it
into a finished bag that any rosbag2 reader opens, keeping the original beside it.
"""
from __future__ import annotations

import argparse
import importlib
import struct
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
        self.write_raw(topic, msgtype_name(msg), serialize_message(msg), stamp_ns)

    def write_raw(self, topic: str, msgtype: str, data: bytes, stamp_ns: int) -> None:
        if topic not in self.connections:
            self.connections[topic] = self.writer.add_connection(topic, msgtype,
                                                                 typestore=self.store)
        self.writer.write(self.connections[topic], int(stamp_ns), data)
        # rosbags' MCAP storage internals (pinned version): end the chunk and hand it to the
        # OS now, so that it survives the process being killed.
        storage = self.writer.storage
        if storage.chunk.bio.tell():
            storage.close_chunk()
        storage.bio.flush()

    def close(self) -> None:
        self.writer.close()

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


MCAP_MAGIC = b"\x89MCAP0\r\n"
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x03, 0x04, 0x05, 0x06


def _records(buf: memoryview):
    """(opcode, content) of each complete record in buf; stops at a torn one."""
    pos = 0
    while pos + 9 <= len(buf):
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        if pos + 9 + length > len(buf):
            return
        yield op, buf[pos + 9:pos + 9 + length]
        pos += 9 + length


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    return bytes(buf[pos + 4:pos + 4 + n]).decode(), pos + 4 + n


def scan_unfinished(path: str | Path):
    """Yields (topic, msgtype, stamp_ns, raw CDR bytes) of every complete message of an
    unfinished episode's MCAP file, in file order (= recording order)."""
    files = sorted(Path(path).glob("*.mcap"))
    if not files:
        raise FileNotFoundError(f"{path}: no .mcap file (not an episode directory)")
    data = memoryview(files[0].read_bytes())
    if bytes(data[:8]) != MCAP_MAGIC:
        raise ValueError(f"{files[0]}: not an MCAP file")
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    for op, rec in _records(data[8:]):
        if op != OP_CHUNK:
            continue
        compression, pos = _string(rec, 28)       # start, end, size (u64 each), crc (u32)
        if compression:
            raise ValueError(f"{files[0]}: compressed chunks ({compression}) are not supported")
        for sub_op, sub in _records(rec[pos + 8:]):
            if sub_op == OP_SCHEMA:
                (sid,) = struct.unpack_from("<H", sub, 0)
                schemas[sid] = _string(sub, 2)[0]
            elif sub_op == OP_CHANNEL:
                cid, sid = struct.unpack_from("<HH", sub, 0)
                channels[cid] = (_string(sub, 4)[0], schemas[sid])
            elif sub_op == OP_MESSAGE:
                cid, _, stamp = struct.unpack_from("<HIQ", sub, 0)
                topic, msgtype = channels[cid]
                yield topic, msgtype, stamp, bytes(sub[22:])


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

