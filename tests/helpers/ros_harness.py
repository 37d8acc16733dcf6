"""Test harness: real ROS 2 processes on an isolated DDS domain, and an in-test client node.

Each test gets its own ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and ROS_LOG_DIR, so
tests never hear each other or other machines. Node processes are stopped with SIGINT (then
SIGKILL after a grace period) and their output is kept for the failure report.
"""
from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import rclpy
from sculpt_msgs_py.goal_client import GoalClient
from sculpt_msgs_py.runtime import BackgroundNode, wait_future, wait_until_ready

REPO = Path(__file__).resolve().parents[2]
VENV_BIN = Path(sys.executable).parent
# fake_hardware for graph and plumbing tests: the voxel smoke-test clay (~50x faster than the
# faithful MPM clay, whose own tests are test_mpm.py and the data-loop test) seen by D415s in
# their 424x240 depth mode (a quarter of the pixels to render, send and fuse; the VGA layout is
# test_cloud_fusion_node.py's and test_sim.py's).
SMOKE_CLAY = ["-p", "backend:=voxel", "-p", "camera_resolution:=424x240"]
_domain_counter = itertools.count()


def next_domain_id() -> int:
    """A DDS domain of its own for a test: 1..100 (above 101 the default DDS ports clash with
    ephemeral ports on Linux), split between pytest-xdist workers so that two workers never
    share one."""
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:] or 0)
    span = 100 // max(1, workers)
    return 1 + worker * span + (os.getpid() * 7 + next(_domain_counter)) % span


def ros_environment(domain_id: int, log_dir: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=str(log_dir), PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1",
               OMP_WAIT_POLICY="PASSIVE", RCUTILS_COLORIZED_OUTPUT="0",
               FASTRTPS_DEFAULT_PROFILES_FILE=str(REPO / "config" / "fastdds_large_data.xml"))
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env


class NodeProcess:
    """One node (or any command) in its own process."""

    def __init__(self, argv: list[str], env: dict[str, str], log_path: Path):
        self.argv = argv
        self.log_path = log_path
        self._log = open(log_path, "wb")
        self.proc = subprocess.Popen(argv, env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                     start_new_session=True)

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, grace: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(grace)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self._log.close()
        return self.proc.returncode

    def kill(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()


def node_command(executable: str, *args: str, params: Path | str | None = None,
                 ros_args: list[str] | None = None) -> list[str]:
    """Command line for a console script installed in the venv, with ROS arguments."""
    argv = [str(VENV_BIN / executable), *args]
    extra = ["--params-file", str(params)] if params else []
    extra += list(ros_args or [])      # after the file, so -p overrides win
    if extra:
        argv += ["--ros-args", *extra]
    return argv


class RosClient(BackgroundNode):
    """An rclpy node in the test process on the test's domain, spun by a background thread."""

    def __init__(self, domain_id: int, name: str = "test_client"):
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(REPO / "config" /
                                                           "fastdds_large_data.xml")
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain_id)
        super().__init__(name, context=context)

    @staticmethod
    def wait_future(future, timeout: float):
        return wait_future(future, timeout)

    def service(self, srv_type, name: str, timeout: float = 30.0):
        client = self.node.create_client(srv_type, name)
        if not wait_until_ready(client, timeout):
            raise TimeoutError(f"service {name} did not appear within {timeout} s")
        return client

    def call(self, client, request, timeout: float = 30.0):
        return self.wait_future(client.call_async(request), timeout)

    def action(self, action_type, name: str, timeout: float = 30.0) -> GoalClient:
        client = GoalClient(self.node, action_type, name)
        if not wait_until_ready(client, timeout):
            raise TimeoutError(f"action {name} did not appear within {timeout} s")
        return client

    def run_action(self, client: GoalClient, goal, timeout: float = 60.0, feedback=None):
        """Send a goal and wait for its result; returns (goal_handle, result_response)."""
        handle = client.send_goal(goal, feedback, 30.0)
        if not handle.accepted:
            return handle, None
        return handle, self.wait_future(handle.get_result_async(), timeout)

    def wait_for(self, predicate, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            time.sleep(0.05)
        raise TimeoutError(f"{what} not within {timeout} s")
