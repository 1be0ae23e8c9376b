"""Control: who drives the robot — the modes, their transitions as a table, and the Arbiter.

:class:`Arbiter` is the one place that decides what the next DRIVE says.  Its rules
(docs/perception-control.md, "Modes and takeover"):

* **The modes and their transitions are data**: :data:`TRANSITIONS` maps (mode, trigger) to
  the next mode, :data:`REFUSED` says which requests a mode refuses and why; a pair in
  neither leaves the mode as it is.  Every transition is an event with a reason.
* **E-stop wins over everything** and stays latched until the operator resets it, which leads
  to IDLE — never straight back into motion.  While latched the output is 0 at once.
* **Only an operator act takes over**: a key press, a button, a stick leaving its dead-zone
  (:meth:`Arbiter.take_manual`).  A setpoint (:meth:`Arbiter.manual_setpoint`) — the drive
  panel's keep-alive, one still in flight — only steers while in MANUAL and never changes the
  mode, so a mode the operator asks for holds.
* **Stale manual input** — no setpoint for ``manual_timeout_s`` — stops the robot in MANUAL.
* **Limits apply in every mode** (the robot profile's): targets are clamped, then slewed by the
  acceleration limits (braking may be harder than speeding up).
* **No lurch after a gap**: when the commands stopped for a while (a stalled gateway, a
  suspended process), the output restarts from what the robot reports it is doing — standstill
  once its DRIVE watchdog has run out — never from the stale last command; a gap the robot's
  watchdog noticed, and the robot's own watchdog and link-lost reports, put AUTO and MANUAL
  back to IDLE: the operator has to ask again.
* **AUTO that gets nowhere is STUCK** (:mod:`backend.progress`): the robot holds still and says
  why until the operator acts.
"""
from __future__ import annotations

import collections
import enum
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

from backend.avoidance import AutoParams, AvoidancePolicy
from backend.board import DRIVE_TIMEOUT_S
from backend.observers import Caller
from backend.perception import PerceptionResult
from backend.progress import ProgressWatch

__all__ = ["Mode", "Trigger", "TRANSITIONS", "REFUSED", "WIRE_MODE", "DriveCommand", "Limits",
           "Arbiter", "AutoParams", "AvoidancePolicy", "COMMAND_GAP_S", "ROBOT_DRIVE_TIMEOUT_S"]


class Mode(enum.Enum):
    """Who commands the motors.  The value is the name (contract with the GUI)."""

    IDLE = "IDLE"
    AUTO = "AUTO"
    MANUAL = "MANUAL"
    # AUTO gave up (no progress, or stalled): holding still until the operator acts
    STUCK = "STUCK"
    ESTOP = "ESTOP"


class Trigger(enum.Enum):
    """What can change the mode: the operator's requests, then what the system observes."""

    TAKE_MANUAL = "take manual"       # button, M, a drive key pressed, a stick leaving rest
    ENGAGE_AUTO = "engage AUTO"
    STOP = "stop"
    ESTOP = "e-stop"
    RESET_ESTOP = "reset e-stop"
    LINK_LOST = "link lost"           # the gateway lost the robot (or it went silent)
    ROBOT_STOPPED = "robot stopped"   # the robot reports its DRIVE watchdog or gateway-link loss
    COMMAND_GAP = "command gap"       # no command went out for longer than the robot's watchdog
    GOAL_REACHED = "goal reached"
    STUCK = "stuck"


M, T = Mode, Trigger
_DRIVING = (M.AUTO, M.MANUAL)
_NOT_LATCHED = (M.IDLE, M.AUTO, M.MANUAL, M.STUCK)

#: (mode, trigger) → next mode.  A pair not here and not in REFUSED changes nothing.
TRANSITIONS: dict[tuple[Mode, Trigger], Mode] = {
    **{(m, T.TAKE_MANUAL): M.MANUAL for m in _NOT_LATCHED},
    **{(m, T.ENGAGE_AUTO): M.AUTO for m in _NOT_LATCHED},
    **{(m, T.STOP): M.IDLE for m in _NOT_LATCHED},
    **{(m, T.ESTOP): M.ESTOP for m in Mode},
    (M.ESTOP, T.RESET_ESTOP): M.IDLE,
    **{(m, T.LINK_LOST): M.IDLE for m in _DRIVING},
    **{(m, T.ROBOT_STOPPED): M.IDLE for m in _DRIVING},
    **{(m, T.COMMAND_GAP): M.IDLE for m in _DRIVING},
    (M.AUTO, T.GOAL_REACHED): M.IDLE,
    (M.AUTO, T.STUCK): M.STUCK,
}

#: (mode, trigger) → why the request is refused (an event says so; the request returns False).
REFUSED: dict[tuple[Mode, Trigger], str] = {
    (M.ESTOP, T.TAKE_MANUAL): "e-stop latched (reset it first)",
    (M.ESTOP, T.ENGAGE_AUTO): "e-stop latched (reset it first)",
    (M.ESTOP, T.STOP): "e-stop latched (reset it first)",
}
del M, T

#: DRIVE's `mode` byte for each mode (docs/protocol.md 0x41: 0 idle, 1 auto, 2 manual).
WIRE_MODE = {Mode.IDLE: 0, Mode.AUTO: 1, Mode.MANUAL: 2, Mode.STUCK: 0, Mode.ESTOP: 0}

COMMAND_GAP_S = 0.15
"""Commands further apart than this (three DRIVE periods) are a gap: the output restarts from
the robot's reported motion instead of the last command."""
ROBOT_DRIVE_TIMEOUT_S = DRIVE_TIMEOUT_S
"""The robot's DRIVE watchdog (docs/protocol.md): after this long without a DRIVE it has
stopped its motors, so a gap this long restarts from standstill and ends AUTO / MANUAL."""
ROBOT_MOTION_FRESH_S = 0.3
"""The robot's reported motion (odometry) counts as its state for this long."""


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
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"Limits.{name} must be a number > 0, got {value!r}")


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
            refused requests, blocked), "error" for a gap the robot's watchdog noticed.
            Called with the arbiter's lock released.
    """

    def __init__(self, limits: Limits | None = None, auto: AutoParams | None = None,
                 manual_timeout_s: float = 0.5, listener: Listener | None = None):
        self.limits = limits or Limits()
        self.speed_cap_mm_s = math.inf   # the operator's speed limit, under the profile's
        self.policy = AvoidancePolicy(auto)
        self.manual_timeout_s = manual_timeout_s
        self.listeners: Caller[[float, str, str, dict]] = Caller()
        if listener is not None:
            self.listeners.add(listener)
        self._lock = threading.RLock()
        self._mode = Mode.IDLE
        self._setpoint = (0.0, 0.0)
        self._setpoint_t = -math.inf
        self._stale_reported = False
        self._perception_stale_reported = False
        self._last_note = ""
        self._speed = 0.0  # output after limits, mm/s
        self._turn = 0.0  # mrad/s
        self._last_t: float | None = None
        self._robot_motion: tuple[float, float, float] | None = None  # t, mm/s, mrad/s (reported)
        self._progress = self._new_progress_watch()
        self._pending: list[tuple[float, str, str, dict]] = []
        self.transitions: collections.deque[dict] = collections.deque(maxlen=1000)
        self.last_command = DriveCommand(0, 0, Mode.IDLE)

    def _new_progress_watch(self) -> ProgressWatch:
        a = self.policy.params
        return ProgressWatch(a.stuck_after_s, a.stall_window_s)

    # -- events --------------------------------------------------------------------------------
    def subscribe(self, listener: Listener) -> Callable[[], None]:
        """Call ``listener(t, kind, text, data)`` for every event; returns its remover."""
        return self.listeners.add(listener)

    def _emit(self, t: float, kind: str, text: str, data: dict) -> None:
        self._pending.append((t, kind, text, data))

    def _flush(self) -> None:
        """Deliver queued events outside the lock (a listener may call back into us)."""
        with self._lock:
            pending, self._pending = self._pending, []
        for event in pending:
            self.listeners.call(*event)

    def _fire(self, now: float, trigger: Trigger, reason: str) -> bool:
        """Look (mode, trigger) up in the tables and act: True if the trigger was taken (also
        when it leaves the mode as it is), False if refused.  Call with the lock held."""
        old = self._mode
        refusal = REFUSED.get((old, trigger))
        if refusal is not None:
            self._emit(now, "control", f"{trigger.value} refused: {refusal}",
                       {"request": trigger.value, "mode": old.value})
            return False
        new = TRANSITIONS.get((old, trigger), old)
        if new is old:
            return (old, trigger) in TRANSITIONS
        self._mode = new
        self._entered(now, old, new)
        data = {"from": old.value, "to": new.value, "reason": reason, "t": float(now),
                "trigger": trigger.value}
        self.transitions.append(data)
        self._emit(now, "mode", f"{old.value} → {new.value}: {reason}", data)
        return True

    def _entered(self, now: float, old: Mode, new: Mode) -> None:
        """What entering a mode resets."""
        if new is Mode.MANUAL:
            # hold still until the first setpoint
            self._setpoint, self._setpoint_t = (0.0, 0.0), now
            self._stale_reported = False
        elif new is Mode.AUTO:
            self.policy.reset()
            self._progress.reset()
            self._perception_stale_reported = False
        elif new is Mode.ESTOP:
            self._speed = self._turn = 0.0
            self._setpoint = (0.0, 0.0)

    def _request(self, now: float, trigger: Trigger, reason: str) -> bool:
        with self._lock:
            ok = self._fire(now, trigger, reason)
        self._flush()
        return ok

    # -- requests (any thread) -----------------------------------------------------------------
    @property
    def mode(self) -> Mode:
        return self._mode

    def take_manual(self, now: float, reason: str | None = None) -> bool:
        """The operator takes over (button, M, a key press, a stick leaving rest): MANUAL,
        holding still until the first setpoint.  Refused during e-stop."""
        with self._lock:
            ok = self._fire(
                now, Trigger.TAKE_MANUAL, reason or f"operator took over from {self._mode.value}"
            )
        self._flush()
        return ok

    def manual_setpoint(self, speed_mm_s: float, turn_mrad_s: float, now: float) -> bool:
        """The operator's current setpoint.  It steers only in MANUAL and never changes the
        mode (taking over is :meth:`take_manual`'s); False where it was not used."""
        with self._lock:
            if not (math.isfinite(speed_mm_s) and math.isfinite(turn_mrad_s)):
                self._emit(now, "control", f"manual setpoint ignored: not a number "
                           f"({speed_mm_s!r}, {turn_mrad_s!r})", {"request": "manual setpoint"})
                ok = False
            elif self._mode is not Mode.MANUAL:
                ok = False
            else:
                lim = self.limits
                self._setpoint = (
                    _clamp(speed_mm_s, self._max_speed()),
                    _clamp(turn_mrad_s, lim.max_turn_mrad_s),
                )
                self._setpoint_t = now
                if self._stale_reported:
                    self._emit(now, "control", "manual input resumed", {})
                self._stale_reported = False
                ok = True
        self._flush()
        return ok

    def engage_auto(self, now: float, reason: str = "operator engaged AUTO") -> bool:
        """Switch to AUTO (from IDLE, MANUAL or STUCK).  Refused during e-stop."""
        return self._request(now, Trigger.ENGAGE_AUTO, reason)

    def stop(self, now: float, reason: str = "operator stop") -> bool:
        """Controlled stop → IDLE (braking within the limits).  Refused during e-stop."""
        return self._request(now, Trigger.STOP, reason)

    def estop(self, now: float, reason: str = "operator") -> None:
        """Latch the e-stop: output 0 at once, everything refused until :meth:`reset_estop`."""
        self._request(now, Trigger.ESTOP, f"e-stop: {reason}")

    def reset_estop(self, now: float, reason: str = "operator reset the e-stop") -> bool:
        """Release a latched e-stop → IDLE.  False if it was not latched."""
        with self._lock:
            ok = self._mode is Mode.ESTOP and self._fire(now, Trigger.RESET_ESTOP, reason)
        self._flush()
        return ok

    def link_lost(self, now: float, detail: str = "link lost") -> None:
        """The robot's link is down or silent: AUTO and MANUAL fall back to IDLE, so nothing
        resumes motion by itself when it comes back.  A latched e-stop stays latched."""
        with self._lock:
            self._fire(now, Trigger.LINK_LOST, detail)
            self._robot_motion = None
        self._flush()

    def robot_stopped(self, now: float, detail: str) -> None:
        """The robot says it stopped on its own (DRIVE watchdog, gateway link lost): its motors
        are at rest, and AUTO / MANUAL end — the operator has to ask again."""
        with self._lock:
            self._fire(now, Trigger.ROBOT_STOPPED, detail)
            self._robot_motion = (now, 0.0, 0.0)
            self._speed = self._turn = 0.0
        self._flush()

    def robot_motion(self, now: float, speed_mm_s: float, turn_mrad_s: float) -> None:
        """What the robot reports it is doing (from odometry): where a gap restarts from."""
        if math.isfinite(speed_mm_s) and math.isfinite(turn_mrad_s):
            self._robot_motion = (now, float(speed_mm_s), float(turn_mrad_s))

    def set_limits(self, max_speed_mm_s: float | None = None, max_accel_mm_s2: float | None = None,
                   **others: float) -> Limits:
        """Change limits (any :class:`Limits` field by keyword); returns the new limits."""
        changes = dict(others)
        if max_speed_mm_s is not None:
            changes["max_speed_mm_s"] = max_speed_mm_s
        if max_accel_mm_s2 is not None:
            changes["max_accel_mm_s2"] = max_accel_mm_s2
        with self._lock:
            self.limits = Limits(
                **{**self.limits.__dict__, **{k: float(v) for k, v in changes.items()}}
            )
            return self.limits

    def set_speed_cap(self, max_speed_mm_s: float) -> None:
        """The operator's speed limit (the drive panel's slider): it can lower the profile's
        ``max_speed_mm_s``, never raise it (that stays the profile's)."""
        if not (math.isfinite(max_speed_mm_s) and max_speed_mm_s > 0):
            raise ValueError(f"speed cap must be a number > 0 mm/s, got {max_speed_mm_s!r}")
        self.speed_cap_mm_s = float(max_speed_mm_s)

    def _max_speed(self) -> float:
        return min(self.limits.max_speed_mm_s, self.speed_cap_mm_s)

    def set_auto(self, **changes) -> AutoParams:
        """Change AUTO parameters by keyword (e.g. ``goal_xy=(4.0, 0.0)``); resets the policy."""
        with self._lock:
            params = AutoParams(**{**self.policy.params.__dict__, **changes})
            self.policy = AvoidancePolicy(params)
            self._progress = self._new_progress_watch()
            return params

    # -- the command (link thread, every period) ------------------------------------------------
    def command(self, now: float, perception: PerceptionResult | None = None) -> DriveCommand:
        """The DRIVE for this period, after arbitration and limits."""
        with self._lock:
            dt = self._gap(now)
            target, note = self._target(now, perception)
            if self._mode is Mode.ESTOP:
                self._speed = self._turn = 0.0
            else:
                lim = self.limits
                speed = _clamp(target[0], self._max_speed())
                turn = _clamp(target[1], lim.max_turn_mrad_s)
                braking = speed * self._speed < 0 or abs(speed) < abs(self._speed)
                rate = lim.max_decel_mm_s2 if braking else lim.max_accel_mm_s2
                self._speed += _clamp(speed - self._speed, rate * dt)
                self._turn += _clamp(turn - self._turn, lim.max_turn_accel_mrad_s2 * dt)
            cmd = DriveCommand(int(round(self._speed)), int(round(self._turn)), self._mode, note)
            self.last_command = cmd
            if note.startswith("blocked") and not self._last_note.startswith("blocked"):
                self._emit(now, "control", f"AUTO {note}", {"note": note})
            self._last_note = note
        self._flush()
        return cmd

    def _gap(self, now: float) -> float:
        """The slew step for this period; after a gap, restart from the robot's state."""
        last, self._last_t = self._last_t, now
        if last is None:
            return 0.05
        gap = now - last
        if gap <= COMMAND_GAP_S:
            return min(max(gap, 0.0), 0.1)
        reported = self._robot_motion
        if (
            gap >= ROBOT_DRIVE_TIMEOUT_S
            or reported is None
            or now - reported[0] > ROBOT_MOTION_FRESH_S + gap
        ):
            # the robot's watchdog has stopped it (or we do not know)
            self._speed = self._turn = 0.0
        else:
            self._speed, self._turn = reported[1], reported[2]
        if gap >= ROBOT_DRIVE_TIMEOUT_S and self._mode in (Mode.AUTO, Mode.MANUAL):
            self._emit(
                now,
                "error",
                f"no command for {gap:.1f} s (the gateway stalled): the robot's "
                f"watchdog stopped it; {self._mode.value} needs the operator again",
                {"gap_s": gap},
            )
            self._fire(now, Trigger.COMMAND_GAP, f"no command for {gap:.1f} s")
        return 0.05

    def _target(
        self, now: float, perception: PerceptionResult | None
    ) -> tuple[tuple[float, float], str]:
        mode = self._mode
        if mode is Mode.ESTOP:
            return (0.0, 0.0), "e-stop latched"
        if mode is Mode.IDLE:
            return (0.0, 0.0), "idle"
        if mode is Mode.STUCK:
            return (0.0, 0.0), "stuck: holding still"
        if mode is Mode.MANUAL:
            if now - self._setpoint_t > self.manual_timeout_s:
                if not self._stale_reported:
                    self._stale_reported = True
                    self._emit(
                        now,
                        "control",
                        f"manual input stale (none for {self.manual_timeout_s * 1000:.0f} ms): "
                        "stopping",
                        {"age_s": float(now - self._setpoint_t)},
                    )
                return (0.0, 0.0), "manual input stale: stopped"
            return self._setpoint, "manual"
        # AUTO
        timeout = self.policy.params.perception_timeout_s
        if (
            perception is None
            or now - perception.t > timeout
            or now - perception.newest_t > timeout
        ):
            if not self._perception_stale_reported:
                self._perception_stale_reported = True
                self._emit(now, "control", "AUTO holding: no fresh perception or sensor data", {})
            return (0.0, 0.0), "waiting for perception"
        self._perception_stale_reported = False
        policy = self.policy
        if policy.goal_reached(perception.pose):
            self._fire(now, Trigger.GOAL_REACHED, "goal reached")
            return (0.0, 0.0), "goal reached"
        stuck = self._progress.update(now, perception.pose, self._speed, self._turn,
                                      policy.goal_distance(perception.pose))
        if stuck is not None:
            self._fire(now, Trigger.STUCK, stuck)
            return (0.0, 0.0), f"stuck: {stuck}"
        speed, turn, note = policy.decide(perception)
        return (speed, turn), note


def _clamp(value: float, limit: float) -> float:
    return max(-limit, min(limit, float(value)))
