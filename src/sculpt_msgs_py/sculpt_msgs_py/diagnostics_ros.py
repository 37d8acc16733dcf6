"""The one codec between ``diagnostics.Status`` and ``diagnostic_msgs``, and the timer that
publishes a node's statuses on /diagnostics.

Values become KeyValue strings: booleans ``true``/``false``, floats with 6 significant digits
(``nan``/``inf`` as such), sequences joined with ``", "``, None as ``""``. Reading back
(``from_diagnostic_array``) gives those strings: KeyValue carries no types.
"""
from __future__ import annotations

import math
import numbers
from typing import Callable

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from sculpt_core.diagnostics import ERROR, Status

DIAGNOSTICS_TOPIC = "/diagnostics"


def format_value(value) -> str:
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        value = float(value)
        return str(value) if not math.isfinite(value) else f"{value:.6g}"
    if isinstance(value, str):
        return value
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple, set, frozenset)):
        return ", ".join(format_value(v) for v in value)
    return str(value)


def _stamp(stamp) -> Time:
    if isinstance(stamp, Time):
        return stamp
    if hasattr(stamp, "to_msg"):                 # rclpy.time.Time
        return stamp.to_msg()
    ns = int(stamp)                              # integer nanoseconds
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def to_status_msg(status: Status) -> DiagnosticStatus:
    return DiagnosticStatus(level=bytes([int(status.level)]), name=status.name,
                            message=status.message, hardware_id=status.hardware_id,
                            values=[KeyValue(key=str(k), value=format_value(v))
                                    for k, v in status.values.items()])


def to_diagnostic_array(statuses: list[Status], stamp) -> DiagnosticArray:
    """``stamp``: a builtin_interfaces/Time, an rclpy Time or integer nanoseconds."""
    msg = DiagnosticArray(status=[to_status_msg(s) for s in statuses])
    msg.header.stamp = _stamp(stamp)
    return msg


def from_diagnostic_array(msg: DiagnosticArray) -> list[Status]:
    def level(raw):
        return raw[0] if isinstance(raw, (bytes, bytearray)) else int(raw)

    return [Status(name=s.name, level=level(s.level), message=s.message,
                   values={kv.key: kv.value for kv in s.values}, hardware_id=s.hardware_id)
            for s in msg.status]


def attach_diagnostics(node, statuses: Callable[[], list[Status]], period_s: float = 1.0,
                       topic: str = DIAGNOSTICS_TOPIC, callback_group=None):
    """Publish ``statuses()`` on ``topic`` every ``period_s`` (node clock stamps); returns the
    publisher. A ``statuses()`` that raises is logged (throttled) and published as one ERROR
    status naming the node: diagnostics must never take a node down, nor go silent."""
    if not period_s > 0:
        raise ValueError(f"parameter diagnostics_period must be > 0, got {period_s!r}")
    publisher = node.create_publisher(DiagnosticArray, topic, 10)
    name = node.get_name()

    def publish():
        stamp = node.get_clock().now()
        try:
            msg = to_diagnostic_array(list(statuses()), stamp)
        except Exception as exc:        # a bug in a status, or in a value it reads
            reason = f"diagnostics failed: {type(exc).__name__}: {exc}"
            node.get_logger().warning(reason, throttle_duration_sec=10.0)
            msg = to_diagnostic_array([Status(f"{name}: diagnostics", ERROR, reason)], stamp)
        publisher.publish(msg)

    node.create_timer(period_s, publish, callback_group=callback_group)
    return publisher


__all__ = ["DIAGNOSTICS_TOPIC", "format_value", "to_status_msg", "to_diagnostic_array",
           "from_diagnostic_array", "attach_diagnostics"]
