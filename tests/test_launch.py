"""The launch files and the launch XML reader behind `bringup` (sculpt_bringup.launch_xml): what
it starts from each shipped file, the ros2 launch semantics it keeps, the errors it names."""
import os
import re
import time
from pathlib import Path

import pytest
import yaml

from sculpt_core.paths import PackageNotFound
from sculpt_bringup.bringup import Bringup, main as bringup_main, parse_launch_arguments
from sculpt_bringup.launch_xml import LaunchFileError, read_launch

REPO = Path(__file__).resolve().parents[1]
LAUNCH = REPO / "launch"
SERIALS = {f"cam{n}_serial": f"83161207352{n}" for n in range(1, 5)}
ENV = {"HOME": "/home/lab"}                     # what $(env) sees: nothing of ours set


@pytest.fixture(autouse=True)
def venv_layout(monkeypatch):
    """Package shares are the repository, as in the venv, whatever install is sourced."""
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)


def plan_of(name, arguments=None, environment=ENV):
    return read_launch(LAUNCH / f"{name}.launch.xml", arguments, environment)


def by_name(plan):
    return {node.name: node for node in plan.nodes}


def console_scripts(package):
    return re.findall(r'"([\w-]+) = [\w.]+:\w+"', (REPO / "src" / package / "setup.py").read_text())


def _flat_names(params: dict, prefix: str = ""):
    """Parameter names as ROS flattens nested YAML mappings: diagnostics: {rate_warn_hz: ..}
    is the parameter diagnostics.rate_warn_hz."""
    for key, value in params.items():
        if isinstance(value, dict):
            yield from _flat_names(value, f"{prefix}{key}.")
        else:
            yield prefix + key


@pytest.mark.parametrize("name", ["sim_cell", "franky_sim_cell", "real_cell"])
def test_every_node_of_the_shipped_files_exists_and_names_parameters_it_has(name):
    plan = plan_of(name, SERIALS if name == "real_cell" else None)
    assert plan.nodes
    for node in plan.nodes:
        assert node.executable in console_scripts(node.package), node.source
        files = [p for p in node.parameters if isinstance(p, str)]
        known = set()
        for file in files:
            doc = yaml.safe_load(Path(file).read_text())
            assert list(doc) == [node.name], f"{file} is not keyed by {node.name}"
            known |= set(_flat_names(doc[node.name]["ros__parameters"]))
        if not files:     # no parameters file: the node's own declarations
            source = "".join(p.read_text() for p in (REPO / "src" / node.package).rglob("*.py"))
            known = set(re.findall(r'declare_parameter\("(\w+)"', source))
        for parameter in node.parameters:
            if not isinstance(parameter, str):
                assert parameter[0] in known, f"{node.source}: {node.name} has no {parameter[0]}"
        assert node.environment["FASTRTPS_DEFAULT_PROFILES_FILE"] == \
            str(REPO / "config" / "fastdds_large_data.xml")
        assert node.environment["SCULPT_CONFIG_DIR"] == str(REPO / "config")
        assert node.environment["OMP_NUM_THREADS"] == "1"


def test_the_simulated_cell_is_the_six_nodes_with_their_parameters_files():
    plan = plan_of("sim_cell")
    # the hardware, then its driver (stopped last but the hardware), the loop last (stopped
    # first); all respawn
    assert [(n.package, n.executable) for n in plan.nodes] == [
        ("sculpt_sim", "fake_hardware"), ("sculpt_perception", "cell_frames"),
        ("sculpt_robot", "gripper_driver"),
        ("sculpt_perception", "cloud_fusion"), ("sculpt_policy", "policy_server"),
        ("sculpt_robot", "sculpt_loop")]
    assert all(n.respawn and n.respawn_delay == 1.0 and not n.shutdown_on_exit
               for n in plan.nodes)
    assert plan.variables["sigterm_timeout"] == "20"
    fusion = by_name(plan)["cloud_fusion"]
    assert fusion.ros_arguments() == ["--ros-args", "-r", "__node:=cloud_fusion",
                                      "--params-file", str(REPO / "config/cloud_fusion.yaml")]
    assert not plan.skipped


def test_the_rehearsal_drives_franky_sim_through_the_franky_backend():
    nodes = by_name(plan_of("franky_sim_cell", {"slowdown": "2.0"}))
    assert list(nodes) == ["franky_sim", "fake_hardware", "cell_frames", "gripper_driver",
                           "cloud_fusion", "policy_server", "sculpt_loop"]
    # the simulated robot is the cell: its exit stops it; everything else respawns
    assert nodes["franky_sim"].shutdown_on_exit and not nodes["franky_sim"].respawn
    assert all(n.respawn for name, n in nodes.items() if name != "franky_sim")
    assert nodes["franky_sim"].parameters[1:] == (("hostname", "127.0.0.1"),
                                                  ("slowdown", "2.0"))
    assert nodes["fake_hardware"].parameters[1:] == (("mode", "follow"),)
    assert nodes["gripper_driver"].parameters[1:] == (
        ("backend", "franky"), ("robot_ip", "127.0.0.1"), ("realtime_config", "ignore"),
        ("connect_timeout", "120.0"))


def test_the_real_cell_starts_four_realsense_cameras_and_the_franky_driver():
    plan = plan_of("real_cell", {**SERIALS, "robot_ip": "192.168.1.7"})
    assert [n.name for n in plan.nodes] == ["gripper_driver", "cell_frames", "cloud_fusion",
                                            "policy_server", "sculpt_loop"]
    # a dead driver stops the robot cell (a new one would home the gripper, maybe on clay)
    assert [n.name for n in plan.nodes if n.shutdown_on_exit] == ["gripper_driver"]
    assert [n.name for n in plan.nodes if n.respawn] == ["cell_frames", "cloud_fusion",
                                                        "policy_server", "sculpt_loop"]
    assert ("arm_id", "fr3") in by_name(plan)["cell_frames"].parameters
    assert by_name(plan)["gripper_driver"].parameters[1:] == (
        ("backend", "franky"), ("robot_ip", "192.168.1.7"), ("realtime_config", "enforce"))
    # realsense2_camera is not installed here: each include is reported with its command
    assert [s.reason for s in plan.skipped] == ["package realsense2_camera is not installed"] * 4
    assert plan.skipped[1].command() == (
        "ros2 launch realsense2_camera rs_launch.py camera_namespace:=cam2 camera_name:=cam2 "
        "serial_no:=_831612073522 pointcloud.enable:=true "
        "pointcloud.ordered_pc:=true depth_module.depth_profile:=640x480x30 "
        "align_depth.enable:=false")
    # where realsense-ros is installed, its rs_launch.py is found and still skipped (Python)
    share = {"realsense2_camera": Path("/opt/ros/jazzy/share/realsense2_camera")}
    found = read_launch(LAUNCH / "real_cell.launch.xml", SERIALS, ENV,
                        lambda package: share.get(package) or _repo_share(package))
    assert found.skipped[0].file == "/opt/ros/jazzy/share/realsense2_camera/launch/rs_launch.py"
    assert found.skipped[0].reason == "bringup runs launch XML only"
    assert found.skipped[0].command().startswith("ros2 launch realsense2_camera rs_launch.py ")


def _repo_share(package):
    if (REPO / "src" / package).is_dir():
        return REPO
    raise PackageNotFound(package)


def test_the_real_cell_needs_the_serials_unless_the_cameras_run_elsewhere():
    with pytest.raises(LaunchFileError, match=r"real_cell.launch.xml:\d+: launch argument "
                                              r"'cam1_serial' is required"):
        plan_of("real_cell")
    plan = plan_of("real_cell", {"cameras": "false"})
    assert not plan.skipped and len(plan.nodes) == 5


def test_config_comes_from_sculpt_config_dir_when_it_is_set(tmp_path):
    plan = plan_of("sim_cell", environment={"SCULPT_CONFIG_DIR": str(tmp_path)})
    assert plan.nodes[0].parameters == (f"{tmp_path}/fake_hardware.yaml",)
    assert plan.nodes[0].environment["SCULPT_CONFIG_DIR"] == str(tmp_path)
    assert plan_of("sim_cell", {"config": "/lab/cfg"}).nodes[0].parameters == \
        ("/lab/cfg/fake_hardware.yaml",)


def test_an_unknown_command_line_argument_is_refused_naming_the_declared_ones():
    with pytest.raises(LaunchFileError, match="unknown launch argument.*robot_ipp.*declared: "
                                              ".*robot_ip"):
        plan_of("real_cell", {**SERIALS, "robot_ipp": "1.2.3.4"})


# ---- the reader, on small files ---------------------------------------------------------------

def write(tmp_path, name, body):
    path = tmp_path / name
    path.write_text(f"<launch>\n{body}\n</launch>\n")
    return path


def read(path, arguments=None, environment=None):
    return read_launch(path, arguments, environment or {}, _repo_share)


def test_substitutions_nest_quote_and_env_defaults_are_lazy(tmp_path):
    path = write(tmp_path, "a.launch.xml", """
  <arg name="who" default="world"/>
  <let name="greeting" value="hello $(var who)"/>
  <set_env name="GREETING" value="$(var greeting)"/>
  <node pkg="p" exec="e" name="n" args="--a '$(var greeting)' --b $(env HOME)">
    <param name="share" value="$(env NOT_SET $(find-pkg-share sculpt_robot)/x)"/>
    <param name="home" value="$(env HOME $(find-pkg-share not_a_package))"/>
    <param name="quoted" value="$(env NOT_SET 'a b')"/>
  </node>""")
    [node] = read(path, {"who": "clay"}, {"HOME": "/h"}).nodes
    assert node.arguments == ("--a", "hello clay", "--b", "/h")
    assert node.parameters == (("share", f"{REPO}/x"), ("home", "/h"), ("quoted", "a b"))
    assert node.environment == {"GREETING": "hello clay"}


def test_set_env_reaches_the_nodes_after_it_and_env_reads_it(tmp_path):
    path = write(tmp_path, "a.launch.xml", """
  <node pkg="p" exec="first"/>
  <set_env name="X" value="1"/>
  <node pkg="p" exec="second" args="$(env X)"/>""")
    first, second = read(path, environment={"X": "0"}).nodes
    assert first.environment == {} and second.environment == {"X": "1"}
    assert second.arguments == ("1",) and first.name is None
    assert first.ros_arguments() == ["--ros-args"]


def test_groups_scope_what_is_set_in_them_and_conditions_pick_actions(tmp_path):
    path = write(tmp_path, "a.launch.xml", """
  <arg name="extra" default="false"/>
  <let name="v" value="outer"/>
  <group>
    <let name="v" value="inner"/>
    <set_env name="E" value="1"/>
    <node pkg="p" exec="in_group" args="$(var v)"/>
  </group>
  <group scoped="false"><let name="leaked" value="yes"/></group>
  <node pkg="p" exec="after" args="$(var v) $(var leaked)"/>
  <node pkg="p" exec="optional" if="$(var extra)"/>
  <node pkg="p" exec="unless_extra" unless="$(var extra)"/>""")
    nodes = read(path).nodes
    assert [(n.executable, n.arguments, dict(n.environment)) for n in nodes] == [
        ("in_group", ("inner",), {"E": "1"}), ("after", ("outer", "yes"), {}),
        ("unless_extra", (), {})]
    assert [n.executable for n in read(path, {"extra": "true"}).nodes][-1] == "optional"
    with pytest.raises(LaunchFileError, match=r"a.launch.xml:12: if='maybe'"):
        read(path, {"extra": "maybe"})


def test_included_launch_xml_runs_with_its_arguments_like_ros2_launch(tmp_path):
    write(tmp_path, "child.launch.xml", """
  <arg name="n" description="the node's exec"/>
  <arg name="tag" default="child-default"/>
  <node pkg="p" exec="$(var n)" args="$(var tag)"/>""")
    parent = write(tmp_path, "parent.launch.xml", f"""
  <include file="{tmp_path}/child.launch.xml"><arg name="n" value="one"/></include>
  <node pkg="p" exec="after" args="$(var n)"/>
  <include file="{tmp_path}/missing.launch.xml" if="false"/>
  <include file="$(find-pkg-share not_installed)/launch/x.launch.py">
    <arg name="a" value="1"/>
  </include>
  <include file="{tmp_path}/other.py"/>""")
    plan = read(parent, {"tag": "cli"})
    # the command line reaches the included file; include arguments stay set after it
    assert [(n.executable, n.arguments) for n in plan.nodes] == [("one", ("cli",)),
                                                                 ("after", ("one",))]
    assert [(s.package, s.reason, s.source) for s in plan.skipped] == [
        ("not_installed", "package not_installed is not installed", f"{parent}:6"),
        (None, "bringup runs launch XML only", f"{parent}:9")]
    assert plan.skipped[0].command() == "ros2 launch not_installed x.launch.py a:=1"
    assert plan.skipped[1].command() == f"ros2 launch {tmp_path}/other.py"
    assert plan.declared == {"n", "tag"}
    with pytest.raises(LaunchFileError, match=r"child.launch.xml:3: launch argument 'n' is "
                                              r"required \(the node's exec\)"):
        read(write(tmp_path, "p2.launch.xml", f'<include file="{tmp_path}/child.launch.xml"/>'))


@pytest.mark.parametrize("body, message", [
    ('<node pkg="p" exec="e"/>\n  <remap from="a" to="b"/>',
     r":3: bringup does not know <remap>"),
    ('<node pkg="p" exec="e" namespace="ns"/>', r":2: <node> does not take namespace"),
    ('<node pkg="p" exec="e">\n    <param name="x"/>\n  </node>',
     r":3: <param> needs from=FILE, or a name and a value"),
    ('<node pkg="p" exec="e">\n    <remap from="a" to="b"/>\n  </node>',
     r":3: bringup does not know <remap> inside <node>"),
    ('<node exec="e"/>', r":2: <node> needs a pkg attribute"),
    ('<group if="false">\n    <node pkg="p" exec="e" nmae="typo"/>\n  </group>',
     r":3: <node> does not take nmae"),          # checked although the group is off
    ('<let name="a" value="$(var nothing)"/>', r":2: value=.*'nothing' is not set"),
    ('<let name="a" value="$(dirname)"/>', r":2: .*does not know the substitution \$\(dirname\)"),
    ('<let name="a" value="$(var x"/>', r":2: .*unterminated"),
    ('<node pkg="p" exec="$(find-pkg-share nope)"/>', r":2: package 'nope' not found"),
    ('<include file="/nowhere/a.launch.xml"/>', r":2: no launch file /nowhere/a.launch.xml"),
    ('<node pkg="p" exec="e">', r":3: mismatched tag"),
    ('<node pkg="p" exec="e" respawn="yes"/>', r":2: respawn='yes': true, false, 1 or 0"),
    ('<node pkg="p" exec="e" respawn="true" respawn_delay="-1"/>',
     r":2: respawn_delay='-1': a number of seconds >= 0"),
    ('<node pkg="p" exec="e" on_exit="restart"/>', r":2: on_exit='restart': bringup reads"),
])
def test_what_bringup_cannot_read_is_an_error_naming_file_and_line(tmp_path, body, message):
    path = write(tmp_path, "bad.launch.xml", body)
    with pytest.raises(LaunchFileError, match=re.escape(str(path)) + message):
        read(path)


def test_bringup_appends_overrides_and_refuses_unknown_nodes(tmp_path):
    cell = Bringup("sim_cell", {"policy_server": ["-p", "warmup:=false"]}, env=ENV)
    argv, env = cell.commands["policy_server"]
    assert Path(argv[0]).name == "policy_server"
    assert argv[1:] == ["--ros-args", "-r", "__node:=policy_server", "--params-file",
                        str(REPO / "config/policy_server.yaml"), "-p", "warmup:=false"]
    assert env["HOME"] == "/home/lab" and env["OMP_WAIT_POLICY"] == "PASSIVE"
    with pytest.raises(ValueError, match="overrides for policyserver: sim_cell.launch.xml "
                                         "starts fake_hardware, cell_frames, gripper_driver"):
        Bringup("sim_cell", {"policyserver": []}, env=ENV)
    assert parse_launch_arguments(["a:=1", "b:=x:=y"]) == {"a": "1", "b": "x:=y"}
    with pytest.raises(ValueError, match="'robot_ip' is not NAME:=VALUE"):
        parse_launch_arguments(["robot_ip"])


def test_the_bringup_command_exits_with_the_reason(capsys):
    with pytest.raises(SystemExit) as exit_:
        bringup_main(["--launch", "real_cell", "cam1_serial:=1"])
    assert exit_.value.code == 2
    assert re.search(r"bringup: .*real_cell.launch.xml:\d+: launch argument 'cam2_serial' is "
                     r"required", capsys.readouterr().err)


# A node for the supervision tests: logs its start and its stop (SIGINT: 0.3 s to exit, as a
# node's graceful stop takes time), or exits by itself with EXIT_CODE after LIFE s; STUBBORN
# ignores SIGINT and SIGTERM.
FAKE_NODE = """#!{python}
import os, signal, sys, time
name = os.environ["FAKE_NAME"]
log = open(os.environ["FAKE_LOG"], "a", buffering=1)
log.write(f"start {{name}}\\n")
def stop(*_):
    time.sleep(0.3)
    log.write(f"stop {{name}}\\n")
    sys.exit(0)
signal.signal(signal.SIGINT, signal.SIG_IGN if os.environ.get("STUBBORN") else stop)
signal.signal(signal.SIGTERM, signal.SIG_IGN if os.environ.get("STUBBORN") else stop)
life = float(os.environ.get("LIFE", "1e9"))
time.sleep(life)
sys.exit(int(os.environ.get("EXIT_CODE", "0")))
"""


def fake_launch(tmp_path, monkeypatch, nodes: str):
    """A launch file of fake nodes (``<node pkg="fake" exec="fake_node" .../>`` with set_env
    FAKE_NAME ... before each), the executable on PATH; (path, log path)."""
    import stat
    import sys
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    exe = bin_dir / "fake_node"
    exe.write_text(FAKE_NODE.format(python=sys.executable))
    exe.chmod(exe.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("PATH", f"{bin_dir}:{os.environ['PATH']}")
    log = tmp_path / "nodes.log"
    return write(tmp_path, "fake.launch.xml", f'<set_env name="FAKE_LOG" value="{log}"/>\n'
                 + nodes), log


def fake_node(name: str, attrs: str = "", **env) -> str:
    sets = "".join(f'<set_env name="{k}" value="{v}"/>' for k, v in
                   {"FAKE_NAME": name, "LIFE": "1e9", "EXIT_CODE": "0", "STUBBORN": "",
                    **env}.items())
    return f'{sets}<node pkg="fake" exec="fake_node" name="{name}" {attrs}/>\n'


def wait_until(predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "not within the timeout"
        time.sleep(0.05)


def test_bringup_respawns_keeps_the_rest_and_stops_in_reverse_order(tmp_path, monkeypatch):
    path, log = fake_launch(tmp_path, monkeypatch, fake_node("hardware") + fake_node(
        "crasher", 'respawn="true" respawn_delay="0.2"', LIFE="0.3", EXIT_CODE="3") +
        fake_node("one_shot", LIFE="0.2") + fake_node("loop"))
    cell = Bringup(str(path), echo=False)
    cell.start()
    wait_until(lambda: cell.processes["crasher"].starts >= 3)
    assert ("crasher", 3) in cell.exits and ("one_shot", 0) in cell.exits
    assert not cell.finished.is_set() and cell.processes["one_shot"].starts == 1
    codes = cell.stop()
    stops = [line.split()[1] for line in log.read_text().splitlines()
             if line.startswith("stop")]
    # one by one, the file's order reversed (the crasher too when it was up at the time)
    assert stops in (["loop", "hardware"], ["loop", "crasher", "hardware"])
    assert codes["loop"] == codes["hardware"] == 0
    starts = cell.processes["crasher"].starts
    time.sleep(0.5)
    assert cell.processes["crasher"].starts == starts      # no respawn once stopping


def test_bringup_ends_when_a_shutdown_node_exits_and_escalates_to_sigkill(tmp_path,
                                                                         monkeypatch):
    path, log = fake_launch(
        tmp_path, monkeypatch, '<arg name="sigterm_timeout" default="0.3"/>'
        '<arg name="sigkill_timeout" default="0.3"/>' + fake_node("stubborn", STUBBORN="1")
        + fake_node("robot", 'on_exit="shutdown"', LIFE="0.5", EXIT_CODE="2"))
    cell = Bringup(str(path), echo=False)
    cell.start()
    assert cell.finished.wait(10)
    assert cell.shutdown_reason == "robot exited (code 2; on_exit=shutdown)"
    t0 = time.monotonic()
    codes = cell.stop()
    assert codes == {"stubborn": -9, "robot": 2}   # SIGINT, SIGTERM ignored: SIGKILL
    assert 0.5 < time.monotonic() - t0 < 5
