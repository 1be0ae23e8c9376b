"""What the robot reports about itself: pose (ODOMETRY), state bits (HEARTBEAT, TELEMETRY),
its count of our refused frames (LINK_SECURITY) and its errors and boots (ERROR) — with what
each means for the arbiter and the event log."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

from backend import protocol as p
from backend.control import Mode

if TYPE_CHECKING:
    from backend.session.robot import RobotSession


class RobotReports:
    """One robot's latest reports; the handlers run on the link thread, `telemetry`,
    `robot_state` and `robot_link` are read under the session's state lock."""

    def __init__(self, session: RobotSession):
        self._s = session
        self._lock = session._lock
        self.pose = (0.0, 0.0, 0.0)       # x m, y m, heading rad (odometry frame)
        self.telemetry: p.Telemetry | None = None
        self.robot_link: p.LinkSecurity | None = None   # the robot's counts of the downlink
        self.robot_state = 0                             # protocol.State bits
        self._odometry: p.Odometry | None = None   # the previous report: motion between two

    def on_heartbeat(self, m: p.Heartbeat, t: float) -> None:
        self._set_robot_state(m.state, t)

    def on_telemetry(self, m: p.Telemetry, t: float) -> None:
        with self._lock:
            self.telemetry = m
        self._set_robot_state(m.state, t)

    def on_link_security(self, m: p.LinkSecurity, t: float) -> None:
        with self._lock:
            self.robot_link = m

    def on_odometry(self, m: p.Odometry, t: float) -> None:
        self.pose = (m.x_mm / 1000.0, m.y_mm / 1000.0, m.heading_mrad / 1000.0)
        last, self._odometry = self._odometry, m
        if last is None:
            return
        dt_ms = (m.time_ms - last.time_ms) & 0xFFFFFFFF
        if 0 < dt_ms <= 1000:  # the robot's own motion: where the arbiter restarts after a gap
            heading = last.heading_mrad / 1000.0
            forward = ((m.x_mm - last.x_mm) * math.cos(heading)
                       + (m.y_mm - last.y_mm) * math.sin(heading))
            turn = math.remainder((m.heading_mrad - last.heading_mrad) / 1000.0, math.tau) * 1000.0
            self._s.arbiter.robot_motion(t, forward * 1000.0 / dt_ms, turn * 1000.0 / dt_ms)

    def on_error(self, m: p.Error, t: float) -> None:
        s = self._s
        try:
            code = p.ErrorCode(m.code).name
        except ValueError:
            code = f"code {m.code}"
        kind, text = "error", f"robot error {code} (detail {m.detail})"
        if m.code == p.ErrorCode.RESET:   # a boot is news, not an error
            self._on_boot(t)
            kind, text = "info", f"robot booted (MCUSR 0x{m.detail:02x})"
        elif m.code == p.ErrorCode.DRIVE_TIMEOUT:
            # After a stop the terminal stops sending DRIVE and the robot's watchdog releases
            # the motors: normal.  While AUTO or MANUAL was driving, it is a fault.
            driving = s.arbiter.mode in (Mode.AUTO, Mode.MANUAL)
            if driving:
                text = "robot stopped its motors: no DRIVE for 500 ms while driving"
            else:
                kind, text = "info", "robot released its motors (no DRIVE while stopped)"
            s.arbiter.robot_stopped(t, "robot's DRIVE watchdog stopped it")
        if kind == "error":
            s.counters.robot_errors += 1
        s._event(kind, text, code=m.code, detail=m.detail)

    def _on_boot(self, t: float) -> None:
        """The robot (re)booted: its odometry restarts at zero, so points and tracks kept in the
        old odometry frame would land in the wrong place. Start the map afresh."""
        s = self._s
        had_points = len(s.points) > 0
        self.pose = (0.0, 0.0, 0.0)
        s._forget_points()
        if had_points:
            s._event("info", "robot rebooted: odometry restarted, points cleared", t=t)

    def _set_robot_state(self, state: int, t: float) -> None:
        with self._lock:
            old, self.robot_state = self.robot_state, state
        changed = old ^ state
        if not changed:   # the usual case: no IntFlag arithmetic per heartbeat / telemetry
            return
        s = self._s
        if changed & p.State.ESTOP_LATCHED:
            latched = state & p.State.ESTOP_LATCHED
            s._event("mode", "robot e-stop latched" if latched else "robot e-stop released")
            if latched and s.arbiter.mode is not Mode.ESTOP:
                s.arbiter.estop(t, reason="the robot reports its e-stop latched")
        if changed & p.State.LINK_LOST:
            s._event("link", "robot reports: gateway link lost" if state & p.State.LINK_LOST
                     else "robot reports: gateway link back")
            if state & p.State.LINK_LOST:
                s.arbiter.robot_stopped(t, "robot reports the gateway link lost")
