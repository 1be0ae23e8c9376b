"""The terminal's controller: robots (via the gateway), the selected one, and the commands.

It sits between the backend and the window:

* connecting runs on a short-lived worker thread (opening a port or a TCP socket may block);
  the result comes back through the :class:`~app.bridge.Bridge`;
* every session's events are forwarded to the GUI thread through the bridge;
* the selected robot gets a :class:`~app.frames.FramePump` that builds display frames off the
  GUI thread, through an :class:`~app.scene.SceneGate` (only when there is something new);
* driving and e-stop go only through ``session.arbiter`` (backend.control), stamped with the
  session's link clock;
* with auto-reconnect on, a robot whose link ended by itself (closed, not by the user) is
  re-opened with back-off.  Transport loss (a vanished port) is retried by the link itself.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Protocol

from PySide6 import QtCore

from app.bridge import Bridge
from app.frames import Frame, FramePump, FrameSettings
from app.scene import SceneGate
from backend.gateway import Gateway
from backend.geometry import Mount
from backend.links import LinkError, LinkState
from backend.profile import RobotProfile
from backend.protocol import ScanConfig

if TYPE_CHECKING:
    from backend.session import Session

RECONNECT_DELAYS_S = (1.0, 2.0, 4.0, 8.0)
LINK_CHECK_MS = 500  # how often the terminal looks for links that ended


class RobotGateway(Protocol):
    """Where the terminal opens its robots: backend.gateway.Gateway (in this process),
    backend.process.BackendProcess (in a child process) or backend.fleet.client.FleetClient.
    Its sessions are `backend.session.Session`s: a RobotSession, a RemoteSession or a
    FleetSession (see Robot)."""

    def connect(self, uri: str, *, name: str | None = ..., start: bool = ...,
                **options: Any) -> Session: ...

    def disconnect(self, session: Session) -> None: ...

    @property
    def sessions(self) -> Sequence[Session]: ...

    def close(self) -> None: ...


@dataclass
class Robot:
    """The terminal's record of one connected robot."""

    session: Session  # a RobotSession, a RemoteSession of a BackendProcess, a FleetSession
    uri: str
    options: dict
    user_closed: bool = False

    @property
    def name(self) -> str:
        return self.session.name


class Terminal(QtCore.QObject):
    """Robots and commands; the window observes it through these signals."""

    robots_changed = QtCore.Signal(list, str)  # names, selected name ("" if none)
    frame_ready = QtCore.Signal(object)  # Frame of the selected robot
    robot_event = QtCore.Signal(str, object)  # robot name, backend Event
    message = QtCore.Signal(str, str)  # kind, one line (terminal's own messages)

    def __init__(self, gateway: RobotGateway | None = None, parent=None):
        super().__init__(parent)
        self.gateway: RobotGateway = gateway or Gateway()
        self.bridge = Bridge(self)
        self.robots: dict[str, Robot] = {}
        self.selected: str = ""
        self.auto_reconnect = True
        self.keys = None                 # backend.keystore.KeyStore: paired robots' link keys
        self.refuse_unsecured = False    # robots without a key are refused (docs/security.md)
        self.mount: Mount | None = None  # None: the link's own rig (the simulator's) or the default
        # The robot profile: `profile` (--robot-profile) for every robot; `default_profile`
        # (the settings) for robots whose link does not know its robot (not sim://).
        self.profile: RobotProfile | None = None
        self.default_profile: RobotProfile | None = None
        self._pump: FramePump | None = None
        self._gate: SceneGate | None = None
        self._settings = FrameSettings()
        self._connecting: set[str] = set()
        # Called with each new session before its link starts (a recorder attaches there).
        self.session_hooks: list[Callable[[Session], None]] = []
        self._reconnecting: dict[str, tuple[int, dict]] = {}  # uri → (attempt, link options)
        self._link_watch = QtCore.QTimer(self)
        self._link_watch.setInterval(LINK_CHECK_MS)
        self._link_watch.timeout.connect(self._check_links)
        self._link_watch.start()
        # Frames are drawn from a zero-delay timer, not from the queued signal that brings them:
        # the event loop runs timers only when it has no posted events left, so drawing from a
        # timer puts an idle point (input, other timers) between one frame's repaint and the
        # next frame; drawn straight from the signal, a frame that arrived during a repaint is
        # uploaded and repainted in the same pass, and two repaints (≈ 2 × 40 ms on software
        # GL) block the loop back to back.
        self._pending_frame: Frame | None = None
        self._draw_timer = QtCore.QTimer(self)
        self._draw_timer.setSingleShot(True)
        self._draw_timer.setInterval(0)
        self._draw_timer.timeout.connect(self._draw_pending)
        self.bridge.receive(self.bridge.robot_event, self._on_event)
        self.bridge.receive(self.bridge.frame, self._on_frame)
        self.bridge.receive(self.bridge.connected, self._on_connected)
        self.bridge.receive(self.bridge.connect_failed, self._on_connect_failed)
        self.bridge.receive(self.bridge.message, self.message.emit)

    # -- robots ------------------------------------------------------------------------------
    def connect_robot(self, uri: str, **options) -> None:
        """Open ``uri`` on a worker thread; the robot appears via :attr:`robots_changed`."""
        uri = uri.strip()
        if not uri or uri in self._connecting:
            return
        self._connecting.add(uri)
        self.message.emit("link", f"connecting {uri} …")
        mount, profile, default_profile = self.mount, self.profile, self.default_profile

        def work():
            session = None
            try:
                session = self.gateway.connect(
                    uri,
                    mount=mount,
                    profile=profile,
                    default_profile=default_profile,
                    start=False,
                    keys=self.keys,
                    refuse_unsecured=self.refuse_unsecured,
                    **options,
                )
                # Subscribe before the link starts, so the log misses nothing (boot config …).
                name = session.name
                session.events.subscribe(lambda event: self.bridge.post_event(name, event))
                for hook in list(self.session_hooks):
                    hook(session)
                session.start()
            except Exception as exc:  # LinkError is one line; anything else must not be a traceback
                if session is not None:
                    self.gateway.disconnect(session)
                reason = str(exc) if isinstance(exc, LinkError) else f"{type(exc).__name__}: {exc}"
                self.bridge.connect_failed.emit(uri, reason)
                return
            self.bridge.connected.emit(uri, (session, options))

        threading.Thread(target=work, name=f"connect {uri}", daemon=True).start()

    def disconnect_robot(self, name: str) -> None:
        robot = self.robots.pop(name, None)
        if robot is None:
            return
        robot.user_closed = True
        if name == self.selected:
            self._stop_pump()
        threading.Thread(target=self.gateway.disconnect, args=(robot.session,), daemon=True).start()
        self.message.emit("link", f"disconnected {name}")
        self._robots_after_removal()

    def select(self, name: str) -> None:
        if name in self.robots and name != self.selected:
            self._select(name)

    def current(self) -> Robot | None:
        return self.robots.get(self.selected)

    def close(self) -> None:
        self._link_watch.stop()
        self._draw_timer.stop()
        self._pending_frame = None
        self._reconnecting.clear()
        self._stop_pump()
        for robot in self.robots.values():
            robot.user_closed = True
        self.robots.clear()
        self.gateway.close()

    def _select(self, name: str) -> None:
        self._stop_pump()
        self.selected = name
        robot = self.robots.get(name)
        if robot is not None:
            self._gate = SceneGate(name, robot.session)
            self._pump = FramePump(
                lambda: None, lambda _, settings, gate=self._gate: gate(settings),
                self.bridge.post_frame,
                on_error=lambda text: self.bridge.message.emit("error", text),
            )
            self._pump.update_settings(**self._settings.__dict__)
            self._pump.start()
        self.robots_changed.emit(list(self.robots), self.selected)

    def _stop_pump(self) -> None:
        if self._pump is not None:
            self._pump.stop()
            self._pump = None

    def _on_connected(self, uri: str, result) -> None:
        session, options = result
        self._connecting.discard(uri)
        self._reconnecting.pop(uri, None)
        robot = Robot(session, uri, options)
        self.robots[robot.name] = robot
        self.message.emit("link", f"connected {robot.name}")
        self._select(robot.name)

    def _on_connect_failed(self, uri: str, reason: str) -> None:
        self._connecting.discard(uri)
        self.message.emit("error", f"cannot connect {uri}: {reason}")
        if uri in self._reconnecting:  # a reconnect attempt failed: back off and try again
            attempt, options = self._reconnecting[uri]
            self._schedule_reconnect(uri, options, attempt + 1, uri)

    # -- display -----------------------------------------------------------------------------
    @property
    def frame_settings(self) -> FrameSettings:
        """How frames are built now (colour mode and ranges, decay, point budget)."""
        return self._settings

    def set_view_options(self, **changes) -> None:
        known = {k: v for k, v in changes.items() if k in FrameSettings.__dataclass_fields__}
        self._settings = FrameSettings(**{**self._settings.__dict__, **known})
        if self._pump is not None:
            self._pump.update_settings(**known)

    def _on_frame(self, frame: Frame) -> None:
        self._pending_frame = frame
        if not self._draw_timer.isActive():
            self._draw_timer.start()

    def _draw_pending(self) -> None:
        frame, self._pending_frame = self._pending_frame, None
        if frame is None:
            return
        pump = self._pump
        if frame.robot == self.selected:
            self.frame_ready.emit(frame)
        if pump is not None:
            pump.consumed()

    def _on_event(self, name: str, event) -> None:
        self.robot_event.emit(name, event)

    # -- auto-reconnect ----------------------------------------------------------------------
    def _check_links(self) -> None:
        """Every robot whose link ended by itself (not by the user) is re-opened with back-off.

        A vanished port is not this case: stream links retry by themselves (LOST →
        RECONNECTING).  This is for links that end — a simulator stopped, a link thread that
        failed.  A replay that reached its end has ended and is left alone.
        """
        if not self.auto_reconnect:
            return
        for robot in list(self.robots.values()):
            if robot.user_closed or robot.uri.startswith("replay:"):
                continue
            if robot.session.link_state is LinkState.CLOSED and not robot.session.link.running:
                detail = robot.session.snapshot(points=False).link_detail
                del self.robots[robot.name]
                if robot.name == self.selected:
                    self._stop_pump()
                self.gateway.disconnect(robot.session)
                self._robots_after_removal()
                self._schedule_reconnect(
                    robot.uri, robot.options, 0, f"{robot.name}: link closed ({detail})"
                )

    def _schedule_reconnect(self, uri: str, options: dict, attempt: int, why: str) -> None:
        delay = RECONNECT_DELAYS_S[min(attempt, len(RECONNECT_DELAYS_S) - 1)]
        self._reconnecting[uri] = (attempt, options)
        self.message.emit("link", f"{why}; reconnecting in {delay:.0f} s")
        QtCore.QTimer.singleShot(int(delay * 1000), lambda: self._reconnect(uri))

    def _reconnect(self, uri: str) -> None:
        if uri not in self._reconnecting:
            return
        if not self.auto_reconnect:
            del self._reconnecting[uri]
            self.message.emit("link", f"{uri}: auto-reconnect is off; not trying again")
            return
        _, options = self._reconnecting[uri]
        self.connect_robot(uri, **options)

    def _robots_after_removal(self) -> None:
        if self.selected not in self.robots:
            self._select(next(iter(self.robots), ""))
        else:
            self.robots_changed.emit(list(self.robots), self.selected)

    # -- commands ----------------------------------------------------------------------------
    def set_config(self, config: ScanConfig) -> int | None:
        robot = self.current()
        if robot is None:
            return None
        return robot.session.set_config(config)

    def set_mount(self, upside_down: bool) -> None:
        """Mounting of the shown robot (its other rig values kept) and of robots connected
        from now on."""
        self.mount = Mount(upside_down=upside_down)
        robot = self.current()
        if robot is not None and robot.session.mount.upside_down != upside_down:
            robot.session.set_mount(replace(robot.session.mount, upside_down=upside_down))
            if self._gate is not None:
                self._gate.invalidate()  # its points were cleared: draw that, even with no new data

    def set_profile(self, profile: RobotProfile) -> None:
        """The shown robot's profile from now on (size, limits, clearance, rig)."""
        robot = self.current()
        if robot is not None:
            robot.session.set_profile(profile)

    def _arbiter(self):
        robot = self.current()
        if robot is None:
            return None, 0.0
        return robot.session.arbiter, robot.session.link.clock()

    def take_manual(self, on: bool) -> None:
        arbiter, now = self._arbiter()
        if arbiter is not None:
            arbiter.take_manual(now) if on else arbiter.stop(now)

    def engage_auto(self) -> None:
        arbiter, now = self._arbiter()
        if arbiter is not None:
            arbiter.engage_auto(now)

    def manual_setpoint(self, speed_mm_s: int, turn_mrad_s: int) -> None:
        arbiter, now = self._arbiter()
        if arbiter is not None:
            arbiter.manual_setpoint(speed_mm_s, turn_mrad_s, now)

    def set_speed_limit(self, max_speed_mm_s: int) -> None:
        for robot in self.robots.values():
            robot.session.arbiter.set_speed_cap(max_speed_mm_s)

    def estop(self) -> None:
        """E-stop every connected robot, not only the selected one: the operator means all."""
        for robot in self.robots.values():
            robot.session.arbiter.estop(robot.session.link.clock(), reason="operator (terminal)")
        # a fleet: its robots not open here too
        estop_all = getattr(self.gateway, "estop_all", None)
        if estop_all is not None:
            estop_all("operator (terminal): e-stop all")

    def reset_estop(self) -> None:
        arbiter, now = self._arbiter()
        if arbiter is not None:
            arbiter.reset_estop(now)
