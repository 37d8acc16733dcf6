"""Shared process plumbing for the project's nodes: init, spin, clean exit on SIGINT/SIGTERM."""
from __future__ import annotations

import sys
import threading
import time
import uuid
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# Latched topics (the clay cloud, the loop's states): a late subscriber gets the last one.
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)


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
        if node is not None and not rclpy.ok():
            pass        # a callback caught mid-shutdown (SIGINT/SIGTERM): a clean exit
        else:
            print(f"[{getattr(node, 'get_name', lambda: 'node')()}] fatal: {exc}",
                  file=sys.stderr)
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


def send_goal_followed(client, goal, feedback_callback, timeout: float, on_lost=None):
    """Send an action goal and return its goal handle: the server's answer, or, when that
    answer is lost but the goal's feedback arrives, a handle for the goal the feedback shows
    running (``on_lost()`` is called then). A just-restarted server can accept a goal and drop
    its response ("failed to send response") before it has matched our reader, however long
    the client settled (DISCOVERY_SETTLE_S); feedback is a topic and still arrives. TimeoutError
    when neither comes within ``timeout`` seconds."""
    from unique_identifier_msgs.msg import UUID

    goal_id = UUID(uuid=list(uuid.uuid4().bytes))
    fed = threading.Event()

    def on_feedback(msg):
        fed.set()
        feedback_callback(msg)

    future = client.send_goal_async(goal, feedback_callback=on_feedback, goal_uuid=goal_id)
    return followed_handle(client, future, goal_id, fed, timeout, on_lost)


def followed_handle(client, future, goal_id, fed: threading.Event, timeout: float,
                    on_lost=None):
    """The goal handle ``future`` resolves to, or one built from ``goal_id`` once ``fed`` (the
    goal's feedback arrived) is set while ``future`` is still pending."""
    from rclpy.action.client import ClientGoalHandle

    answered = threading.Event()
    future.add_done_callback(lambda _: answered.set())
    deadline = time.monotonic() + timeout
    while not answered.wait(0.05):
        # Feedback can be taken a moment before the answer; a second's grace keeps the real one.
        if fed.is_set() and not answered.wait(1.0):
            if on_lost is not None:
                on_lost()
            response = client._action_type.Impl.SendGoalService.Response(accepted=True)
            return ClientGoalHandle(client, goal_id, response)
        if time.monotonic() > deadline:
            raise TimeoutError(f"goal: no answer within {timeout} s")
    return future.result()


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


def make_action_client(node, action_type, name: str, **kwargs):
    """An rclpy ActionClient safe to call from threads other than the executor's.

    rclpy (Jazzy) sends a goal/cancel/result request and only then registers its future; a
    response that the executor handles in between is dropped ("Ignoring unexpected goal
    response") and the caller waits forever. Seen here as a lost goal response about once
    in a few hundred goals. Sends and registrations happen under a lock, and the executor
    passes that lock before handling a response, so its request is always registered.
    """
    from rclpy.action import ActionClient

    class _LockedActionClient(ActionClient):
        def __init__(self, *args, **kw):
            self._request_lock = threading.RLock()
            super().__init__(*args, **kw)

        def send_goal_async(self, *args, **kw):
            with self._request_lock:
                return super().send_goal_async(*args, **kw)

        def _cancel_goal_async(self, goal_handle):
            with self._request_lock:
                return super()._cancel_goal_async(goal_handle)

        def _get_result_async(self, goal_handle):
            with self._request_lock:
                return super()._get_result_async(goal_handle)

        async def execute(self, taken_data):
            with self._request_lock:    # a barrier: the request of this response is registered
                pass
            return await super().execute(taken_data)

    return _LockedActionClient(node, action_type, name, **kwargs)
