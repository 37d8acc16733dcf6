"""Shared process plumbing for the project's nodes: init, spin, clean exit on SIGINT/SIGTERM."""
from __future__ import annotations

import signal
import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node


def run_node(make_node: Callable[[], Node], argv=None, threads: int = 4) -> int:
    """Run one node until Ctrl-C / SIGTERM; returns the process exit code.

    A MultiThreadedExecutor lets nodes put slow callbacks (inference, grasps) in their own
    callback group and stay responsive to other requests meanwhile.
    """
    rclpy.init(args=argv if argv is not None else sys.argv)
    # SIGTERM (systemd, bringup) ends the node like Ctrl-C does.
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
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
