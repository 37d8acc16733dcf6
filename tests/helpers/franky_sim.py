"""An in-process franky-sim for tests: a MuJoCo FR3 with a Franka hand behind the libfranka
network protocol, so ``franky.Robot(hostname)`` / ``franky.Gripper(hostname)`` talk to it as to
a real robot (``realtime_config=Ignore``). Needs the franky-sim and franky-control packages.

    with FrankySim(obstacles=[...]) as cell:          # serves on cell.hostname (127.0.0.1 first)
        backend = FrankyBackend(cell.hostname, ...)
        with HandSpeedSampler(cell) as speed:
            ...
        mid, yaw, width = fingers(cell)               # the simulator's truth

Besides the plain simulator it can, for fault tests:
- ``inject_force(fz)``: add an external force to the reported ``O_F_ext_hat_K`` (base z, N);
  contact forces of the hand and fingers on scene objects are reported there in any case
  (franky-sim itself always reports zero);
- ``inject_errors(names)``: report robot errors (``RobotState.current_errors``), e.g.
  ``["joint_position_limits_violation"]``; a libfranka error recovery clears them, and
  ``recoveries`` counts the recoveries the robot was asked for;
- ``refuse_moves(True)``: answer Move commands with "aborted" (libfranka raises
  ``CommandException: libfranka: Move command aborted!``);
- ``stop_server()``: the robot goes away (libfranka then raises ``NetworkException``).

What franky-sim 1.0.4 does not model (measured): collisions and reflexes (it never reports an
error by itself), the external wrench (always zero), the gripper's speed (fingers move several
times faster than asked) and an answer to a gripper move that ``stop`` interrupted (never
comes). Its reported ``O_T_EE`` is the *desired* pose (a pinocchio frame reference is aliased),
so measure with ``fingers`` after ``settle()``, not with the robot's own read-back.

Readings come from the simulation thread itself (a post-step callback), never by polling
``sim.data`` from another thread while it steps: such reads tear (position of one step, time of
another) and show speed spikes of tens of per cent that the hand never had.
"""
from __future__ import annotations

import functools
import math
import os
import threading
import time
import xml.etree.ElementTree as ET

import numpy as np

HAND, LEFT, RIGHT = "robot0_hand", "robot0_left_finger", "robot0_right_finger"
PAD_HALF_SIZE = (0.0085, 0.004, 0.0085)     # fr3.xml fingertip_pad_collision_1 (the pad)


def error_names() -> list[str]:
    """franka::Errors names by their position in the robot state packet (asked of franky)."""
    import franky
    names = []
    for i in range(41):
        errors = franky.Errors.__new__(franky.Errors)
        errors.__setstate__(tuple(j == i for j in range(41)))
        names.append(repr(errors).strip('[]"'))
    return names


def _rotation_angle(R) -> float:
    return math.acos(max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0)))


def wrap_yaw(yaw: float) -> float:
    return (yaw + math.pi / 2) % math.pi - math.pi / 2


# Wall seconds per simulated second for the tests: slack for the Python 1 kHz loop on 2 shared
# cores (starved, it skips packets and franky's planner fails: "Motion planner failed with error
# code -111"; seen at 1.5 in a clean-clone CI run).
SLOWDOWN = float(os.environ.get("FRANKY_SIM_SLOWDOWN", "2.0"))


class FrankySim:
    """Context manager: builds the scene, serves one robot, runs the 1 kHz loop in a thread.

    ``obstacles``: (name, centre xyz, half sizes xyz) boxes fixed in the world, added before the
    model is compiled (e.g. a rigid stand-in for the clay block, for contact tests).
    ``hostnames``: addresses to try in order (default 127.0.0.1, 127.0.0.2, ...).
    """

    def __init__(self, obstacles=(), hostnames=None, realtime=True):
        self.obstacles = list(obstacles)
        self.hostnames = hostnames
        self.realtime = realtime
        self.force = np.zeros(3)           # injected, added to the contact force
        self.errors = None                 # injected error flags (41 bools) or None
        self.recoveries = 0
        self.sim = self.server = self.robot = None
        self._recorders: list = []
        self._requests: list = []
        self._lock = threading.Lock()

    # -- lifetime ------------------------------------------------------------------------------

    def __enter__(self):
        from franky_sim import SimulationServer
        from franky_sim.mujoco_simulator import MujocoSimulator

        self.sim = MujocoSimulator()
        self.sim.init()
        self.robot = self.sim.add_robot()
        self.robot.__class__ = _instrumented_class()   # reports contact forces and errors
        self.robot._franky_sim_helper = self
        for name, centre, half in self.obstacles:
            body = ET.SubElement(self.sim.worldbody, "body", name=name,
                                 pos=" ".join(map(str, centre)))
            ET.SubElement(body, "geom", name=f"{name}_geom", type="box",
                          size=" ".join(map(str, half)), rgba="0.2 0.6 0.3 1")
        kw = {} if self.hostnames is None else {"hostname_candidates": list(self.hostnames)}
        self.server = SimulationServer(self.sim, **kw)
        self.server.init()                             # compiles the model, binds the sockets
        self._ids()
        self._count_recoveries()
        self.sim.register_post_step_callback(self._post_step)
        self.server.run_async(self.realtime)
        return self

    def __exit__(self, *exc):
        self.stop_server()
        if not self.sim.is_cleaned_up:
            self.sim.cleanup()

    def stop_server(self):
        """Stop the loop and close the robot's sockets (clients see a lost connection)."""
        if self.server is not None:
            self.server.cleanup()

    @property
    def hostname(self) -> str:
        return self.robot.hostname

    # -- fault injection -----------------------------------------------------------------------

    def inject_force(self, fz: float):
        self.force = np.array([0.0, 0.0, float(fz)])

    def inject_errors(self, names=None):
        """Report these franka::Errors (names as franky prints them) until a recovery (None:
        none)."""
        if not names:
            self.errors = None
            return
        known = error_names()
        unknown = set(names) - set(known)
        if unknown:
            raise ValueError(f"unknown error names {sorted(unknown)}")
        self.errors = tuple(n in names for n in known)

    def refuse_moves(self, refuse: bool = True):
        server = self.robot.server
        if refuse:
            def start_motion(*_args, **_kwargs):
                raise RuntimeError("franky_sim helper: move refused")
            server.start_motion = start_motion       # MoveCommand.handle replies kAborted
        else:
            server.__dict__.pop("start_motion", None)

    def _count_recoveries(self):
        from franky_sim.franka_robot_protocol import AutomaticErrorRecoveryCommand, RobotCommand
        helper = self

        class CountingRecovery(AutomaticErrorRecoveryCommand):
            def handle(self, server):
                helper.recoveries += 1
                helper.errors = None
                super().handle(server)

        # the robot server's command table (FrankaServer keeps it name-mangled)
        self.robot.server._FrankaServer__command_class_map[
            RobotCommand.kAutomaticErrorRecovery] = CountingRecovery

    @property
    def slowdown(self) -> float:
        """Wall seconds per simulated second the loop aims at (``realtime`` True: 1)."""
        return 1.0 if self.realtime is True else max(1.0, float(self.realtime or 1.0))

    def settle(self, timeout: float = 3.0, speed: float = 1e-3, turn: float = 5e-3) -> float:
        """Wait until the hand moves slower than ``speed`` (m/s) and turns slower than ``turn``
        (rad/s), over 50 ms of simulated time, twice in a row; returns the simulated seconds
        waited. ``timeout`` is in simulated seconds. (Right after a motion the PD-tracked arm
        still creeps: joint 7 lags ~1.5 deg behind its target for ~0.3 s.)"""
        def read():
            return self.in_sim_thread(lambda s: (
                float(s.data.time), s.data.xpos[self.hand_id].copy(),
                s.data.xmat[self.hand_id].reshape(3, 3).copy()))

        first = last = read()
        still = 0
        while last[0] - first[0] < timeout:
            time.sleep(0.05 * self.slowdown)
            now = read()
            dt = max(now[0] - last[0], 1e-3)
            v = float(np.linalg.norm(now[1] - last[1])) / dt
            w = _rotation_angle(last[2].T @ now[2]) / dt
            last = now
            still = still + 1 if v < speed and w < turn else 0
            if still >= 2:
                return now[0] - first[0]
        raise TimeoutError(f"the hand did not come to rest within {timeout} s "
                           f"(simulated; last {v * 1000:.1f} mm/s, {w:.4f} rad/s)")

    # -- simulation-thread readings ------------------------------------------------------------

    def _ids(self):
        import mujoco
        m = self.sim.model
        body = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
        self.hand_id, self.left_id, self.right_id = body(HAND), body(LEFT), body(RIGHT)
        self.ee_bodies = {self.hand_id, self.left_id, self.right_id}
        self.robot_bodies = {i for i in range(m.nbody)
                             if (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) or "")
                             .startswith("robot0_")}
        pads = {}
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            if (b in (self.left_id, self.right_id) and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
                    and np.allclose(m.geom_size[g], PAD_HALF_SIZE)):
                pads[b] = g
        self.pad_ids = (pads[self.left_id], pads[self.right_id])

    def contact_force(self) -> np.ndarray:
        """Force (N, base frame) that scene objects exert on the hand and fingers (sim thread)."""
        import mujoco
        m, d = self.sim.model, self.sim.data
        total = np.zeros(3)
        f6 = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
            on1, on2 = b1 in self.ee_bodies, b2 in self.ee_bodies
            if on1 == on2 or (on1 and b2 in self.robot_bodies) or (on2 and b1 in self.robot_bodies):
                continue                    # not hand/finger vs environment
            mujoco.mj_contactForce(m, d, i, f6)
            world = np.asarray(c.frame).reshape(3, 3).T @ f6[:3]   # force of geom1 on geom2
            total += world if on2 else -world
        return total

    def _post_step(self, sim):
        if self._recorders:
            t, p = float(sim.data.time), sim.data.xpos[self.hand_id].copy()
            now = time.monotonic()
            for rec in self._recorders:
                rec.append((now, t, p))
        if self._requests:
            with self._lock:
                requests, self._requests = self._requests, []
            for fn, box, done in requests:
                try:
                    box.append(fn(sim))
                except Exception as exc:       # handed to the caller
                    box.append(exc)
                done.set()

    def in_sim_thread(self, fn, timeout=2.0):
        """fn(sim) run between two simulation steps (a consistent reading); its result."""
        box, done = [], threading.Event()
        with self._lock:
            self._requests.append((fn, box, done))
        if not done.wait(timeout):
            raise TimeoutError("the simulation loop is not running")
        if isinstance(box[0], Exception):
            raise box[0]
        return box[0]


@functools.lru_cache(maxsize=None)
def _instrumented_class():
    """franky-sim's MuJoCo robot, reporting contact forces and injected errors in its state."""
    from franky_sim.mujoco_simulator import FrankaMujocoRobot

    class InstrumentedRobot(FrankaMujocoRobot):
        @property
        def state(self):
            state = super().state
            helper = self._franky_sim_helper
            force = helper.contact_force() + helper.force
            changes = {"O_F_ext_hat_K": (*map(float, force), 0.0, 0.0, 0.0)}
            if helper.errors is not None:
                changes["errors"] = helper.errors
            return state.replace(**changes)

    return InstrumentedRobot


def fingers(sim):
    """The simulator's truth about the fingers: (fingertip midpoint xyz (m, base frame),
    closing-axis yaw wrapped to [-pi/2, pi/2), finger width (m)).

    ``sim``: a FrankySim (read between two steps) or a franky_sim MujocoSimulator (read now;
    call it with the hand at rest). Midpoint: between the two fingertip pad centres; closing
    axis: from one finger body to the other (the hand's y axis when nearly closed); width: the
    distance of the finger bodies along that axis (the fingers' inner faces, what the gripper
    calls width).
    """
    if isinstance(sim, FrankySim):
        return sim.in_sim_thread(lambda s: _fingers(sim, s))
    helper = FrankySim.__new__(FrankySim)
    helper.sim = sim
    helper._ids()
    return _fingers(helper, sim)


def _fingers(helper, sim):
    d = sim.data
    mid = (d.geom_xpos[helper.pad_ids[0]] + d.geom_xpos[helper.pad_ids[1]]) / 2
    sep = d.xpos[helper.left_id] - d.xpos[helper.right_id]
    axis = sep if np.linalg.norm(sep) > 0.005 else d.xmat[helper.hand_id].reshape(3, 3)[:, 1]
    axis = axis / np.linalg.norm(axis)
    yaw = wrap_yaw(math.atan2(axis[1], axis[0]))
    return mid.copy(), yaw, float(abs(sep @ axis))


class HandSpeedSampler:
    """Records the hand body's position every simulation step (from the simulation thread) and
    gives its linear speed over time: ``with HandSpeedSampler(cell) as s: ...; s.peak()``.

    Speeds are differences over ``window`` seconds of simulated time (10 ms: the 1 ms steps of a
    PD-tracked arm jitter). Each sample carries the wall clock (time.monotonic(), what a test
    knows) and the simulated clock (the robot's time, which runs slower when the loop is slowed
    down or starved); ``since`` / ``until`` are wall times, durations come in simulated seconds.
    """

    def __init__(self, cell: FrankySim, window: float = 0.01):
        self.cell, self.window = cell, window
        self.samples: list = []

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop()

    def start(self):
        self.samples = []
        self.cell._recorders.append(self.samples)

    def stop(self):
        if self.samples in self.cell._recorders:
            self.cell._recorders.remove(self.samples)

    def speeds(self):
        """(wall times, simulated times, speeds m/s) arrays, one per window centre."""
        s = list(self.samples)
        k = max(1, int(round(self.window / 0.001)))
        if len(s) <= k:
            return np.zeros(0), np.zeros(0), np.zeros(0)
        wall = np.array([x[0] for x in s])
        t = np.array([x[1] for x in s])
        p = np.array([x[2] for x in s])
        v = np.linalg.norm(p[k:] - p[:-k], axis=1) / np.maximum(t[k:] - t[:-k], 1e-9)
        return (wall[k:] + wall[:-k]) / 2, (t[k:] + t[:-k]) / 2, v

    def peak(self, since=None, until=None) -> float:
        wall, _, v = self.speeds()
        sel = np.ones(len(v), bool)
        if since is not None:
            sel &= wall >= since
        if until is not None:
            sel &= wall <= until
        return float(v[sel].max()) if sel.any() else 0.0

    def speed_at(self, when: float) -> float:
        wall, _, v = self.speeds()
        return float(v[np.argmin(abs(wall - when))]) if len(v) else 0.0

    def settle_time(self, since: float, threshold: float) -> float | None:
        """Simulated seconds from wall time ``since`` until the speed stays below
        ``threshold`` (None: it never did while recording)."""
        wall, t, v = self.speeds()
        after = np.where(wall >= since)[0]
        if len(after) == 0:
            return None
        t0 = t[after[0]]
        over = after[v[after] >= threshold]
        if len(over) == 0:
            return 0.0
        if over[-1] == len(v) - 1:
            return None
        return float(t[over[-1] + 1] - t0)
