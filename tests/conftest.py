import os
import sys
from pathlib import Path

# Before torch loads OpenMP: busy-waiting OpenMP threads collapse when another process shares
# the 2 cores (a test's torch next to node processes).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# The test process trains and runs tiny models beside node processes: one thread is faster.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from helpers.ros_harness import NodeProcess, RosClient, next_domain_id, ros_environment  # noqa: E402


@pytest.fixture(scope="session", autouse=True)
def clean_dds_shared_memory():
    """Fast DDS shared-memory segments that killed processes left behind (this machine keeps
    /dev/shm between runs) make new participants spin on them: free the zombies first."""
    import subprocess
    fastdds = Path(sys.executable).parent / "fastdds"
    if fastdds.exists():
        subprocess.run([str(fastdds), "shm", "clean"], capture_output=True, timeout=60)


@pytest.fixture(autouse=True)
def ordinary_scheduling():
    """libfranka (in-process franky-sim tests) makes the calling thread SCHED_FIFO 99 when it
    can (root), even with realtime_config ignore; every node process a later test starts from
    that thread inherits it, and a busy real-time node starves the 2 cores (seen: load 29,
    timeouts). Each test starts with the ordinary policy, and ends with it."""
    def reset():
        try:
            if os.sched_getscheduler(0) != os.SCHED_OTHER:
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass
    reset()
    yield
    reset()


@pytest.fixture
def ros_domain(tmp_path):
    """(domain_id, env) for this test's processes; ROS logs go under tmp_path."""
    domain = next_domain_id()
    log_dir = tmp_path / "ros_log"
    log_dir.mkdir()
    return domain, ros_environment(domain, log_dir)


@pytest.fixture
def launch(ros_domain, tmp_path, request):
    """launch(argv) -> NodeProcess on this test's domain; all are stopped with SIGINT after."""
    _, env = ros_domain
    procs: list[NodeProcess] = []

    def _launch(argv, extra_env=None, name=None):
        log = tmp_path / f"{name or Path(argv[0]).name}-{len(procs)}.log"
        proc = NodeProcess([str(a) for a in argv], {**env, **(extra_env or {})}, log)
        procs.append(proc)
        return proc

    yield _launch
    for proc in procs:          # stop every process first, whatever happens after
        try:
            proc.stop()
        except Exception:
            proc.kill()
    failed = request.node.rep_call.failed if hasattr(request.node, "rep_call") else False
    if failed:
        for proc in procs:
            print(f"----- output of {' '.join(proc.argv)} -----\n{proc.output()[-4000:]}")


@pytest.fixture
def ros_client(ros_domain):
    domain, _ = ros_domain
    client = RosClient(domain)
    yield client
    client.close()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    setattr(item, "rep_" + rep.when, rep)

