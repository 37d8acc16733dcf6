"""`colcon build` of the workspace lays every console script out where `ros2 run` looks, installs
config/, models/ and each launch file into share/ of the package it belongs to, and an install
whose sources are gone finds them there (the ament index) and nowhere else."""
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PYTHON_PACKAGES = sorted(p.name for p in (REPO / "src").iterdir() if (p / "setup.py").is_file())
LIBRARY_ONLY = {"sculpt_core"}         # modules, no executables
SHIPPED = {  # what each package installs from the repository root: share/<package>/<directory>
    "sculpt_bringup": ["config/cell.yaml", "config/policy_server.yaml", "config/goals/x.npy",
                       "config/policy/compact.yaml", "config/fastdds_large_data.xml",
                       "launch/real_cell.launch.xml"],
    "sculpt_sim": ["launch/sim_cell.launch.xml", "launch/franky_sim_cell.launch.xml"],
    "sculpt_policy": [f"models/{m}/{f}" for m in ("compact", "act_compact", "single_x")
                      for f in ("config.json", "model.safetensors")],
}
NOT_SHIPPED = {"sculpt_bringup": ["launch/sim_cell.launch.xml"],      # the simulator's, not
               "sculpt_sim": ["launch/real_cell.launch.xml", "config/cell.yaml"]}


SIM_CELL = {"fake_hardware": "sculpt_sim", "cell_frames": "sculpt_perception",
            "gripper_driver": "sculpt_robot",
            "cloud_fusion": "sculpt_perception", "policy_server": "sculpt_policy",
            "sculpt_loop": "sculpt_robot"}
FROM_INSTALL = """import json
from sculpt_core import paths
from sculpt_bringup.bringup import Bringup
cell = Bringup()
print(json.dumps({"module": paths.__file__, "config": str(paths.config_dir()),
                  "model": str(paths.model_path("models/compact")),
                  "launch": str(cell.launch_file),
                  "commands": {name: argv for name, (argv, _) in cell.commands.items()}}))"""


def console_scripts(package: str) -> list[str]:
    setup_py = (REPO / "src" / package / "setup.py").read_text()
    return re.findall(r'"([\w-]+) = [\w.]+:\w+"', setup_py)


def in_install(ws: Path, command: str, env: dict, timeout: float):
    """A shell command with the install's setup sourced, from a folder without config/."""
    return subprocess.run(["bash", "-c", f". {ws}/install/setup.bash && {command}"], cwd=ws,
                          env=env, capture_output=True, text=True, timeout=timeout)


def test_colcon_install_runs_from_share_with_the_sources_gone(tmp_path, ros_domain):
    ws = tmp_path / "ws"
    shutil.copytree(REPO / "src", ws / "src",
                    ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    for shipped in ("config", "models", "launch"):
        shutil.copytree(REPO / shipped, ws / shipped)
    shutil.copy(REPO / "colcon.meta", ws)
    venv = Path(sys.executable).parent.parent
    env = {**os.environ, "AMENT_PREFIX_PATH": str(venv), "CMAKE_PREFIX_PATH": str(venv),
           "VIRTUAL_ENV": str(venv), "PATH": f"{venv / 'bin'}:{os.environ['PATH']}"}
    # sculpt_msgs comes from the underlay: tools/setup.sh built it from the same CMakeLists
    # (rosidl_generate_interfaces, ~50 s on 2 cores) into the venv prefix, an ament prefix as
    # an install of ROS is. What this test proves is the Python packages' colcon layout.
    run = subprocess.run([str(venv / "bin" / "colcon"), "build", "--packages-ignore",
                          "sculpt_msgs", "--event-handlers", "console_direct-"], cwd=ws,
                         env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]

    install = ws / "install"
    for package in PYTHON_PACKAGES:
        scripts = console_scripts(package)
        assert scripts or package in LIBRARY_ONLY, f"{package} declares no console scripts"
        for exe in scripts:
            path = install / package / "lib" / package / exe
            assert path.is_file() and os.access(path, os.X_OK), f"missing {path}"
        marker = install / package / "share" / "ament_index" / "resource_index" / \
            "packages" / package
        assert marker.is_file()
    assert not (install / "sculpt_msgs").exists()
    for package, files in SHIPPED.items():
        for name in files:
            installed = install / package / "share" / package / name
            assert installed.read_bytes() == (REPO / name).read_bytes(), f"{installed} differs"
    for package, files in NOT_SHIPPED.items():
        for name in files:
            assert not (install / package / "share" / package / name).exists(), name

    # The repository moved away: only install/ is left, in a folder with no config/ above it.
    for source in ("src", "config", "models", "launch", "build"):
        shutil.rmtree(ws / source)
    _, ros_env = ros_domain
    venv_tools = {key: env[key] for key in ("AMENT_PREFIX_PATH", "VIRTUAL_ENV", "PATH")}
    env = {key: value for key, value in {**ros_env, **venv_tools}.items()
           if key not in ("SCULPT_CONFIG_DIR", "FASTRTPS_DEFAULT_PROFILES_FILE")}

    # Lookups from install/: share/ (the ament index), the installed modules, lib/ executables.
    out = in_install(ws, "python3 -c '" + FROM_INSTALL + "'", env, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    found = json.loads(out.stdout.splitlines()[-1])
    share = f"{install}/{{0}}/share/{{0}}".format
    assert found["module"].startswith(f"{install}/sculpt_core/lib/")
    assert found["config"] == share("sculpt_bringup") + "/config"
    assert found["model"] == share("sculpt_policy") + "/models/compact"
    assert found["launch"] == share("sculpt_sim") + "/launch/sim_cell.launch.xml"
    commands = found["commands"]
    assert list(commands) == list(SIM_CELL)
    for name, argv in commands.items():
        assert argv[0] == f"{install}/{SIM_CELL[name]}/lib/{SIM_CELL[name]}/{name}"
        assert argv[argv.index("--params-file") + 1] == \
            share("sculpt_bringup") + f"/config/{name}.yaml"

    # A node started from install/ reads cell.yaml and the compact checkpoint from share/.
    log = tmp_path / "policy_server.log"
    with open(log, "w") as sink:
        proc = subprocess.Popen(
            ["bash", "-c", f". {ws}/install/setup.bash && exec "
             + " ".join(commands["policy_server"] + ["-p", "warmup:=false"])],
            cwd=ws, env=env, stdout=sink, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            deadline = time.monotonic() + 90
            while "serving" not in log.read_text() and proc.poll() is None \
                    and time.monotonic() < deadline:
                time.sleep(0.3)
        finally:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    text = log.read_text()
    assert "serving ['compact', 'heuristic', 'heuristic_linear']" in text, text[-3000:]


# ---- the lookups themselves, against a hand-made install prefix (fast) ------------------------

def fake_install(prefix: Path, package: str, files: list[str]) -> Path:
    """What colcon installs for a package: its ament index marker and share/ files."""
    (prefix / "share" / "ament_index" / "resource_index" / "packages").mkdir(parents=True,
                                                                          exist_ok=True)
    (prefix / "share" / "ament_index" / "resource_index" / "packages" / package).touch()
    for name in files:
        (prefix / "share" / package / name).parent.mkdir(parents=True, exist_ok=True)
        (prefix / "share" / package / name).write_text(name)
    return prefix / "share" / package


def test_lookups_prefer_the_source_tree_then_the_ament_index(tmp_path, monkeypatch):
    from sculpt_core import paths
    monkeypatch.delenv("SCULPT_CONFIG_DIR", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    monkeypatch.chdir(tmp_path)
    # the venv: nothing in the index, every package of ours has the repository as its share
    assert paths.config_dir() == REPO / "config"
    assert paths.model_path("models/compact") == REPO / "models" / "compact"
    assert paths.launch_path("real_cell") == REPO / "launch" / "real_cell.launch.xml"
    with pytest.raises(paths.PackageNotFound, match="'realsense2_camera' not found"):
        paths.package_share("realsense2_camera")

    prefix = tmp_path / "install"
    config = fake_install(prefix, "sculpt_bringup", ["config/cell.yaml",
                                                     "launch/real_cell.launch.xml"])
    launch = fake_install(prefix, "sculpt_sim", ["launch/sim_cell.launch.xml"])
    models = fake_install(prefix, "sculpt_policy", ["models/compact/config.json"])
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{prefix}:{Path(sys.executable).parent.parent}")
    # running from the source tree, a sourced (maybe older) install is never read instead
    assert paths.config_dir() == REPO / "config"
    assert paths.model_path("models/compact") == REPO / "models" / "compact"
    # installed code (no source tree above it) reads share/ through the ament index
    monkeypatch.setattr(paths, "repository_root", lambda: None)
    assert paths.config_dir() == config / "config"
    assert paths.config_path("cell.yaml") == config / "config" / "cell.yaml"
    assert paths.model_path("models/compact") == models / "models" / "compact"
    # launch files: sculpt_bringup's, then sculpt_sim's
    assert paths.launch_path("real_cell") == config / "launch" / "real_cell.launch.xml"
    assert paths.launch_path("sim_cell.launch.xml") == launch / "launch" / "sim_cell.launch.xml"
    with pytest.raises(paths.PackageNotFound, match="no launch file franky_sim_cell"):
        paths.launch_path("franky_sim_cell")             # not in this fake install
    monkeypatch.undo()
    monkeypatch.chdir(tmp_path)

    (tmp_path / "models" / "compact").mkdir(parents=True)      # the cwd first, as given
    assert paths.model_path("models/compact") == Path("models/compact")
    monkeypatch.setenv("SCULPT_CONFIG_DIR", str(tmp_path / "lab"))
    assert paths.config_path("cell.yaml") == tmp_path / "lab" / "cell.yaml"
