"""Control: who drives the robot (modes and takeover arbitration) and the AUTO avoidance policy.

:class:`Arbiter` is the one place that decides what the next DRIVE says.  Its rules
(docs/perception-control.md):

* **E-stop wins over everything** and stays latched until :meth:`Arbiter.reset_estop`, which
  leads to IDLE — never straight back into motion.  While latched the output is 0 at once
  (no ramp) and every other request is refused.
* **Manual input wins over AUTO the moment it arrives**: :meth:`Arbiter.manual_setpoint`
  switches to MANUAL in the same call, so the very next command carries it.
* **Leaving MANUAL needs an explicit action** (:meth:`~Arbiter.engage_auto`,
  :meth:`~Arbiter.stop`, :meth:`~Arbiter.estop`).  Stale manual input — no setpoint for
  ``manual_timeout_s`` (500 ms) — brings the robot to a stop and keeps it in MANUAL.
* **Limits apply in every mode**: targets are clamped to the speed and turn limits, then
  slewed by the acceleration limits (braking may be harder than speeding up).
* **Every mode transition is an event** with a reason: ``listener(t, "mode", text, data)``.

The AUTO policy (:class:`AvoidancePolicy`) is a reactive, arc-based cousin of the vector field
histogram: it scores a fan of constant-curvature arcs by free travel (from the perception's
occupied columns), agreement with the goal direction and smoothness, slows down as the free
travel shrinks, stops at a safety distance and then turns on the spot toward the freer side.
"""
from __future__ import annotations

import collections
import enum
import math
import threading
from dataclasses import dataclass
from typing import Callable

import numpy as np

from backend.perception import PerceptionResult


class Mode(enum.Enum):
    """Who commands the motors.  The value is the name (contract with the GUI)."""

    IDLE = "IDLE"
    AUTO = "AUTO"
    MANUAL = "MANUAL"
    ESTOP = "ESTOP"


#: DRIVE's `mode` byte for each mode (docs/protocol.md 0x41: 0 idle, 1 auto, 2 manual).
WIRE_MODE = {Mode.IDLE: 0, Mode.AUTO: 1, Mode.MANUAL: 2, Mode.ESTOP: 0}


@dataclass(frozen=True)
class DriveCommand:
    """One DRIVE as the arbiter wants it sent.  ``note`` says why (for the terminal)."""

    speed_mm_s: int
    turn_mrad_s: int
    mode: Mode
    note: str = ""

    @property
    def is_stop(self) -> bool:
        return self.speed_mm_s == 0 and self.turn_mrad_s == 0


@dataclass(frozen=True)
class Limits:
    """Limits applied to every command in every mode (the robot clamps to 500 mm/s, 2 rad/s).

    max_accel_mm_s2 applies when speeding up, max_decel_mm_s2 when slowing down (a robot may
    brake harder than it accelerates); turn rate has one slew limit.
    """

    max_speed_mm_s: float = 300.0
    max_accel_mm_s2: float = 600.0
    max_decel_mm_s2: float = 1200.0
    max_turn_mrad_s: float = 1500.0
    max_turn_accel_mrad_s2: float = 6000.0

    def __post_init__(self):
        for name, value in self.__dict__.items():
            if not value > 0:
                raise ValueError(f"Limits.{name} must be > 0, got {value}")


@dataclass(frozen=True)
class AutoParams:
    """The AUTO policy's parameters (defaults fit the demo robot and room).

    Goal: follow ``goal_heading_rad`` (odometry frame; 0 = cross the room along +x), or reach
    ``goal_xy`` (odometry frame) within ``goal_tolerance_m`` and then stop (→ IDLE).
    Speed: ``cruise_speed_mm_s`` while the chosen arc is free for ``slow_distance_m``, scaled
    down linearly to ``min_speed_mm_s`` at ``stop_distance_m``; below the stop distance the
    robot stops and turns on the spot (``spin_turn_mrad_s``) toward the freer side — the side
    with less obstacle density within ``side_density_radius_m``, each occupied column weighted
    by (radius − its distance) — until an arc is free for ``stop_distance_m + resume_margin_m``.
    Too close to turn on the spot, it backs out straight at ``reverse_speed_mm_s`` while the way
    behind is free for ``reverse_free_m``; otherwise it holds still.
    Arcs: ``n_arcs`` curvatures in ±``max_curvature`` (rad/m; 2.5 = 0.4 m radius), each as
    free as the least free of it and its two neighbours in the fan, scored by
    ``w_free``·free/lookahead − ``w_goal``·|heading error after probe_m|/π −
    ``w_smooth``·|change of curvature|/(2·max).  A goal more than ``spin_to_goal_rad`` off
    the nose is turned toward on the spot.
    Safety: a perception update, or sensor data behind it, older than ``perception_timeout_s``
    stops the robot (AUTO never drives blind on a store that stopped filling).
    """

    goal_heading_rad: float = 0.0
    goal_xy: tuple[float, float] | None = None
    goal_tolerance_m: float = 0.25
    cruise_speed_mm_s: float = 250.0
    min_speed_mm_s: float = 60.0
    stop_distance_m: float = 0.20
    slow_distance_m: float = 0.90
    resume_margin_m: float = 0.15
    spin_turn_mrad_s: float = 900.0
    max_curvature: float = 2.5
    n_arcs: int = 21
    probe_m: float = 0.8
    w_free: float = 1.0
    w_goal: float = 0.8
    w_smooth: float = 0.15
    spin_to_goal_rad: float = 1.75
    side_density_radius_m: float = 1.5
    reverse_speed_mm_s: float = 80.0
    reverse_free_m: float = 0.25
    perception_timeout_s: float = 0.6


def _wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


class AvoidancePolicy:
    """Reactive avoidance (AUTO): one decision per command period from the latest perception.

    Stateful only for smoothness and hysteresis: the previous curvature, and while blocked the
    direction of the spin.
    """

    def __init__(self, params: AutoParams | None = None):
        self.params = params or AutoParams()
        self._curvature = 0.0
        self._spin_dir = 0  # 0: not blocked; ±1: turning on the spot that way
        self._backed_out = False  # backed out of a tight spot since the last free arc

    def reset(self) -> None:
        self._curvature = 0.0
        self._spin_dir = 0
        self._backed_out = False

    def goal_reached(self, pose) -> bool:
        goal = self.params.goal_xy
        return goal is not None and math.hypot(goal[0] - pose[0], goal[1] - pose[1]) <= self.params.goal_tolerance_m

    def goal_bearing(self, pose) -> float:
        """Direction of the goal in the robot frame (rad, + left)."""
        x, y, heading = pose
        goal = self.params.goal_xy
        absolute = self.params.goal_heading_rad if goal is None else math.atan2(goal[1] - y, goal[0] - x)
        return float(_wrap(absolute - heading))

    def decide(self, perception: PerceptionResult) -> tuple[float, float, str]:
        """(speed mm/s, turn mrad/s, note) for the next period."""
        a = self.params
        bearing = self.goal_bearing(perception.pose)
        curvatures = np.linspace(-a.max_curvature, a.max_curvature, a.n_arcs)
        look = perception.params.lookahead_m
        free = np.minimum(perception.path_clearance(curvatures), look)
        # An arc is only as free as its neighbours in the fan (the VFH's valley smoothing):
        # the motion lags the choice by the turn-rate slew, and obstacles fall between arcs.
        free = np.minimum(free, np.minimum(np.r_[free[0], free[:-1]], np.r_[free[1:], free[-1]]))

        # Hysteresis: once blocked, go on only along a clearly free arc; after backing out of a
        # tight spot, only along an arc free for the whole slow-down zone (no shuttling).
        threshold = (a.slow_distance_m if self._backed_out else
                     a.stop_distance_m + (a.resume_margin_m if self._spin_dir else 0.0))
        usable = free > threshold
        if abs(bearing) > a.spin_to_goal_rad and perception.spin_clear():
            self._spin_dir = 0
            return 0.0, math.copysign(a.spin_turn_mrad_s, bearing), "turning toward the goal"
        if not usable.any():
            return self._blocked(perception, bearing)
        self._spin_dir = 0
        self._backed_out = False

        heading_error = np.abs(_wrap(curvatures * a.probe_m - bearing))
        score = (a.w_free * free / look - a.w_goal * heading_error / np.pi
                 - a.w_smooth * np.abs(curvatures - self._curvature) / (2 * a.max_curvature))
        score = np.where(usable, score, -np.inf)
        best = int(np.argmax(score))
        k, room = float(curvatures[best]), float(free[best])
        self._curvature = k

        ramp = (room - a.stop_distance_m) / max(a.slow_distance_m - a.stop_distance_m, 1e-6)
        speed = a.min_speed_mm_s + (a.cruise_speed_mm_s - a.min_speed_mm_s) * min(max(ramp, 0.0), 1.0)
        speed *= 1.0 - 0.4 * abs(k) / a.max_curvature  # slower in tight turns
        note = "cruising" if ramp >= 1.0 else f"slowing: {room:.2f} m free"
        return speed, speed * k, note  # mm/s × rad/m = mrad/s

    def _blocked(self, perception, bearing) -> tuple[float, float, str]:
        a = self.params
        if not self._spin_dir:
            # Vector-field-histogram style: obstacle density on each side, nearer counts more.
            xy = perception.blocking_xy
            reach = a.side_density_radius_m
            weight = np.maximum(reach - np.hypot(xy[:, 0], xy[:, 1]), 0.0)
            left, right = weight[xy[:, 1] > 0].sum(), weight[xy[:, 1] < 0].sum()
            if math.isclose(left, right, rel_tol=0.05, abs_tol=1e-3):
                self._spin_dir = 1 if bearing >= 0 else -1
            else:
                self._spin_dir = 1 if left < right else -1
        if not perception.spin_clear():
            # Too close to turn: back out straight if the way behind is free, else hold.
            if perception.reverse_clearance() > a.reverse_free_m:
                self._backed_out = True
                return -a.reverse_speed_mm_s, 0.0, "blocked: backing out"
            return 0.0, 0.0, "blocked: no room to turn or back out"
        side = "left" if self._spin_dir > 0 else "right"
        return 0.0, self._spin_dir * a.spin_turn_mrad_s, f"blocked: turning {side}"


Listener = Callable[[float, str, str, dict], None]


class Arbiter:
    """Takeover arbitration for one robot; thread-safe (GUI thread requests, link thread
    commands).  All methods take ``now``, link-clock seconds.

    Args:
        limits: speed / acceleration limits (:meth:`set_limits` changes them later).
        auto: parameters of the AUTO policy.
        manual_timeout_s: a MANUAL setpoint older than this is stale → stop.
        listener: called as ``listener(t, kind, text, data)`` for every event — kind "mode"
            for transitions (data: from, to, reason), "control" for notes (stale input,
            refused requests).  Called with the arbiter's lock released.
    """

    def __init__(self, limits: Limits | None = None, auto: AutoParams | None = None,
                 manual_timeout_s: float = 0.5, listener: Listener | None = None):
        self.limits = limits or Limits()
        self.policy = AvoidancePolicy(auto)
        self.manual_timeout_s = manual_timeout_s
        self._listeners: list[Listener] = [listener] if listener else []
        self._lock = threading.RLock()
        self._mode = Mode.IDLE
        self._setpoint = (0.0, 0.0)
        self._setpoint_t = -math.inf
        self._stale_reported = False
        self._perception_stale_reported = False
        self._speed = 0.0  # output after limits, mm/s
        self._turn = 0.0  # mrad/s
        self._last_t: float | None = None
        self._pending: list[tuple[float, str, str, dict]] = []
        self.transitions: collections.deque[dict] = collections.deque(maxlen=1000)
        self.last_command = DriveCommand(0, 0, Mode.IDLE)

    # -- events --------------------------------------------------------------------------------
    def subscribe(self, listener: Listener) -> None:
        self._listeners.append(listener)

    def _emit(self, t: float, kind: str, text: str, data: dict) -> None:
        self._pending.append((t, kind, text, data))

    def _flush(self) -> None:
        """Deliver queued events outside the lock (a listener may call back into us)."""
        with self._lock:
            pending, self._pending = self._pending, []
        for event in pending:
            for fn in list(self._listeners):
                fn(*event)

    def _transition(self, now: float, new: Mode, reason: str) -> None:
        old = self._mode
        if old is new:
            return
        self._mode = new
        data = {"from": old.value, "to": new.value, "reason": reason, "t": float(now)}
        self.transitions.append(data)
        self._emit(now, "mode", f"{old.value} → {new.value}: {reason}", data)

    def _refuse(self, now: float, what: str) -> bool:
        self._emit(now, "control", f"{what} refused: e-stop latched (reset it first)",
                   {"request": what, "mode": self._mode.value})
        return False

    # -- requests (any thread) -----------------------------------------------------------------
    @property
    def mode(self) -> Mode:
        return self._mode

    def take_manual(self, now: float) -> bool:
        """Switch to MANUAL holding still until the first setpoint.  Refused during e-stop."""
        with self._lock:
            if self._mode is Mode.ESTOP:
                ok = self._refuse(now, "manual takeover")
            else:
                if self._mode is not Mode.MANUAL:
                    self._setpoint, self._setpoint_t = (0.0, 0.0), now
                    self._stale_reported = False
                self._transition(now, Mode.MANUAL, f"operator took over from {self._mode.value}")
                ok = True
        self._flush()
        return ok

    def manual_setpoint(self, speed_mm_s: float, turn_mrad_s: float, now: float) -> bool:
        """An operator setpoint; takes over from AUTO or IDLE at once.  Refused during e-stop."""
        with self._lock:
            if self._mode is Mode.ESTOP:
                ok = self._refuse(now, "manual setpoint")
            elif not (math.isfinite(speed_mm_s) and math.isfinite(turn_mrad_s)):
                self._emit(now, "control", f"manual setpoint ignored: not a number "
                           f"({speed_mm_s!r}, {turn_mrad_s!r})", {"request": "manual setpoint"})
                ok = False
            else:
                if self._mode is not Mode.MANUAL:
                    self._transition(now, Mode.MANUAL, f"manual input overrides {self._mode.value}")
                lim = self.limits
                self._setpoint = (_clamp(speed_mm_s, lim.max_speed_mm_s), _clamp(turn_mrad_s, lim.max_turn_mrad_s))
                self._setpoint_t = now
                if self._stale_reported:
                    self._emit(now, "control", "manual input resumed", {})
                self._stale_reported = False
                ok = True
        self._flush()
        return ok

    def engage_auto(self, now: float, reason: str = "operator engaged AUTO") -> bool:
        """Switch to AUTO (from IDLE or MANUAL).  Refused during e-stop."""
        with self._lock:
            if self._mode is Mode.ESTOP:
                ok = self._refuse(now, "AUTO")
            else:
                if self._mode is not Mode.AUTO:
                    self.policy.reset()
                    self._perception_stale_reported = False
                self._transition(now, Mode.AUTO, reason)
                ok = True
        self._flush()
        return ok

    def stop(self, now: float, reason: str = "operator stop") -> bool:
        """Controlled stop → IDLE (braking within the limits).  Refused during e-stop."""
        with self._lock:
            ok = self._refuse(now, "stop") if self._mode is Mode.ESTOP else True
            if ok:
                self._transition(now, Mode.IDLE, reason)
        self._flush()
        return ok

    def estop(self, now: float, reason: str = "operator") -> None:
        """Latch the e-stop: output 0 at once, everything refused until :meth:`reset_estop`."""
        with self._lock:
            self._transition(now, Mode.ESTOP, f"e-stop: {reason}")
            self._speed = self._turn = 0.0
            self._setpoint = (0.0, 0.0)
        self._flush()

    def reset_estop(self, now: float, reason: str = "operator reset the e-stop") -> bool:
        """Release a latched e-stop → IDLE.  False if it was not latched."""
        with self._lock:
            ok = self._mode is Mode.ESTOP
            if ok:
                self._transition(now, Mode.IDLE, reason)
        self._flush()
        return ok

    def link_lost(self, now: float, detail: str = "link lost") -> None:
        """The robot's link is down or silent: AUTO and MANUAL fall back to IDLE, so nothing
        resumes motion by itself when it comes back.  A latched e-stop stays latched."""
        with self._lock:
            if self._mode in (Mode.AUTO, Mode.MANUAL):
                self._transition(now, Mode.IDLE, detail)
        self._flush()

    def set_limits(self, max_speed_mm_s: float | None = None, max_accel_mm_s2: float | None = None,
                   **others: float) -> Limits:
        """Change limits (any :class:`Limits` field by keyword); returns the new limits."""
        changes = dict(others)
        if max_speed_mm_s is not None:
            changes["max_speed_mm_s"] = max_speed_mm_s
        if max_accel_mm_s2 is not None:
            changes["max_accel_mm_s2"] = max_accel_mm_s2
        with self._lock:
            self.limits = Limits(**{**self.limits.__dict__, **{k: float(v) for k, v in changes.items()}})
            return self.limits

    def set_auto(self, **changes) -> AutoParams:
        """Change AUTO parameters by keyword (e.g. ``goal_xy=(4.0, 0.0)``); resets the policy."""
        with self._lock:
            params = AutoParams(**{**self.policy.params.__dict__, **changes})
            self.policy = AvoidancePolicy(params)
            return params

    # -- the command (link thread, every period) ------------------------------------------------
    def command(self, now: float, perception: PerceptionResult | None = None) -> DriveCommand:
        """The DRIVE for this period, after arbitration and limits."""
        with self._lock:
            dt = 0.05 if self._last_t is None else min(max(now - self._last_t, 0.0), 0.1)
            self._last_t = now
            target, note = self._target(now, perception)
            if self._mode is Mode.ESTOP:
                self._speed = self._turn = 0.0
            else:
                lim = self.limits
                speed = _clamp(target[0], lim.max_speed_mm_s)
                turn = _clamp(target[1], lim.max_turn_mrad_s)
                braking = speed * self._speed < 0 or abs(speed) < abs(self._speed)
                rate = lim.max_decel_mm_s2 if braking else lim.max_accel_mm_s2
                self._speed += _clamp(speed - self._speed, rate * dt)
                self._turn += _clamp(turn - self._turn, lim.max_turn_accel_mrad_s2 * dt)
            cmd = DriveCommand(int(round(self._speed)), int(round(self._turn)), self._mode, note)
            self.last_command = cmd
        self._flush()
        return cmd

    def _target(self, now: float, perception: PerceptionResult | None) -> tuple[tuple[float, float], str]:
        mode = self._mode
        if mode is Mode.ESTOP:
            return (0.0, 0.0), "e-stop latched"
        if mode is Mode.IDLE:
            return (0.0, 0.0), "idle"
        if mode is Mode.MANUAL:
            if now - self._setpoint_t > self.manual_timeout_s:
                if not self._stale_reported:
                    self._stale_reported = True
                    self._emit(now, "control",
                               f"manual input stale (none for {self.manual_timeout_s * 1000:.0f} ms): stopping",
                               {"age_s": float(now - self._setpoint_t)})
                return (0.0, 0.0), "manual input stale: stopped"
            return self._setpoint, "manual"
        # AUTO
        timeout = self.policy.params.perception_timeout_s
        if perception is None or now - perception.t > timeout or now - perception.newest_t > timeout:
            if not self._perception_stale_reported:
                self._perception_stale_reported = True
                self._emit(now, "control", "AUTO holding: no fresh perception or sensor data", {})
            return (0.0, 0.0), "waiting for perception"
        self._perception_stale_reported = False
        if self.policy.goal_reached(perception.pose):
            self._transition(now, Mode.IDLE, "goal reached")
            return (0.0, 0.0), "goal reached"
        speed, turn, note = self.policy.decide(perception)
        return (speed, turn), note


def _clamp(value: float, limit: float) -> float:
    return max(-limit, min(limit, float(value)))
