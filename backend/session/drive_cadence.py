"""The command cadence: HEARTBEAT, the 20 Hz DRIVE keep-alive, reacting DRIVEs, ESTOP.

HEARTBEAT goes out every 200 ms. DRIVE comes at 20 Hz from the session's `arbiter`
(`backend.control`, the one place of takeover arbitration) in every mode but IDLE, zero speed
included, and for DRIVE_ZERO_TAIL_S after an IDLE stop — so the robot's own 500 ms watchdog
stops it when the gateway or the link dies. Between two of those ticks, a verdict that makes
the command react — slower, a stop, a new block, a new arc — sends its DRIVE at once, on the
verdict's thread, before the clustering behind the obstacle boxes runs (`react`).
Rate limits: a reaction comes at least one DRIVE frame's time on the wire (at the link's baud)
after the previous DRIVE and DRIVE_REACT_GAP_S after the previous reaction; a keep-alive due
less than DRIVE_REACT_GAP_S after a reaction is left out (the reaction said it). ESTOP goes
out at once on an e-stop and is repeated every ESTOP_REPEAT_S until the robot reports it latched.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

from backend import protocol as p
from backend.control import WIRE_MODE, DriveCommand, Mode
from backend.links import LinkState
from backend.session.timing import TIMER_SLACK_S

if TYPE_CHECKING:
    from backend.session.robot import RobotSession

HEARTBEAT_PERIOD_S = 0.200
DRIVE_PERIOD_S = 0.050          # 20 Hz, inside the protocol's 10–25 Hz
DRIVE_ZERO_TAIL_S = 0.5         # keep sending the stop this long after the setpoint returns to 0
DRIVE_REACT_GAP_S = 0.010       # reacting DRIVEs this far apart, and from the next keep-alive
DRIVE_REACT_TURN_MRAD_S = 50    # a turn this far off the last DRIVE's is a new arc (steering)
ESTOP_REPEAT_S = 0.5            # ESTOP is repeated this often until the robot reports it latched


def _reacts(sent: DriveCommand, new: DriveCommand) -> bool:
    """Does `new` answer a verdict in a way that should not wait for the next tick: slower than
    what the robot was last told, a stop, a new block, or a new arc (steering round something)?
    Speeding up waits for the tick."""
    if new.is_stop:
        return not sent.is_stop
    if abs(new.speed_mm_s) < abs(sent.speed_mm_s):
        return True
    if abs(new.turn_mrad_s - sent.turn_mrad_s) >= DRIVE_REACT_TURN_MRAD_S:
        return True
    return new.note.startswith("blocked") and new.note != sent.note


def _drive_airtime_s(link) -> float:
    """Seconds a DRIVE frame takes on the link's wire at its baud (10 bits a byte); 0 for a
    link without one (simulator, TCP): a reaction never queues behind the previous DRIVE."""
    baud = getattr(link, "baud", None)
    if not isinstance(baud, (int, float)) or baud <= 0:
        return 0.0
    return (p.PLAIN_OVERHEAD + 5) * 10.0 / baud


class DriveCadence:
    """When HEARTBEAT, DRIVE and ESTOP go out for one session; `drive` and `estop` are what
    the GUI reads (under the session's state lock)."""

    def __init__(self, session: RobotSession):
        self._s = session
        self._lock = session._lock
        self.drive = DriveCommand(0, 0, Mode.IDLE)   # the arbiter's last command
        self.estop = False                           # as commanded by this gateway
        self._last_active_drive_t: float | None = None   # last DRIVE sent outside IDLE-at-rest
        self.wire_drive: DriveCommand | None = None      # what the last DRIVE on the wire said
        self._last_drive_sent_t = -math.inf
        self._last_reaction_t = -math.inf
        self._reaction_due: float | None = None          # a rate-limited reaction, link time
        self._airtime_s = _drive_airtime_s(session.link)  # one DRIVE frame on the wire (0: no baud)
        self._estop_sent_t = -math.inf
        self.next_heartbeat_t = 0.0
        self.next_drive_t = 0.0

    def setpoint(self, t: float) -> tuple[int, int, int] | None:
        """The (speed_mm_s, turn_mrad_s, mode) to send at link time t, or None to send nothing
        (see RobotSession.drive_setpoint)."""
        s = self._s
        command = s.arbiter.command(t, s.perception_cadence.result)
        with self._lock:
            self.drive = command
        if command.mode is not Mode.IDLE or not command.is_stop:
            self._last_active_drive_t = t
        elif self._last_active_drive_t is None or t - self._last_active_drive_t > DRIVE_ZERO_TAIL_S:
            self._last_active_drive_t = None
            return None
        return (command.speed_mm_s, command.turn_mrad_s, WIRE_MODE[command.mode])

    def send(self, command: tuple[int, int, int], drive: DriveCommand, t: float) -> None:
        self._s.wire.send(p.Drive(*command))
        self.wire_drive = drive
        self._last_drive_sent_t = t

    def react(self, t: float) -> None:
        """A new verdict: if it makes the command react (slower, a stop, a new block), the
        DRIVE goes out now rather than on the next 20 Hz tick — rate-limited, never on data the
        arbiter finds stale (its gap rule and perception timeout apply to this command too)."""
        s = self._s
        if (s.arbiter.mode is not Mode.AUTO or self.wire_drive is None
                or s._link_state is not LinkState.CONNECTED or s._silent):
            return
        due = max(self._last_drive_sent_t + self._airtime_s,
                  self._last_reaction_t + DRIVE_REACT_GAP_S)
        if t + TIMER_SLACK_S < due:
            self._reaction_due = due    # on_tick sends it then, unless a keep-alive came first
            s._tick_soon()
            return
        self._reaction_due = None
        command = s.drive_setpoint(t)
        with self._lock:
            new = self.drive
        if command is not None and _reacts(self.wire_drive, new):
            s._send_drive(command, new, t)
            self._last_reaction_t = t
            flush = getattr(s.link, "flush_now", None)
            if callable(flush):   # on the link's own thread: out now, not after this update
                flush()

    def tick(self, t: float) -> None:
        """HEARTBEAT (and a repeated ESTOP) and the DRIVE keep-alive or a waiting reaction."""
        s = self._s
        if t + TIMER_SLACK_S >= self.next_heartbeat_t:
            s.wire.send(p.Heartbeat(round(t * 1000) & 0xFFFFFFFF, 0))
            self.next_heartbeat_t = max(self.next_heartbeat_t + HEARTBEAT_PERIOD_S, t)
            self._repeat_estop(t)
        if t + TIMER_SLACK_S >= self.next_drive_t:
            self._reaction_due = None   # this DRIVE carries the newest verdict anyway
            if t - self._last_reaction_t < DRIVE_REACT_GAP_S - TIMER_SLACK_S:
                pass                    # a reaction went out just now: it stands in for this one
            elif (command := s.drive_setpoint(t)) is not None:
                with self._lock:
                    drive = self.drive
                s._send_drive(command, drive, t)
            else:
                self.wire_drive = None
            # asked once a period even when there is nothing to send (IDLE at rest); a mode
            # change resets the timer, so a takeover still goes out on the next tick
            self.next_drive_t = max(self.next_drive_t + DRIVE_PERIOD_S, t)
        elif self._reaction_due is not None and t + TIMER_SLACK_S >= self._reaction_due:
            self.react(t)

    def due(self) -> float:
        """The link time of the next HEARTBEAT, DRIVE or waiting reaction."""
        due = min(self.next_heartbeat_t, self.next_drive_t)
        if self._reaction_due is not None:
            due = min(due, self._reaction_due)
        return due

    def _repeat_estop(self, t: float) -> None:
        """An ESTOP frame may be lost on the wire: repeat it until the robot reports it latched."""
        s = self._s
        if (s.arbiter.mode is Mode.ESTOP and not s.reports.robot_state & p.State.ESTOP_LATCHED
                and t - self._estop_sent_t >= ESTOP_REPEAT_S):
            self._estop_sent_t = t
            s.wire.send(p.EStop(1))

    def on_mode(self, t: float, data: dict) -> None:
        """The arbiter changed mode: ESTOP at once on an e-stop or its release; the new mode
        goes out on the next tick."""
        if data.get("to") == Mode.ESTOP.value:
            with self._lock:
                self.estop = True
                self.drive = DriveCommand(0, 0, Mode.ESTOP, "e-stop latched")
            self._estop_sent_t = t
            self._s.wire.send(p.EStop(1))
        elif data.get("from") == Mode.ESTOP.value:
            with self._lock:
                self.estop = False
            self._s.wire.send(p.EStop(0))
        self.next_drive_t = 0.0
