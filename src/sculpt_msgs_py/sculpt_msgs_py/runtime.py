"""Shared process plumbing for the project's nodes: init, spin, a graceful exit on SIGINT/SIGTERM."""
from __future__ import annotations

import signal
import sys
import threading
import time
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

SIGNAL_CHECK_S = 0.1     # the executor's longest wait: how soon a signal is handled

# Latched topics (the clay cloud, the loop's states): a late subscriber gets the last one.
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)


def run_node(make_node: Callable[[], Node], argv=None, threads: int = 4) -> int:
    """Run one node until SIGINT / SIGTERM; returns the process exit code.

    A MultiThreadedExecutor lets nodes put slow callbacks (inference, grasps) in their own
    callback group and stay responsive to other requests meanwhile. The first SIGINT or SIGTERM
    runs the node's ``shutdown_gracefully()``, when it has one, while the executor keeps
    serving (the loop ends its episode with a reason and closes its bag; the driver aborts a
    grasp safely, which needs its hardware's answers); a second signal ends the process at once.
    """
    # Our own handlers: rclpy's would shut the context down at the first signal, before a
    # graceful stop could talk to anyone. The executor spins in short waits so that they run.
    rclpy.init(args=argv if argv is not None else sys.argv,
               signal_handler_options=SignalHandlerOptions.NO)
    requested, forced = threading.Event(), threading.Event()

    def on_signal(signum, frame):
        (forced if requested.is_set() else requested).set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = None
    code = 0
    try:
        node = make_node()
        executor = MultiThreadedExecutor(num_threads=threads)
        executor.add_node(node)
        while not requested.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=SIGNAL_CHECK_S)
        graceful = getattr(node, "shutdown_gracefully", None)
        if graceful is not None and rclpy.ok():
            stopping = threading.Thread(target=graceful, daemon=True)
            stopping.start()
            while stopping.is_alive() and not forced.is_set():
                executor.spin_once(timeout_sec=SIGNAL_CHECK_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # start-up errors (bad parameters) end the process with a reason
        print(f"[{getattr(node, 'get_name', lambda: 'node')()}] fatal: {exc}", file=sys.stderr)
        code = 1
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def wait_future(future, timeout: float, what: str = "request"):
    """Block this thread until an rclpy future is done (an executor must be spinning in
    another thread); TimeoutError naming ``what`` after ``timeout`` seconds."""
    done = threading.Event()
    future.add_done_callback(lambda _: done.set())
    if not done.wait(timeout):
        raise TimeoutError(f"{what}: no answer within {timeout} s")
    return future.result()


# Discovery is asymmetric: a client seeing the server does not mean the server has matched the
# client's response reader yet, and Fast DDS drops a response to an unmatched reader after
# ~100 ms ("client will not receive response"). A client that has just discovered its server
# therefore waits this long before its first request.
DISCOVERY_SETTLE_S = 1.0


def wait_until_ready(client, timeout: float) -> bool:
    """Wait for a service client's service or an action client's server; True when ready.

    Already-ready clients return at once; newly discovered ones after DISCOVERY_SETTLE_S.
    """
    is_ready = getattr(client, "server_is_ready", None) or client.service_is_ready
    if is_ready():
        return True
    waiter = getattr(client, "wait_for_server", None) or client.wait_for_service
    if not waiter(timeout_sec=timeout):
        return False
    time.sleep(DISCOVERY_SETTLE_S)
    return True


def take_newest(subscription):
    """The next message waiting in a subscription's reader, with its info dict (keys such as
    ``publication_sequence_number``), or None; taken directly, outside any executor.

    rclpy (7.1) has no public call for this: ``Subscription.handle.take_message`` is its
    executor's own internal path. It is the only way found to meet cloud_fusion's camera-rate
    figures (sculpt-bench-ingest, 4 x 640x480 clouds): subscription callbacks, serialised or
    not, at 4 x 15-30 Hz starve the node's timers (/sculpt/clay_cloud 1.0-1.6 Hz instead of
    4.7-8.9 Hz, captures p50 0.8-1.1 s instead of 0.15-0.27 s after not_before, at the same
    CPU).
    tests/test_runtime.py fails if rclpy changes it.
    """
    with subscription.handle:
        return subscription.handle.take_message(subscription.msg_type, subscription.raw)


class BackgroundNode:
    """An rclpy node spun by a SingleThreadedExecutor in a daemon thread, for command-line
    clients (demo, evaluation, load test) that block on futures with wait_future."""

    def __init__(self, name: str, context=None):
        from rclpy.executors import SingleThreadedExecutor
        if context is None and not rclpy.ok():
            rclpy.init()
        self.context = context
        self.node = rclpy.create_node(name, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self._spinner = threading.Thread(target=self._spin, daemon=True)
        self._spinner.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:       # shutdown while spinning
            pass

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self._spinner.join(timeout=5.0)     # exiting with the spin thread in C++ aborts
