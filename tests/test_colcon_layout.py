"""`colcon build` of the workspace lays every console script out where `ros2 run` looks."""
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PYTHON_PACKAGES = ["sculpt_msgs_py", "sculpt_perception", "sculpt_policy", "sculpt_robot",
                   "sculpt_sim", "sculpt_eval"]


def console_scripts(package: str) -> list[str]:
    setup_py = (REPO / "src" / package / "setup.py").read_text()
    return re.findall(r'"([\w-]+) = [\w.]+:\w+"', setup_py)


def test_colcon_build_lays_out_every_executable(tmp_path):
    ws = tmp_path / "ws"
    shutil.copytree(REPO / "src", ws / "src",
                    ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    shutil.copy(REPO / "colcon.meta", ws)
    venv = Path(sys.executable).parent.parent
    env = {**os.environ, "AMENT_PREFIX_PATH": str(venv), "CMAKE_PREFIX_PATH": str(venv),
           "VIRTUAL_ENV": str(venv), "PATH": f"{venv / 'bin'}:{os.environ['PATH']}"}
    run = subprocess.run([str(venv / "bin" / "colcon"), "build", "--event-handlers",
                          "console_direct-"], cwd=ws, env=env, capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    for package in PYTHON_PACKAGES:
        scripts = console_scripts(package)
        assert scripts, f"{package} declares no console scripts"
        for exe in scripts:
            path = ws / "install" / package / "lib" / package / exe
            assert path.is_file() and os.access(path, os.X_OK), f"missing {path}"
        marker = ws / "install" / package / "share" / "ament_index" / "resource_index" / \
            "packages" / package
        assert marker.is_file()
    assert (ws / "install" / "sculpt_msgs" / "share" / "sculpt_msgs" / "msg" / "Grasp.msg").is_file()
    # An installed executable runs from the colcon install space, as `ros2 run` would start it.
    exe = ws / "install" / "sculpt_msgs_py" / "lib" / "sculpt_msgs_py" / "sculpt-bench-codec"
    out = subprocess.run(["bash", "-c", f". {ws}/install/setup.bash && {exe} --runs 2"],
                         env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "decode 307200-point" in out.stdout, out.stderr[-2000:]
