"""Shared process plumbing for the project's nodes: init, spin, clean exit on SIGINT/SIGTERM."""
from __future__ import annotations

import sys
import threading
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node


def run_node(make_node: Callable[[], Node], argv=None, threads: int = 4) -> int:
    """Run one node until Ctrl-C / SIGTERM; returns the process exit code.

    A MultiThreadedExecutor lets nodes put slow callbacks (inference, grasps) in their own
    callback group and stay responsive to other requests meanwhile.
    """
    # rclpy's own handlers (SIGINT and SIGTERM) wake the executor and shut the context down:
    # a Python-level handler would only run once the blocking wait returns, i.e. never.
    rclpy.init(args=argv if argv is not None else sys.argv)
    node = None
    code = 0
    try:
        node = make_node()
        executor = MultiThreadedExecutor(num_threads=threads)
        executor.add_node(node)
        executor.spin()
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
