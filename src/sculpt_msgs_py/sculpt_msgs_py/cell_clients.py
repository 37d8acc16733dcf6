"""Clients of the cell's perception, shared by the nodes that record what the cameras saw
(sculpt_loop, teach): the capture service and the newest cloud of each camera.
"""
from __future__ import annotations

import threading

from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2
from sculpt_msgs.srv import CaptureCloud

from .point_cloud2 import ns_to_stamp
from .runtime import wait_future, wait_until_ready

CAPTURE_SERVICE = "/sculpt/capture"


class CaptureFailed(RuntimeError):
    """No cloud came back; the message says why (service missing, timed out, refused)."""


class CaptureClient:
    """cloud_fusion's CaptureCloud: a fused cloud from camera clouds stamped after a time."""

    def __init__(self, node, callback_group=None, service: str = CAPTURE_SERVICE):
        self.service = service
        self.client = node.create_client(CaptureCloud, service, callback_group=callback_group)

    def ready(self) -> bool:
        return self.client.service_is_ready()

    def capture(self, not_before_ns: int, timeout: float, server_wait: float) -> PointCloud2:
        """The fused cloud; CaptureFailed when the service is not there within
        ``server_wait`` s, gives no answer within ``timeout`` + 10 s, or refuses."""
        if not wait_until_ready(self.client, server_wait):
            raise CaptureFailed(f"capture service {self.service} is not available")
        request = CaptureCloud.Request(not_before=ns_to_stamp(int(not_before_ns)),
                                       timeout=float(timeout))
        try:
            response = wait_future(self.client.call_async(request), timeout + 10, "capture")
        except TimeoutError as exc:
            raise CaptureFailed(str(exc)) from None
        if not response.success:
            raise CaptureFailed(f"capture failed: {response.message}")
        return response.cloud


class CameraCache:
    """The newest cloud of each camera topic (sensor-data QoS), for recording the clouds
    behind a state beside its fused cloud."""

    def __init__(self, node, topics, callback_group=None):
        self._latest: dict[str, PointCloud2] = {}
        self._lock = threading.Lock()
        for topic in topics:
            node.create_subscription(PointCloud2, topic,
                                     lambda msg, t=topic: self._store(t, msg),
                                     qos_profile_sensor_data, callback_group=callback_group)

    def _store(self, topic: str, msg: PointCloud2) -> None:
        with self._lock:
            self._latest[topic] = msg

    def snapshot(self) -> dict[str, PointCloud2]:
        with self._lock:
            return dict(self._latest)
