"""/diagnostics: the library (levels, rate, latency, codec) and what the nodes publish.

The node tests share one set of processes (gripper_driver, policy_server, sculpt_loop; later
fake_hardware) on one domain and read /diagnostics with a real subscriber; each test drives
only its own node, so their order does not matter.
"""
import math
import threading
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sculpt_msgs.action import ExecuteGrasp, Sculpt
from sculpt_msgs.srv import PredictGrasps
from std_srvs.srv import Trigger

from helpers.cell_graph import CONFIG, HEURISTIC
from helpers.ros_harness import (SMOKE_CLAY, NodeProcess, RosClient, next_domain_id, node_command,
                         ros_environment)
from sculpt_core.diagnostics import (ERROR, OK, STALE, WARN, LatencyWindow, RateMeter,
                                        Status, level_above, level_below, worst)
from sculpt_msgs_py.diagnostics_ros import (attach_diagnostics, format_value,
                                            from_diagnostic_array, to_diagnostic_array)
from sculpt_msgs_py.grasp import vector_to_grasp
from sculpt_msgs_py.point_cloud2 import arrays_to_cloud

GRASP = [0.6, 0.0, 0.13, 0.3, 0.03]
FAST = ["-p", "diagnostics_period:=0.2"]
ros = pytest.mark.ros


# --- the library ---------------------------------------------------------------------------

def test_levels_from_thresholds():
    assert [level_above(v, 1.0, 2.0) for v in (0.5, 1.0, 1.5, 2.0, 2.5)] == \
        [OK, OK, WARN, WARN, ERROR]                      # strict: the threshold itself is fine
    assert [level_below(v, 10.0, 5.0) for v in (12.0, 10.0, 7.0, 5.0, 3.0)] == \
        [OK, OK, WARN, WARN, ERROR]
    assert level_above(math.nan, 1, 2) == ERROR and level_below(math.nan, 10, 5) == ERROR
    assert level_above(1, 0, math.inf) == WARN and level_above(0, 0, math.inf) == OK
    assert worst() == OK and worst(OK, ERROR, WARN) == ERROR and worst(ERROR, STALE) == STALE


def test_rate_meter_counts_the_window_only_and_from_threads():
    meter = RateMeter(window_s=2.0)
    s = 1_000_000_000
    for i in range(20):                 # 10 Hz for 2 s: t = 0.0 .. 1.9 s
        meter.add(i * s // 10)
    assert meter.rate(int(1.95 * s)) == pytest.approx(10.0)
    assert meter.rate(int(3.65 * s)) == pytest.approx(3 / 2.0)    # only 1.7 .. 1.9 s left
    assert meter.rate(10 * s) == 0.0 and meter.total == 20
    with pytest.raises(ValueError):
        RateMeter(0)

    threaded = RateMeter(window_s=60.0)
    now = time.monotonic_ns()
    workers = [threading.Thread(target=lambda: [threaded.add(now) for _ in range(1000)])
               for _ in range(4)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    assert threaded.count(now) == 4000


def test_latency_window_median_of_the_last_n():
    window = LatencyWindow(size=3)
    assert math.isnan(window.p50()) and len(window) == 0
    for seconds in (10.0, 0.1, 0.3, 0.2):   # the 10 s falls out of the window
        window.add(seconds)
    assert window.p50() == pytest.approx(0.2) and window.percentile(100) == pytest.approx(0.3)
    assert len(window) == 3 and window.count == 4
    with pytest.raises(ValueError):
        LatencyWindow(0)


def test_codec_round_trip_and_value_formatting():
    statuses = [Status("gripper_driver: backend", OK, "connected",
                       {"connected": True, "width": 0.0312345678, "grasps": np.int64(3),
                        "pose": (0.6, 0.0, np.float32(0.425)), "p50": math.nan,
                        "last_error": None}, "sim /sim/hardware"),
                Status("policy_server: requests", WARN, "1 rejected"),
                Status("cloud_fusion: cam2", ERROR, "no cloud for 1.0 s"),
                Status("x: y", STALE, "")]
    msg = to_diagnostic_array(statuses, 1_500_000_000)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 500_000_000)
    back = from_diagnostic_array(msg)
    assert [(s.name, s.level, s.message, s.hardware_id) for s in back] == \
        [(s.name, s.level, s.message, s.hardware_id) for s in statuses]
    assert back[0].values == {"connected": "true", "width": "0.0312346", "grasps": "3",
                              "pose": "0.6, 0, 0.425", "p50": "nan", "last_error": ""}
    assert format_value(np.array([1.0, 2.5])) == "1, 2.5" and format_value(np.bool_(False)) \
        == "false"


@ros
def test_attach_publishes_and_a_failing_status_becomes_one_error(ros_domain):
    domain, _ = ros_domain
    client = RosClient(domain, "diagnostics_unit")
    try:
        log = DiagnosticsLog(client)
        healthy = [True]

        def statuses():
            if not healthy[0]:
                raise KeyError("width")
            return [Status("diagnostics_unit: part", WARN, "meh", {"n": 1})]

        attach_diagnostics(client.node, statuses, period_s=0.1)
        assert log.wait("diagnostics_unit: part", lambda s: s.level == WARN).values == {"n": "1"}
        healthy[0] = False
        failed = log.wait("diagnostics_unit: diagnostics", lambda s: s.level == ERROR)
        assert "KeyError" in failed.message and "width" in failed.message
        healthy[0] = True                       # the timer survived the exception
        since = time.monotonic()
        log.wait("diagnostics_unit: part", lambda s: True, after=since)
        with pytest.raises(ValueError):
            attach_diagnostics(client.node, statuses, period_s=0.0)
    finally:
        client.close()


# --- the nodes, in real processes ------------------------------------------------------------

class DiagnosticsLog:
    """Every status received on /diagnostics, by name, with its arrival time."""

    def __init__(self, client: RosClient):
        self.client = client
        self.received: dict[str, list[tuple[float, Status]]] = {}
        self._lock = threading.Lock()
        client.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_array, 50)

    def _on_array(self, msg):
        now = time.monotonic()
        with self._lock:
            for status in from_diagnostic_array(msg):
                self.received.setdefault(status.name, []).append((now, status))

    def wait(self, name, predicate, timeout=30.0, after=0.0) -> Status:
        """The first status named ``name`` received after ``after`` that satisfies
        ``predicate``; TimeoutError with the last one seen."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                for t, status in self.received.get(name, []):
                    if t >= after and predicate(status):
                        return status
            time.sleep(0.05)
        with self._lock:
            last = self.received.get(name, [(0, None)])[-1][1]
        raise TimeoutError(f"no {name!r} status as wanted within {timeout} s; last: {last}")


class Cell:
    def __init__(self, tmp_path):
        self.domain = next_domain_id()
        (tmp_path / "ros_log").mkdir()
        self.env = ros_environment(self.domain, tmp_path / "ros_log")
        self.tmp_path = tmp_path
        self.procs: dict[str, NodeProcess] = {}

    def start(self, name, args=()):
        self.procs[name] = NodeProcess(
            node_command(name, params=CONFIG / f"{name}.yaml",
                         ros_args=(SMOKE_CLAY if name == "fake_hardware" else []) + list(args)),
            self.env,
            self.tmp_path / f"{name}.log")
        return self.procs[name]

    def stop(self):
        for proc in self.procs.values():
            try:
                proc.stop()
            except Exception:
                proc.kill()

    def output(self) -> str:
        return "\n".join(f"----- {n} -----\n{p.output()[-3000:]}" for n, p in self.procs.items())


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    """gripper_driver (its hardware not yet up), policy_server, sculpt_loop; a client reading
    /diagnostics."""
    cell = Cell(tmp_path_factory.mktemp("diagnostics_cell"))
    cell.start("gripper_driver", FAST)
    cell.start("policy_server", HEURISTIC + FAST + [
        "-p", "warmup:=false", "-p", "latency_warn:=0.000001", "-p", "rejection_window:=30.0"])
    cell.start("sculpt_loop", FAST + ["-p", "server_wait:=3.0"])
    cell.client = RosClient(cell.domain, "diagnostics_reader")
    cell.log = DiagnosticsLog(cell.client)
    yield cell
    cell.client.close()
    cell.stop()


@pytest.fixture
def show_output_on_failure(cell, request):
    yield
    if getattr(request.node, "rep_call", None) is not None and request.node.rep_call.failed:
        print(cell.output())


@ros
def test_gripper_driver_connection_estop_and_width(cell, show_output_on_failure):
    log, client = cell.log, cell.client
    down = log.wait("gripper_driver: backend", lambda s: True, timeout=60)
    assert down.level == ERROR and "not connected" in down.message
    assert down.hardware_id == "sim /sim/hardware" and down.values["backend"] == "sim"
    cell.start("fake_hardware", ["-p", "camera_rate:=0.2"])
    up = log.wait("gripper_driver: backend", lambda s: s.level == OK, timeout=60)
    assert up.values["connected"] == "true"
    idle = log.wait("gripper_driver: gripper", lambda s: True)
    assert idle.level == OK and idle.values["state"] == "idle"
    assert idle.values["width"] == "unknown" and idle.values["last_result"] == "none"
    assert log.wait("gripper_driver: e-stop", lambda s: True).level == OK

    execute = client.action(ExecuteGrasp, "/sculpt/execute_grasp", timeout=60)
    _, res = client.run_action(execute, ExecuteGrasp.Goal(grasp=vector_to_grasp(GRASP)))
    assert res.result.success, res.result.message
    done = log.wait("gripper_driver: gripper", lambda s: s.values.get("grasps_succeeded") == "1")
    assert done.level == OK and done.values["last_result"] == "succeeded: executed"
    assert float(done.values["width"]) == pytest.approx(0.08)      # opened after the squeeze

    estop = client.service(Trigger, "/sculpt/estop")
    assert client.call(estop, Trigger.Request()).success
    stopped = log.wait("gripper_driver: e-stop", lambda s: s.level == ERROR)
    assert "e-stop is active" in stopped.message and stopped.values["estopped"] == "true"
    assert client.call(client.service(Trigger, "/sculpt/reset_estop"), Trigger.Request()).success
    released = log.wait("gripper_driver: e-stop", lambda s: s.level == OK,
                        after=time.monotonic())
    assert released.values["estopped"] == "false" and released.message == "released"


def predict_request(n=2048):
    cloud = np.random.default_rng(0).normal(0, 0.02, (n, 3)) + [0.6, 0.0, 0.12]
    return PredictGrasps.Request(state=arrays_to_cloud(cloud, "panda_link0", 1),
                                 goal=arrays_to_cloud(cloud[: max(n // 2, 1)], "panda_link0", 1))


@ros
def test_policy_server_latency_and_rejected_requests(cell, show_output_on_failure):
    log, client = cell.log, cell.client
    policies = log.wait("policy_server: policies", lambda s: True, timeout=60)
    assert policies.level == OK and policies.values["policies"] == "heuristic"
    assert policies.values["default_policy"] == "heuristic" and policies.hardware_id == "cpu"
    quiet = log.wait("policy_server: latency", lambda s: True)
    assert quiet.level == OK and quiet.values["samples"] == "0"
    fresh = log.wait("policy_server: requests", lambda s: True)
    assert fresh.level == OK and fresh.values["rejected"] == "0"

    service = client.service(PredictGrasps, "/sculpt/predict_grasps", timeout=60)
    assert client.call(service, PredictGrasps.Request()).message.startswith("ping")
    assert client.call(service, predict_request()).success
    slow = log.wait("policy_server: latency", lambda s: s.values["samples"] == "1")
    assert slow.level == WARN and float(slow.values["p50"]) > 0     # latency_warn is 1 us
    served = log.wait("policy_server: requests", lambda s: s.values["answered"] == "1")
    assert served.level == OK, served           # a ping is neither answered nor rejected

    bad = client.call(service, predict_request(n=10))
    assert not bad.success
    rejected = log.wait("policy_server: requests", lambda s: s.values["rejected"] == "1")
    assert rejected.level == WARN and rejected.values["rejected_recent"] == "1"
    assert "fewer than min_points" in rejected.values["last_rejection"]
    assert "1 rejected in the last 30 s" in rejected.message


@ros
def test_sculpt_loop_state_servers_and_last_result(cell, show_output_on_failure):
    log, client = cell.log, cell.client
    idle = log.wait("sculpt_loop: episode", lambda s: True, timeout=60)
    assert idle.level == OK and idle.values["state"] == "idle" and idle.message == "idle"
    # No cloud_fusion in this cell: the capture service is missing, the policy is there.
    servers = log.wait("sculpt_loop: servers", lambda s: s.values["policy"] == "true",
                       timeout=60)
    assert servers.level == WARN and servers.values["capture"] == "false"
    assert "capture" in servers.message

    sculpt = client.action(Sculpt, "/sculpt/sculpt", timeout=60)
    handle = sculpt.send_goal(Sculpt.Goal(goal_name="x"), None, 30.0)
    assert handle.accepted
    capturing = log.wait("sculpt_loop: episode", lambda s: s.values["state"] == "capturing")
    assert capturing.level == OK and capturing.values["goal"] == "x"
    assert capturing.values["grasp_index"] == "0"
    result = client.wait_future(handle.get_result_async(), 30).result
    assert "capture service /sculpt/capture is not available" in result.message
    aborted = log.wait("sculpt_loop: episode", lambda s: s.values["state"] == "idle"
                       and "last_result" in s.values)
    assert aborted.level == WARN and aborted.values["last_result"].startswith("aborted: capture")
    assert aborted.values["last_chamfer"] == "nan"          # no state was ever measured


@ros
@pytest.mark.xdist_group("franky")       # franky-sim's fixed ports: one robot at a time
def test_gripper_driver_reports_a_latched_franky_fault_until_reset(launch, ros_client):
    """The franky backend against franky-sim: a refused move is a robot error that the driver
    latches; both its backend and its e-stop status are ERROR with franky's message until an
    operator resets."""
    pytest.importorskip("franky", reason="needs franky-control")
    pytest.importorskip("franky_sim", reason="needs franky-sim")
    from helpers.franky_sim import FrankySim
    with FrankySim(realtime=1.5) as sim:
        launch(node_command("gripper_driver", params=CONFIG / "gripper_driver.yaml", ros_args=[
            "-p", "backend:=franky", "-p", f"robot_ip:={sim.hostname}",
            "-p", "realtime_config:=ignore", *FAST]), name="gripper_driver")
        log = DiagnosticsLog(ros_client)
        execute = ros_client.action(ExecuteGrasp, "/sculpt/execute_grasp", timeout=120)
        healthy = log.wait("gripper_driver: backend", lambda s: s.level == OK)
        assert healthy.hardware_id == f"franky {sim.hostname}"
        assert healthy.values["backend"] == "franky" and healthy.values["fault"] == ""
        sim.refuse_moves(True)
        _, res = ros_client.run_action(execute, ExecuteGrasp.Goal(grasp=vector_to_grasp(GRASP)),
                                       timeout=90)
        assert not res.result.success and "CommandException" in res.result.message
        sim.refuse_moves(False)
        latched = log.wait("gripper_driver: e-stop", lambda s: s.level == ERROR)
        assert latched.message.startswith("robot error:") and "CommandException" in \
            latched.values["last_error"]
        backend = log.wait("gripper_driver: backend", lambda s: s.level == ERROR)
        assert "CommandException" in backend.values["fault"]
        assert log.wait("gripper_driver: gripper", lambda s: s.level == WARN).values[
            "last_result"].startswith("aborted:")
        reset = ros_client.service(Trigger, "/sculpt/reset_estop")
        assert ros_client.call(reset, Trigger.Request()).success
        since = time.monotonic()
        assert log.wait("gripper_driver: e-stop", lambda s: s.level == OK, after=since)
        assert log.wait("gripper_driver: backend", lambda s: s.level == OK, after=since)
