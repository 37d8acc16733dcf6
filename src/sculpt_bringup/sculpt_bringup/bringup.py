"""bringup: start the cell from a launch file, as `ros2 launch` would (launch_xml.py reads the
file), each node its own process, logs prefixed by node, clean shutdown on Ctrl-C (SIGINT to
every node, SIGKILL after a grace period). Includes it cannot run (realsense-ros' rs_launch.py)
are printed with the ros2 launch command that starts them.

    bringup [--launch sim_cell] [-p NODE:NAME:=VALUE ...] [ARG:=VALUE ...]
    bringup --launch real_cell cam1_serial:=... cam2_serial:=... cam3_serial:=... cam4_serial:=...
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from sculpt_core.paths import ament_prefix, launch_path, repository_root

from .launch_xml import read_launch


def find_executable(package: str, executable: str) -> str:
    """Running from the source tree (the venv): the console script next to this Python, so a
    sourced older install/ is never started instead. Else where ros2 run finds it
    (lib/<package>/ of the install that has the package in the ament index), else on PATH."""
    here = Path(sys.executable).parent / executable
    if repository_root() is not None and here.exists():
        return str(here)
    prefix = ament_prefix(package)
    if prefix is not None and (prefix / "lib" / package / executable).is_file():
        return str(prefix / "lib" / package / executable)
    if here.exists():
        return str(here)
    found = shutil.which(executable)
    if found:
        return found
    raise FileNotFoundError(f"executable {executable} of {package} not found")


class Bringup:
    """cell = Bringup("sim_cell", {"policy_server": ["-p", "warmup:=false"]}); cell.start();
    cell.stop(). ``launch`` is a path, or a file name (or stem) of share/sculpt_bringup/launch;
    ``arguments`` are the launch arguments (ARG:=VALUE on the command line)."""

    def __init__(self, launch="sim_cell", overrides: dict | None = None,
                 arguments: dict | None = None, env: dict | None = None, log_file=None,
                 echo: bool = True):
        self.env = dict(os.environ if env is None else env)
        self.launch_file = launch_path(launch)
        self.plan = read_launch(self.launch_file, arguments, self.env)
        overrides = overrides or {}          # node name -> ["-p", "k:=v", ...]
        names = [node.name or node.executable for node in self.plan.nodes]
        if len(set(names)) < len(names):
            raise ValueError(f"{self.launch_file}: two nodes of one name in {names}")
        unknown = sorted(set(overrides) - set(names))
        if unknown:
            raise ValueError(f"overrides for {', '.join(unknown)}: {self.launch_file.name} "
                             f"starts {', '.join(names)}")
        # every executable found before anything starts
        self.commands = {name: ([find_executable(node.package, node.executable),
                                 *node.arguments, *node.ros_arguments(),
                                 *overrides.get(name, [])], {**self.env, **node.environment})
                         for name, node in zip(names, self.plan.nodes)}
        self.procs: dict[str, subprocess.Popen] = {}
        self.log_file, self.echo = log_file, echo
        self._threads = []
        self._lock = threading.Lock()

    def _emit(self, name: str, text: str) -> None:
        line = f"[{name}] {text}"
        with self._lock:
            if self.echo:
                print(line, flush=True)
            if self.log_file:
                self.log_file.write(line + "\n")
                self.log_file.flush()

    def _pump(self, name, stream):
        for raw in iter(stream.readline, b""):
            self._emit(name, raw.decode(errors="replace").rstrip())

    def start(self) -> None:
        for skipped in self.plan.skipped:
            self._emit("bringup", f"skipped the include at {skipped.source} ({skipped.reason}); "
                                  f"start it with: {skipped.command()}")
        for name, (argv, env) in self.commands.items():
            proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE,
                                    stderr=subprocess.STDOUT, start_new_session=True)
            self.procs[name] = proc
            t = threading.Thread(target=self._pump, args=(name, proc.stdout), daemon=True)
            t.start()
            self._threads.append(t)

    def dead(self) -> list[str]:
        return [n for n, p in self.procs.items() if p.poll() is not None]

    def stop(self, grace: float = 10.0) -> dict:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + grace
        for name, proc in self.procs.items():
            try:
                proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        for t in self._threads:
            t.join(timeout=2)
        return {n: p.returncode for n, p in self.procs.items()}


def parse_overrides(items) -> dict:
    out: dict = {}
    for item in items:
        node, sep, rest = item.partition(":")
        if not sep or ":=" not in rest:
            raise ValueError(f"override {item!r} is not NODE:NAME:=VALUE")
        out.setdefault(node, []).extend(["-p", rest])
    return out


def parse_launch_arguments(items) -> dict:
    out: dict = {}
    for item in items:
        name, sep, value = item.partition(":=")
        if not sep or not name:
            raise ValueError(f"launch argument {item!r} is not NAME:=VALUE")
        out[name] = value
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(
        description="Start the SculptDiff cell from a launch file of sculpt_bringup.")
    parser.add_argument("--launch", default="sim_cell",
                        help="sim_cell (default), franky_sim_cell, real_cell, or a path")
    parser.add_argument("-p", "--param", action="append", default=[],
                        metavar="NODE:NAME:=VALUE")
    parser.add_argument("arguments", nargs="*", metavar="ARG:=VALUE",
                        help="launch arguments, as for ros2 launch")
    args = parser.parse_args(argv)
    try:
        cell = Bringup(args.launch, parse_overrides(args.param),
                       parse_launch_arguments(args.arguments))
    except (ValueError, LookupError, OSError) as exc:    # the file, an argument, a package
        parser.exit(2, f"bringup: {exc}\n")
    print(f"[bringup] {cell.launch_file}: {', '.join(cell.commands)}", flush=True)
    cell.start()
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    while not stop.wait(0.5):
        if cell.dead():
            print(f"[bringup] node(s) exited: {', '.join(cell.dead())}; shutting down",
                  flush=True)
            break
    codes = cell.stop()
    print(f"[bringup] stopped: {codes}", flush=True)


if __name__ == "__main__":
    main()
