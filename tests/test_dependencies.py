"""Each package.xml declares what its package needs at run time, by rosdep key or ROS package
name, so that `rosdep install --from-paths src` on a clean ROS machine gives nodes that start:
every import of every module (ast, function-level imports included), and every package the
launch files a package installs name. Nothing is declared that nothing uses. And the
deployment split holds: what runs on the robot PC (driver, loop, fusion) pulls in none of
torch, open3d, taichi, franky-sim, MuJoCo or matplotlib, and its nodes start without them."""
import ast
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
PYTHON_PACKAGES = sorted(p.name for p in (REPO / "src").iterdir()
                         if (p / "setup.py").is_file() and (p / p.name).is_dir())
PROJECT_PACKAGES = sorted(p.name for p in (REPO / "src").iterdir()
                          if (p / "package.xml").is_file())

# What an import name needs on a ROS machine: a rosdep key, or a ROS package by its name.
IMPORT_TO_DEPENDENCY = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "sklearn": "python3-sklearn",
    "psutil": "python3-psutil",
    "tqdm": "python3-tqdm",
    "torch": "python3-torch",
    "open3d": "python3-open3d-pip",         # no python3-open3d for noble
    "rosbags": "python3-rosbags-pip",
    "fpsample": "python3-fpsample-pip",      # these, to franky_sim: rosdep/sculpt.yaml
    "mcap": "python3-mcap-pip",
    "mcap_ros2": "python3-mcap-ros2-support-pip",
    "safetensors": "python3-safetensors-pip",
    "taichi": "python3-taichi-pip",
    "franky": "python3-franky-control-pip",
    "franky_sim": "python3-franky-sim-pip",
    "viser": "python3-viser-pip",
    "selenium": "python3-selenium-pip",
    "ray": "python3-ray-pip",
    **{name: name for name in (
        "rclpy", "ament_index_python", "builtin_interfaces", "rcl_interfaces", "sensor_msgs",
        "std_srvs", "geometry_msgs", "diagnostic_msgs", "visualization_msgs", "tf2_msgs",
        "std_msgs", "unique_identifier_msgs", "action_msgs")},
    **{name: name for name in PROJECT_PACKAGES},
}
# Keys of ros/rosdistro rosdep/python.yaml (read there, master of 2026-08: ubuntu noble and
# debian resolve each) and ROS packages of its jazzy/distribution.yaml.
ROSDISTRO_KEYS = {"python3-numpy", "python3-scipy", "python3-yaml", "python3-matplotlib",
                  "python3-sklearn", "python3-psutil", "python3-tqdm", "python3-torch",
                  "python3-open3d-pip", "python3-rosbags-pip", "python3-pytest"}
ROS_PACKAGES = {"rclpy", "ament_index_python", "builtin_interfaces", "rcl_interfaces",
                "sensor_msgs", "std_srvs", "geometry_msgs", "diagnostic_msgs",
                "visualization_msgs", "tf2_msgs", "std_msgs", "unique_identifier_msgs",
                "realsense2_camera", "rviz2",
                "ros2launch",
                # sculpt_msgs' build and runtime
                "ament_cmake", "rosidl_default_generators", "rosidl_default_runtime",
                "action_msgs"}
LAUNCH_RUNNERS = {"ros2launch"}        # what `ros2 launch` of a package's launch files needs
# Installed files a package reads from another's share/ without importing it. (The core finds
# config/ in sculpt_bringup's share and the bringup command the launch files of sculpt_sim,
# but both are lookups of whatever is installed, with a clear error otherwise: whoever runs a
# node or a launch file has installed the package that ships it.)
DATA_DEPENDENCIES = {"sculpt_eval": {"sculpt_sim": "sim_graph.py starts sim_cell.launch.xml"}}
# What runs on the robot PC, and what it must never pull in (rosdep keys).
ROBOT_PC = ("sculpt_robot", "sculpt_perception")
NOT_ON_THE_ROBOT = {"python3-torch", "python3-open3d-pip", "python3-taichi-pip",
                    "python3-franky-sim-pip", "python3-mujoco-pip", "python3-matplotlib",
                    "sculpt_sim", "sculpt_policy", "sculpt_eval"}
SIMULATOR = {"sculpt_sim", "python3-taichi-pip", "python3-franky-sim-pip", "python3-mujoco-pip"}
OUR_ROSDEP = yaml.safe_load((REPO / "rosdep" / "sculpt.yaml").read_text())


def imports_of(package: str) -> dict[str, str]:
    """Top-level names the package's modules import (absolute imports) -> first file:line."""
    found: dict[str, str] = {}
    for path in sorted((REPO / "src" / package / package).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top not in sys.stdlib_module_names:
                    found.setdefault(top, f"{path.relative_to(REPO)}:{node.lineno}")
    return found


def launch_files(package: str) -> list[Path]:
    """The launch files a package installs: ``repository_files(..., "launch", (names))`` in
    its setup.py."""
    setup = (REPO / "src" / package / "setup.py").read_text()
    match = re.search(r'"launch", \(([^)]*)\)', setup)
    names = re.findall(r'"([^"]+)"', match.group(1)) if match else []
    return [REPO / "launch" / name for name in names]


def launch_references(package: str) -> dict[str, str]:
    """Packages that the launch files a package installs name (pkg=, find-pkg-share)."""
    found: dict[str, str] = {}
    for path in launch_files(package):
        text = path.read_text()
        for match in re.finditer(r'\bpkg="([^"]+)"|\$\(find-pkg-share ([\w-]+)\)', text):
            line = text.count("\n", 0, match.start()) + 1
            found.setdefault(match.group(1) or match.group(2),
                             f"{path.relative_to(REPO)}:{line}")
    return found


def run_dependencies(package: str) -> set[str]:
    root = ET.parse(REPO / "src" / package / "package.xml").getroot()
    return {e.text.strip() for tag in ("depend", "exec_depend") for e in root.iter(tag)}


def closure(package: str) -> dict[str, list[str]]:
    """Every key a package needs installed, itself through its project dependencies: key ->
    the chain of packages that pulls it in."""
    chains: dict[str, list[str]] = {}
    todo = [(package, [package])]
    while todo:
        name, chain = todo.pop()
        for key in sorted(run_dependencies(name)):
            if key in chains:
                continue
            chains[key] = chain
            if key in PROJECT_PACKAGES and key != "sculpt_msgs":
                todo.append((key, chain + [key]))
    return chains


@pytest.mark.parametrize("package", ROBOT_PC)
def test_the_robot_pc_packages_pull_in_no_torch_open3d_or_simulator(package):
    pulled = {key: " -> ".join(chain) for key, chain in closure(package).items()
              if key in NOT_ON_THE_ROBOT}
    assert not pulled, f"{package} pulls in: {pulled}"


def test_the_real_cell_launch_file_depends_on_no_simulator():
    owners = [p for p in PYTHON_PACKAGES
              if any(f.name == "real_cell.launch.xml" for f in launch_files(p))]
    assert owners == ["sculpt_bringup"]
    pulled = {key: " -> ".join(chain) for key, chain in closure("sculpt_bringup").items()
              if key in SIMULATOR}
    assert not pulled, f"sculpt_bringup pulls in: {pulled}"
    for launch in ("sim_cell.launch.xml", "franky_sim_cell.launch.xml"):
        assert launch in [f.name for f in launch_files("sculpt_sim")]


# Imports that a robot PC does not have: any of them fails as a missing module would.
WITHOUT_HEAVY_PACKAGES = """
import importlib.abc, sys
class Missing(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {"torch", "open3d", "taichi", "franky_sim", "mujoco",
                                  "matplotlib", "sculpt_policy", "sculpt_sim"}:
            raise ModuleNotFoundError(f"No module named {name!r} (not on the robot PC)")
sys.meta_path.insert(0, Missing())
"""


def test_robot_nodes_start_without_torch_or_the_simulator(tmp_path):
    """The driver, the loop, teaching and fusion import, and the driver and the loop are built
    as nodes (sim backend, default parameters), with every heavy package unimportable."""
    code = WITHOUT_HEAVY_PACKAGES + """
import rclpy
import sculpt_perception.cloud_fusion_node, sculpt_robot.teach_node
from sculpt_robot.gripper_driver_node import GripperDriver
from sculpt_robot.sculpt_loop_node import SculptLoopNode
rclpy.init()
for make in (GripperDriver, SculptLoopNode):
    make().destroy_node()
rclpy.shutdown()
print("started")
"""
    from helpers.ros_harness import next_domain_id, ros_environment
    env = ros_environment(next_domain_id(), tmp_path)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, env=env)
    assert out.returncode == 0 and "started" in out.stdout, out.stderr[-3000:]


def test_the_project_packages_are_found():
    assert {"sculpt_core", "sculpt_msgs_py", "sculpt_perception", "sculpt_policy",
            "sculpt_robot", "sculpt_sim", "sculpt_bringup"} <= set(PROJECT_PACKAGES)
    assert "sculpt_msgs" in PROJECT_PACKAGES and "sculpt_msgs" not in PYTHON_PACKAGES


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_every_import_and_launched_package_is_declared_and_nothing_else(package):
    needed: dict[str, str] = {}
    for name, where in imports_of(package).items():
        if name == package:
            continue
        assert name in IMPORT_TO_DEPENDENCY, \
            f"{where}: import {name}: add its rosdep key to IMPORT_TO_DEPENDENCY"
        needed.setdefault(IMPORT_TO_DEPENDENCY[name], where)
    for name, where in launch_references(package).items():
        if name != package:
            needed.setdefault(name, where)
    needed.update(DATA_DEPENDENCIES.get(package, {}))
    declared = run_dependencies(package)
    missing = {key: where for key, where in needed.items() if key not in declared}
    assert not missing, f"src/{package}/package.xml lacks <exec_depend> for: " + ", ".join(
        f"{key} ({where})" for key, where in sorted(missing.items()))
    unused = declared - set(needed) - (LAUNCH_RUNNERS if launch_files(package) else set())
    assert not unused, f"src/{package}/package.xml declares what nothing uses: {sorted(unused)}"


def test_every_declared_key_resolves_with_rosdistro_or_our_rosdep_file():
    for package in PROJECT_PACKAGES:
        root = ET.parse(REPO / "src" / package / "package.xml").getroot()
        for element in root:
            if not element.tag.endswith("depend"):
                continue
            key = element.text.strip()
            assert key in ROSDISTRO_KEYS | ROS_PACKAGES | set(OUR_ROSDEP) | \
                set(PROJECT_PACKAGES), (f"src/{package}/package.xml: {key} is neither a "
                                        "rosdistro key nor in rosdep/sculpt.yaml")


def test_our_rosdep_keys_install_the_pip_packages_the_venv_has():
    requirements = {line.split("#")[0].strip().lower() for line in
                    (REPO / "requirements" / "requirements.txt").read_text().splitlines()}
    for key, rule in OUR_ROSDEP.items():
        assert key.endswith("-pip") and key not in ROSDISTRO_KEYS, key
        for os_name in ("ubuntu", "debian"):
            for pip_name in rule[os_name]["pip"]["packages"]:
                assert pip_name.lower() in requirements, \
                    f"rosdep/sculpt.yaml {key}: {pip_name} is not in requirements.txt"
