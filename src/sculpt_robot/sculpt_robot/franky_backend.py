"""The real-robot backend: a Franka arm and hand through franky-control (``import franky``).

Importing this module does not need franky (``BackendError``, in backends.py, is every backend's);
``FrankyBackend`` imports it when built. Checked against franky-control 2.0.0 and franky-sim 1.0.4
(a MuJoCo FR3 behind the libfranka network protocol, see tests/test_franky_backend.py).

Frames. Poses are the *fingertip midpoint* ``[x, y, z, yaw]`` in the robot base frame, yaw the
closing-axis convention of ``sculpt_core.conventions`` (``hand_quaternion`` to command,
``yaw_from_hand_quaternion`` to read back). At start-up the end-effector frame is set with
``Robot.set_ee(NE_T_EE)`` (libfranka ``setEE``) so that
``F_T_EE = Trans(tcp_from_flange) * Rz(HAND_MOUNT_YAW)``: origin at the fingertip midpoint, axes
those of the Franka hand, which is mounted turned -45 deg about the flange z axis (its fingers
close along the hand's own y axis). ``NE_T_EE = inv(F_T_NE) * F_T_EE`` with the ``F_T_NE`` the
robot reports (Desk's end-effector setting), so the result does not depend on what Desk holds;
the ``F_T_EE`` read back is checked against the request, a mismatch is a BackendError.

Speed. franky plans a ``CartesianMotion`` with Ruckig over 7 independent coordinates:
translation x, y, z in the frame of the *start pose of the end effector*, a rotation vector and
the elbow. The translation limit ``Robot.translation_velocity_limit`` (a ``DynamicsLimit``, FR3
default and maximum 1.7 m/s) is applied to *each* of x, y and z, times the relative dynamics
factors (robot x motion x waypoint). So neither ``min(1, speed / max_speed)`` (that is up to
1.7 m/s per axis) nor any single factor bounds the path speed: a diagonal would run at up to
sqrt(3) times the per-axis value (measured in franky-sim: 0.0866 m/s for a 0.05 m/s per-axis
limit on a (1, 1, 1) move). Ruckig synchronises the coordinates in time (``Synchronization::Time``
for factors below MAX_DYNAMICS), which from rest gives (nearly: only Ruckig's Phase
synchronisation, not used by franky, would guarantee it) the straight line with each axis' speed
proportional to its displacement, so the path speed is ``L * |d| / max_i |d_i|`` for a per-axis
limit ``L``, ``d`` the displacement in the start frame (worst case, were the profiles not
proportional, ``sqrt(3) * L``). Each move therefore sets
``translation_velocity_limit = L / f`` with ``L = speed * max_i |d_i| / |d|``, ``speed`` clipped
to ``max_speed``, and runs with ``RelativeDynamicsFactor(f, f, f)``, ``f =
max_joint_dynamics_factor``, the global factor kept at 1. The limit is set before each move (franky
allows it only while not in control); rotation (2.5 rad/s x f) and acceleration/jerk
(13 m/s^2, 6500 m/s^3 x f) stay capped by ``f``. Measured in franky-sim: peak commanded path speed
within 0.2 % of ``speed`` on axis-aligned, diagonal and skewed moves; the hand body's peak speed
0.1001-0.101 m/s for max_speed 0.1 over a whole grasp sequence and on a 3-D diagonal with the hand
turned 45 deg and speed=0.5 asked. (The one scalar factor cannot do this: it also scales
rotation, so a 0.1 m/s cap would turn the hand at 0.15 rad/s.)

Contact. A guarded move (``move(..., guarded=True)``: the plan's descents) gets a franky
reaction: condition
``|Measure.FORCE_Z - F0| > descent_contact_force`` (``O_F_ext_hat_K[2]``, base z, ``F0`` its
value just before the descent, so a constant estimation bias does not count); the reaction
motion replaces the descent at once: a relative ``CartesianMotion`` ``CONTACT_BACKOFF`` (10 mm)
straight up at the same limits (it decelerates first), which relieves the contact. The command
then raises BackendError (``contact=True``); the robot is in no error state.

Gripper. ``set_width`` is ``Gripper.move(width, speed)`` (never the force-controlled
``Gripper.grasp``, which ends wherever the object stops the fingers: the paper's action is the
final fingertip distance, so the squeeze is position-controlled and takes no force limit). The
result is checked and so is the width reached (``WIDTH_TOLERANCE``); a failure is a
BackendError carrying the width reached. Gripper moves run in a worker thread and are waited
for here, so ``stop()`` can stop them from another thread (franky's ``*_async`` gripper calls
are not used: each waits for the previous future, and one that never resolves would block
every later command).

Errors. Every franky exception becomes a BackendError whose message and ``franky_type`` /
``franky_message`` attributes carry franky's exception type and message; the pose/width read-back
is inside that handling. Nothing recovers automatically. A franky error from the arm (a reflex,
an aborted or refused move, a lost connection) or an error state found by a command is latched:
later moves and closing the fingers raise BackendError at once, before anything moves, until
``recover()`` (operator-requested: the driver's /sculpt/reset_estop). Opening the fingers,
``state()`` and ``stop()`` still work, so an abort can still open the fingers. A motion cut short by ``stop()`` or by
the descent reaction raises BackendError but latches nothing. An error state already present at
start-up is reported in ``startup_error`` (and latched), never cleared here.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np

from sculpt_core.conventions import (hand_rotation, nearest_hand_rotation,
                                        quaternion_of_hand_rotation, yaw_from_hand_quaternion)

from sculpt_core.arm import ArmState, BackendError, HandPose

#: A Franka hand is mounted turned -45 deg about the flange z axis (Desk's default F_T_NE for the
#: Franka Hand; franky-sim's RobotParameters.ee_tcp_rpy).
HAND_MOUNT_YAW = -math.pi / 4
#: Largest allowed difference between commanded and reached finger width (m).
WIDTH_TOLERANCE = 0.003
#: A move that returns this far (m) from its target without an exception did not get there.
TARGET_TOLERANCE = 0.002
#: The F_T_EE read back must match the requested one within these (m, rad).
EE_TOLERANCE = (1e-4, 1e-3)
#: A descent stopped by contact backs off this far straight up (m), relieving the contact.
CONTACT_BACKOFF = 0.01
#: After stop(), how long to wait for an interrupted gripper move to return (s).
GRIPPER_STOP_WAIT = 1.0


def _franky_error(what: str, exc: BaseException) -> BackendError:
    return BackendError(f"{what}: {type(exc).__name__}: {exc}", franky_type=type(exc).__name__,
                        franky_message=str(exc))


def per_axis_speed(displacement, speed: float) -> float:
    """Per-axis translation limit that makes a time-synchronised straight move run at ``speed``.

    ``displacement``: the move in the frame franky plans in (the start pose of the end effector).
    """
    d = np.abs(np.asarray(displacement, dtype=np.float64))
    norm = float(np.linalg.norm(d))
    if norm < 1e-9:
        return float(speed)
    return float(speed) * float(d.max()) / norm


def flange_to_tcp(tcp_from_flange) -> np.ndarray:
    """F_T_EE (4x4): the fingertip midpoint with the Franka hand's axes."""
    c, s = math.cos(HAND_MOUNT_YAW), math.sin(HAND_MOUNT_YAW)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = np.asarray(tcp_from_flange, dtype=np.float64)
    return T


def _rotation_angle(R) -> float:
    return math.acos(max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0)))


class FrankyBackend:
    """A Franka arm and hand through franky (see the module docstring for the behaviour).

    Thread use: one thread issues moves and finger commands (they are serialised); ``stop()``
    and ``state()`` may be called from any other thread at any time.
    """

    def __init__(self, robot_ip: str, *, max_speed: float, max_gripper_speed: float,
                 max_opening: float, tcp_from_flange, z_floor: float,
                 realtime_config: str = "enforce", home_gripper: bool = True,
                 collision_thresholds: dict | None = None,
                 descent_contact_force: float = 10.0,
                 max_joint_dynamics_factor: float = 0.2):
        try:
            import franky
        except ImportError as exc:
            raise BackendError("backend 'franky' needs the franky-control package "
                               "(pip install franky-control) and a reachable robot") from exc
        self.franky = franky
        for name, value in (("max_speed", max_speed), ("max_gripper_speed", max_gripper_speed),
                            ("max_opening", max_opening),
                            ("descent_contact_force", descent_contact_force)):
            if not (math.isfinite(value) and value > 0):
                raise BackendError(f"{name} must be a positive number, got {value!r}")
        if not (0 < max_joint_dynamics_factor <= 1):
            raise BackendError("max_joint_dynamics_factor must be in (0, 1], got "
                               f"{max_joint_dynamics_factor!r}")
        if len(tcp_from_flange) != 3 or not all(math.isfinite(v) for v in tcp_from_flange):
            raise BackendError(f"tcp_from_flange must be 3 finite numbers, got {tcp_from_flange!r}")
        if not math.isfinite(z_floor):
            raise BackendError(f"z_floor must be finite, got {z_floor!r}")
        configs = {"enforce": franky.RealtimeConfig.Enforce, "ignore": franky.RealtimeConfig.Ignore}
        if realtime_config not in configs:
            raise BackendError(f"realtime_config must be 'enforce' or 'ignore', "
                               f"got {realtime_config!r}")
        self.robot_ip = robot_ip
        self.max_speed = float(max_speed)
        self.max_gripper_speed = float(max_gripper_speed)
        self.max_opening = float(max_opening)
        self.tcp_from_flange = tuple(float(v) for v in tcp_from_flange)
        self.z_floor = float(z_floor)
        self.realtime_config = realtime_config
        self._rt_config = configs[realtime_config]
        self.home_gripper = bool(home_gripper)
        self.collision_thresholds = collision_thresholds
        self.descent_contact_force = float(descent_contact_force)
        self.dynamics_factor = float(max_joint_dynamics_factor)

        self.robot = None
        self.gripper = None
        self.gripper_max_width = None       # from homing (None: not homed here)
        self.startup_error: str | None = None
        self._fault: str | None = None      # latched arm error; cleared only by recover()
        self._configured = False
        self._connected = False
        self._command_lock = threading.Lock()
        self._stop_lock = threading.Lock()
        self._stop_gen = 0
        self._arm_busy = False
        self._connect()

    # -- start-up ----------------------------------------------------------------------------

    def _connect(self, home: bool = True):
        f = self.franky
        try:
            self.robot = f.Robot(self.robot_ip, realtime_config=self._rt_config)
            self.gripper = f.Gripper(self.robot_ip)
            self._connected = True
            self.robot.relative_dynamics_factor = 1.0
            error = self._error_state()
        except Exception as exc:
            self._connected = False
            raise _franky_error(f"cannot connect to the Franka at {self.robot_ip}", exc) from exc
        if error is not None:
            # Reported and latched, never cleared here: the operator decides (recover()).
            self.startup_error = self._fault = error
        try:
            self._configure()
        except BackendError as exc:
            if self.startup_error is None:
                self.close()
                raise
            # A robot in an error state may refuse configuration: recover() retries it.
            self.startup_error += f"; configuration deferred to recover(): {exc}"
        if not self.home_gripper:
            try:                            # the hand's last homing, if it reports one
                self.gripper_max_width = float(self.gripper.max_width) or None
            except Exception as exc:
                self.close()
                raise _franky_error("reading the gripper state failed", exc) from exc
        if self.home_gripper and home:
            try:
                ok = self.gripper.homing()
                self.gripper_max_width = float(self.gripper.max_width)
            except Exception as exc:
                self.close()
                raise _franky_error("gripper homing failed", exc) from exc
            if not ok:
                self.close()
                raise BackendError("gripper homing failed (Gripper.homing returned false)")
            if self.max_opening > self.gripper_max_width + WIDTH_TOLERANCE:
                self.close()
                raise BackendError(f"max_opening {self.max_opening:.4f} m is wider than the homed "
                                   f"gripper's max width {self.gripper_max_width:.4f} m")

    def _error_state(self) -> str | None:
        """A description of the robot's error state, or None (reads the robot state)."""
        state = self.robot.state
        mode = state.robot_mode
        modes = self.franky.RobotMode
        if self.robot.has_errors or mode in (modes.Reflex, modes.UserStopped):
            return f"robot in mode {mode.name} with errors {state.current_errors}"
        return None

    def _configure(self):
        try:
            if self.collision_thresholds is not None:
                kw = dict(self.collision_thresholds)
                if set(kw) <= {"torque", "force"}:
                    kw = {"torque_thresholds": kw["torque"], "force_thresholds": kw["force"]}
                self.robot.set_collision_behavior(**kw)
            F_T_NE = np.asarray(self.robot.state.F_T_NE.matrix)
            want = flange_to_tcp(self.tcp_from_flange)
            NE_T_EE = np.linalg.inv(F_T_NE) @ want
            self.robot.set_ee([float(v) for v in NE_T_EE.flatten(order="F")])
            got = np.asarray(self.robot.state.F_T_EE.matrix)
        except (TypeError, KeyError) as exc:
            raise BackendError(f"bad collision_thresholds {self.collision_thresholds!r}: "
                               f"{exc}") from exc
        except Exception as exc:
            raise _franky_error("configuring the robot failed", exc) from exc
        dt = float(np.linalg.norm(got[:3, 3] - want[:3, 3]))
        dr = _rotation_angle(got[:3, :3].T @ want[:3, :3])
        if dt > EE_TOLERANCE[0] or dr > EE_TOLERANCE[1]:
            raise BackendError(f"end-effector frame not taken: F_T_EE reads {got.tolist()}, "
                               f"wanted {want.tolist()} ({dt * 1000:.2f} mm, "
                               f"{math.degrees(dr):.2f} deg off)")
        self._configured = True

    # -- public API ----------------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def fault(self) -> str | None:
        """The latched arm error or a lost connection (motion refused until recover()), or
        None."""
        if not self._connected:
            return self._fault or f"not connected to the Franka at {self.robot_ip}"
        return self._fault

    def close(self):
        """Drop the connections (a later command raises BackendError)."""
        self._connected = False
        self.robot = self.gripper = None

    def recover(self) -> bool:
        """Operator-requested: clear the robot's errors (libfranka automatic error recovery),
        reconnecting first if the connection was lost. Raises BackendError if errors remain;
        True once recovered."""
        with self._command_lock:
            if not self._connected:
                self._fault = self.startup_error = None
                self._connect(home=False)   # may find (and latch) an error state again
            try:
                self.robot.recover_from_errors()
                # Its own result reads the state once, and that state may predate the recovery
                # (seen in franky-sim): judge by fresh states for up to 0.2 s instead.
                deadline = time.monotonic() + 0.2
                while (error := self._error_state()) is not None and time.monotonic() < deadline:
                    time.sleep(0.02)
            except Exception as exc:
                self._note_network(exc)
                raise _franky_error("error recovery failed", exc) from exc
            if error is not None:
                raise BackendError(f"error recovery failed: {error}")
            if not self._configured:
                self._configure()
            self._fault = None
            self.startup_error = None
        return True

    def stop(self) -> None:
        """Stop arm and gripper motion now; safe from any thread while a command runs."""
        with self._stop_lock:
            self._stop_gen += 1
            arm_busy = self._arm_busy
        robot, gripper = self.robot, self.gripper
        if robot is None:
            raise BackendError("franky stop: not connected")
        errors = []
        try:
            if arm_busy or robot.is_in_control:
                robot.stop()
        except Exception as exc:
            self._note_network(exc)
            errors.append(_franky_error("robot stop", exc))
        try:
            gripper.stop()
        except Exception as exc:
            self._note_network(exc)
            errors.append(_franky_error("gripper stop", exc))
        if errors:
            raise BackendError("franky stop failed: " + "; ".join(str(e) for e in errors),
                               franky_type=errors[0].franky_type,
                               franky_message=errors[0].franky_message)

    def move(self, pose: HandPose, speed: float, guarded: bool = False) -> ArmState:
        """Move the fingertip midpoint to ``pose`` at most at ``speed`` (m/s) along the path;
        ``guarded``: a contact along z stops it and backs off. Returns the measured state."""
        with self._command_lock:
            self._move(pose, speed, guarded, self._stop_gen)
            return self._read_back("move")

    def set_width(self, width: float, speed: float) -> ArmState:
        """The fingers to ``width`` (m) at ``speed`` (m/s); closing them is refused while a
        robot error is latched, opening is not."""
        with self._command_lock:
            self._fingers(width, speed, self._stop_gen)
            return self._read_back("set_width")

    def state(self) -> ArmState:
        return self._read_back("state")

    # -- internals ---------------------------------------------------------------------------

    def _require_connection(self, command):
        if not self._connected or self.robot is None:
            raise BackendError(f"franky {command}: not connected to the Franka at "
                               f"{self.robot_ip} (recover() reconnects)")

    def _require_no_fault(self, command):
        self._require_connection(command)
        if self._fault is not None:
            raise BackendError(f"franky {command} refused: robot error not cleared "
                               f"({self._fault}); an operator reset (recover()) is needed")

    def _note_network(self, exc):
        if type(exc).__name__ == "NetworkException":
            self._connected = False

    def _latch(self, what, exc) -> BackendError:
        err = _franky_error(what, exc)
        self._note_network(exc)
        self._fault = str(err)
        return err

    def _read_back(self, command):
        self._require_connection(command)
        try:
            pose = self.robot.current_pose.end_effector_pose
            width = float(self.gripper.width)
        except Exception as exc:
            raise self._latch(f"franky {command}: reading the robot state failed", exc) from exc
        try:                          # for /joint_states only: never fails a command
            joints = tuple(float(q) for q in self.robot.current_joint_positions)
        except Exception:
            joints = None
        x, y, z = (float(v) for v in pose.translation)
        return ArmState(HandPose(x, y, z, float(yaw_from_hand_quaternion(pose.quaternion))),
                        width, joints)

    def _move(self, pose: HandPose, speed, guarded, gen0):
        f = self.franky
        try:
            x, y, z, yaw = (float(v) for v in pose.as_tuple())
        except (AttributeError, TypeError, ValueError):
            raise BackendError(f"move needs a HandPose, got {pose!r}") from None
        if not all(math.isfinite(v) for v in (x, y, z, yaw)):
            raise BackendError(f"move pose has non-finite values: {[x, y, z, yaw]}")
        if z < self.z_floor:
            raise BackendError(f"move refused: fingertip z={z:.4f} m is below the floor "
                               f"z_floor={self.z_floor:.4f} m")
        if not (math.isfinite(speed) and speed > 0):
            raise BackendError(f"move needs a positive speed (m/s), got {speed!r}")
        self._require_no_fault("move")
        speed = min(float(speed), self.max_speed)
        fac = self.dynamics_factor
        target = np.array([x, y, z])
        try:
            error = self._error_state()
            if error is not None:
                self._fault = error
                raise BackendError(f"franky move refused: {error}; an operator reset "
                                   "(recover()) is needed")
            state = self.robot.state
            start = np.asarray(state.O_T_EE_c.matrix)
            d = start[:3, :3].T @ (target - start[:3, 3])        # in franky's planning frame
            limit = self.robot.translation_velocity_limit
            limit.set(min(per_axis_speed(d, speed) / fac, limit.max))
            # Of the two hands closing along yaw, the one nearer the last commanded: a lift
            # re-commanding a read-back yaw near 0 must not turn the wrist half a turn.
            last = getattr(self, "_hand_rotation", None)
            rotation = float(hand_rotation(yaw)) if last is None else \
                nearest_hand_rotation(yaw, last)
            self._hand_rotation = rotation
            motion = f.CartesianMotion(f.Affine([x, y, z], quaternion_of_hand_rotation(rotation)),
                                       relative_dynamics_factor=f.RelativeDynamicsFactor(
                                           fac, fac, fac))
            contact = []
            if guarded:
                f0 = float(state.O_F_ext_hat_K[2])
                df = f.Measure.FORCE_Z - f0
                th = self.descent_contact_force
                # Back off straight up (-z of the downward hand) from where the descent is.
                backoff = f.CartesianMotion(f.Affine([0.0, 0.0, -CONTACT_BACKOFF]),
                                            f.ReferenceType.Relative,
                                            relative_dynamics_factor=f.RelativeDynamicsFactor(
                                                fac, fac, fac))
                reaction = f.Reaction((df > th) | (df < -th), backoff)
                reaction.register_callback(
                    lambda st, rel, abs_: contact.append(float(st.O_F_ext_hat_K[2]) - f0))
                motion.add_reaction(reaction)
            self._run_arm(motion, gen0)
            reached = np.asarray(self.robot.current_pose.end_effector_pose.translation)
        except BackendError:
            raise
        except Exception as exc:
            if self._stop_gen != gen0:
                self._note_network(exc)
                raise BackendError(f"franky move stopped by stop(): {type(exc).__name__}: {exc}",
                                   franky_type=type(exc).__name__, franky_message=str(exc),
                                   stopped=True) from exc
            raise self._latch("franky move failed", exc) from exc
        miss = float(np.linalg.norm(reached - target))
        if miss > TARGET_TOLERANCE:
            if self._stop_gen != gen0:
                raise BackendError("franky move stopped by stop()", stopped=True)
            if guarded:
                if not contact:              # the reaction callback may run a little later
                    time.sleep(0.1)
                fz = f"{abs(contact[0]):.1f} N" if contact else "(reaction)"
                raise BackendError(f"descent stopped by contact: |dF_z| {fz} > "
                                   f"{self.descent_contact_force:.1f} N at z={reached[2]:.4f} m "
                                   f"(target z={z:.4f} m)", contact=True,
                                   pose=[*map(float, reached), yaw])
            raise BackendError(f"franky move ended {miss * 1000:.1f} mm from its target")

    def _run_arm(self, motion, gen0):
        with self._stop_lock:
            self._arm_busy = True
        try:
            if self._stop_gen != gen0:
                raise BackendError("franky move stopped by stop() before it started",
                                   stopped=True)
            self.robot.move(motion, asynchronous=True)
            last_stop = None
            while not self.robot.join_motion(0.02):
                # A stop() that raced with the start of the motion: stop again until it ends.
                if self._stop_gen != gen0 and (last_stop is None
                                               or time.monotonic() - last_stop > 0.05):
                    self.robot.stop()
                    last_stop = time.monotonic()
        finally:
            with self._stop_lock:
                self._arm_busy = False

    def _fingers(self, width, speed, gen0):
        if not (math.isfinite(width) and 0.0 <= width <= self.max_opening + 1e-9):
            raise BackendError(f"set_width: width {width!r} m outside [0, max_opening="
                               f"{self.max_opening}]")
        if not (math.isfinite(speed) and speed > 0):
            raise BackendError(f"set_width needs a positive speed (m/s), got {speed!r}")
        self._require_connection("set_width")
        speed = min(float(speed), self.max_gripper_speed)
        target = float(width)
        if self.gripper_max_width is not None:
            target = min(target, self.gripper_max_width)    # "fully open" on this gripper
        try:
            start = float(self.gripper.width)
        except Exception as exc:
            self._note_network(exc)
            raise _franky_error("franky set_width failed", exc) from exc
        what = "squeeze" if target < start - WIDTH_TOLERANCE else "open"
        if what == "squeeze":           # closing on the clay needs a robot without errors
            self._require_no_fault("squeeze")
        try:
            ok = self._run_gripper(target, speed, gen0, start)
            reached = float(self.gripper.width)
        except BackendError:
            raise
        except Exception as exc:
            self._note_network(exc)
            raise _franky_error(f"franky {what} failed", exc) from exc
        if not ok or abs(reached - target) > WIDTH_TOLERANCE:
            why = "Gripper.move returned false" if not ok else "width not reached"
            raise BackendError(f"{what} failed ({why}): width {reached * 1000:.1f} mm, "
                               f"commanded {target * 1000:.1f} mm", width=reached)

    def _run_gripper(self, width, speed, gen0, start) -> bool:
        if self._stop_gen != gen0:
            raise BackendError("gripper motion stopped by stop() before it started",
                               stopped=True, width=start)
        result = {}
        gripper = self.gripper

        def run():
            try:
                result["ok"] = bool(gripper.move(width, speed))
            except Exception as exc:        # handed to the command thread
                result["exc"] = exc

        worker = threading.Thread(target=run, name="franky-gripper-move", daemon=True)
        worker.start()
        deadline = time.monotonic() + 10.0 + 2.0 * abs(width - start) / speed
        stopped_at = None
        while worker.is_alive():
            worker.join(0.02)
            now = time.monotonic()
            if stopped_at is None and self._stop_gen != gen0:
                stopped_at = now
            if stopped_at is not None and now - stopped_at > GRIPPER_STOP_WAIT:
                break            # a stopped move that never answers (franky-sim does that)
            if now > deadline:
                raise BackendError(f"gripper move to {width * 1000:.1f} mm timed out")
        if stopped_at is not None or self._stop_gen != gen0:
            w = float(self.gripper.width)
            raise BackendError(f"gripper motion stopped by stop() at width {w * 1000:.1f} mm",
                               stopped=True, width=w)
        if "exc" in result:
            raise result["exc"]
        return result["ok"]


def backend_for_cell(cell, robot_ip: str, **options) -> FrankyBackend:
    """The backend for a cell config: its speeds, opening, fingertip frame and z floor."""
    w, g = cell.workspace, cell.gripper
    return FrankyBackend(robot_ip, max_speed=w.max_speed, max_gripper_speed=w.max_gripper_speed,
                         max_opening=g.max_opening, tcp_from_flange=g.tcp_from_flange,
                         z_floor=cell.z_floor, **options)


FrankyBackend.for_cell = staticmethod(backend_for_cell)
