"""bringup: start the cell from a launch file, as `ros2 launch` would (launch_xml.py reads the
file), each node its own process, logs prefixed by node; nodes respawned or the cell stopped
as the file's respawn / on_exit attributes say; an ordered shutdown on Ctrl-C (Bringup). Includes it cannot run (realsense-ros' rs_launch.py)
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
from dataclasses import dataclass
from pathlib import Path

from sculpt_core.paths import ament_prefix, launch_path, repository_root

from .launch_xml import NodeLaunch, read_launch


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


DEFAULT_SIGTERM_TIMEOUT = 5.0     # ros2 launch's defaults of its sigterm_timeout and
DEFAULT_SIGKILL_TIMEOUT = 5.0     # sigkill_timeout launch configurations


@dataclass
class _Process:
    """One node of the launch: its command, its process now, when it is to start again."""
    name: str
    launch: NodeLaunch
    argv: list
    env: dict
    proc: subprocess.Popen | None = None
    starts: int = 0
    respawn_at: float | None = None      # monotonic time of the pending respawn
    exit_seen: bool = False              # this start's exit is handled

    def exited(self) -> bool:
        return self.proc is not None and self.proc.poll() is not None


class Bringup:
    """cell = Bringup("sim_cell", {"policy_server": ["-p", "warmup:=false"]}); cell.start();
    cell.stop(). ``launch`` is a path, or a file name (or stem) of share/sculpt_bringup/launch;
    ``arguments`` are the launch arguments (ARG:=VALUE on the command line).

    Supervision as ros2 launch does it, from the file's node attributes: a node with
    respawn="true" is started again respawn_delay s after any exit; one with on_exit="shutdown"
    stops the whole cell when it exits; any other exit leaves the rest running. The launch ends
    when a shutdown node exits or when no node is left running or due to respawn
    (``finished``, ``shutdown_reason``). Stopping is ordered: nodes get SIGINT one by one in the
    reverse of the file's order (the launch files list the loop last and the driver right after
    the hardware), each given the ``sigterm_timeout`` launch argument's seconds before SIGTERM
    and ``sigkill_timeout`` more before SIGKILL, as ros2 launch's configurations of those names.
    """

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
        self.sigterm_timeout = self._seconds("sigterm_timeout", DEFAULT_SIGTERM_TIMEOUT)
        self.sigkill_timeout = self._seconds("sigkill_timeout", DEFAULT_SIGKILL_TIMEOUT)
        # every executable found before anything starts
        self.processes = {name: _Process(name, node, [
            find_executable(node.package, node.executable), *node.arguments,
            *node.ros_arguments(), *overrides.get(name, [])], {**self.env, **node.environment})
            for name, node in zip(names, self.plan.nodes)}
        self.commands = {name: (p.argv, p.env) for name, p in self.processes.items()}
        self.log_file, self.echo = log_file, echo
        self.exits: list[tuple[str, int]] = []      # every exit seen, in order
        self.shutdown_reason: str | None = None
        self.finished = threading.Event()           # the launch is over (see shutdown_reason)
        self._stopping = threading.Event()
        self._threads = []
        self._lock = threading.Lock()
        self._supervisor: threading.Thread | None = None

    def _seconds(self, name: str, default: float) -> float:
        value = self.plan.variables.get(name, default)
        try:
            seconds = float(value)
        except ValueError:
            seconds = -1.0
        if not seconds >= 0.0:
            raise ValueError(f"{self.launch_file}: {name} {value!r} is not a number of seconds")
        return seconds

    @property
    def procs(self) -> dict[str, subprocess.Popen]:
        """Each node's process now (the latest start of a respawned one)."""
        return {name: p.proc for name, p in self.processes.items() if p.proc is not None}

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

    def _launch(self, process: _Process) -> None:
        process.proc = subprocess.Popen(process.argv, env=process.env, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, start_new_session=True)
        process.starts += 1
        process.respawn_at, process.exit_seen = None, False
        t = threading.Thread(target=self._pump, args=(process.name, process.proc.stdout),
                             daemon=True)
        t.start()
        self._threads.append(t)

    def start(self, supervise: bool = True) -> None:
        for skipped in self.plan.skipped:
            self._emit("bringup", f"skipped the include at {skipped.source} ({skipped.reason}); "
                                  f"start it with: {skipped.command()}")
        for process in self.processes.values():
            self._launch(process)
        if supervise:
            self._supervisor = threading.Thread(target=self._supervise, daemon=True)
            self._supervisor.start()

    def _supervise(self) -> None:
        while not self._stopping.wait(0.2):
            reason = self.poll()
            if reason:
                self.shutdown_reason = reason
                self._emit("bringup", f"{reason}: the launch ends")
                self.finished.set()
                return

    def poll(self) -> str | None:
        """One supervision step: exits seen, respawns due; the reason the launch ends, if
        it does."""
        now = time.monotonic()
        for process in self.processes.values():
            if self._stopping.is_set():
                return None
            if process.exited() and not process.exit_seen:
                process.exit_seen = True
                code = process.proc.returncode
                self.exits.append((process.name, code))
                launch = process.launch
                if launch.shutdown_on_exit:
                    return f"{process.name} exited (code {code}; on_exit=shutdown)"
                if launch.respawn:
                    process.respawn_at = now + launch.respawn_delay
                    self._emit("bringup", f"{process.name} exited (code {code}); respawning "
                                          f"in {launch.respawn_delay:g} s")
                else:
                    self._emit("bringup", f"{process.name} exited (code {code}); not "
                                          "respawned, the other nodes keep running")
            if process.respawn_at is not None and now >= process.respawn_at:
                self._launch(process)
                self._emit("bringup", f"{process.name} started again (start {process.starts})")
        if all(p.exited() and p.respawn_at is None for p in self.processes.values()):
            return "no node left running"
        return None

    def stop(self) -> dict:
        """Ordered shutdown (see the class); each node's last exit code."""
        self._stopping.set()
        if self._supervisor is not None and self._supervisor is not threading.current_thread():
            self._supervisor.join(timeout=2)
        for process in reversed(list(self.processes.values())):
            process.respawn_at = None
            proc = process.proc
            if proc is None or proc.poll() is not None:
                continue
            for sig, wait in ((signal.SIGINT, self.sigterm_timeout),
                              (signal.SIGTERM, self.sigkill_timeout), (signal.SIGKILL, None)):
                if sig == signal.SIGKILL:
                    self._emit("bringup", f"{process.name} still running after SIGINT and "
                                          "SIGTERM: SIGKILL")
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
                    break
                proc.send_signal(sig)
                try:
                    proc.wait(wait)
                    break
                except subprocess.TimeoutExpired:
                    continue
        for t in self._threads:
            t.join(timeout=2)
        self.finished.set()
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
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    cell.start()
    while not stop.wait(0.5) and not cell.finished.is_set():
        pass
    codes = cell.stop()
    print(f"[bringup] stopped: {codes}", flush=True)


if __name__ == "__main__":
    main()
