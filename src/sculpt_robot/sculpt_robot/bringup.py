"""bringup: start the whole cell from a config, each node its own process, logs prefixed by
node, clean shutdown on Ctrl-C (SIGINT to every node, SIGKILL after a grace period).

    bringup [--config bringup_sim.yaml] [-p NODE:NAME:=VALUE ...]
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

import yaml

from sculpt_msgs_py.paths import config_path


def find_executable(package: str, executable: str) -> str:
    """The console script next to this Python (venv), on PATH, or in a colcon install."""
    here = Path(sys.executable).parent / executable
    if here.exists():
        return str(here)
    found = shutil.which(executable)
    if found:
        return found
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        candidate = Path(prefix) / "lib" / package / executable
        if candidate.exists():
            return str(candidate)
    raise FileNotFoundError(f"executable {executable} of {package} not found")


class Bringup:
    def __init__(self, config="bringup_sim.yaml", overrides: dict | None = None,
                 env: dict | None = None, log_file=None, echo: bool = True):
        with open(config_path(config)) as f:
            self.cfg = yaml.safe_load(f)
        self.overrides = overrides or {}     # node name -> ["-p", "k:=v", ...]
        self.env = dict(os.environ if env is None else env)
        for key, value in (self.cfg.get("environment") or {}).items():
            value = str(value)
            if value.endswith(".xml") and not os.path.isabs(value):
                value = str(config_path(value))
            self.env.setdefault(key, value)
        self.procs: dict[str, subprocess.Popen] = {}
        self.log_file, self.echo = log_file, echo
        self._threads = []
        self._lock = threading.Lock()

    def _pump(self, name, stream):
        for raw in iter(stream.readline, b""):
            line = f"[{name}] {raw.decode(errors='replace').rstrip()}"
            with self._lock:
                if self.echo:
                    print(line, flush=True)
                if self.log_file:
                    self.log_file.write(line + "\n")
                    self.log_file.flush()

    def start(self) -> None:
        for node in self.cfg["nodes"]:
            name = node["name"]
            argv = [find_executable(node["package"], node["executable"]), "--ros-args"]
            if node.get("params"):
                argv += ["--params-file", str(config_path(node["params"]))]
            argv += list(node.get("args", [])) + list(self.overrides.get(name, []))
            proc = subprocess.Popen(argv, env=self.env, stdout=subprocess.PIPE,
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


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Start the SculptDiff cell.")
    parser.add_argument("--config", default="bringup_sim.yaml")
    parser.add_argument("-p", "--param", action="append", default=[],
                        metavar="NODE:NAME:=VALUE")
    args = parser.parse_args(argv)
    cell = Bringup(args.config, parse_overrides(args.param))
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
