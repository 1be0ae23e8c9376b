"""The terminal's controller: robots (via the gateway), the selected one, and the commands.

It sits between the backend and the window:

* connecting runs on a short-lived worker thread (opening a port or a TCP socket may block);
  the result comes back through the :class:`~app.bridge.Bridge`;
* every session's events are forwarded to the GUI thread through the bridge;
* the selected robot gets a :class:`~app.frames.FramePump` that builds display frames off the
  GUI thread;
* driving and e-stop go only through ``session.arbiter`` (backend.control), stamped with the
  session's link clock;
* with auto-reconnect on, a robot whose link ended by itself (closed, not by the user) is
  re-opened with back-off.  Transport loss (a vanished port) is retried by the link itself.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

from PySide6 import QtCore

from app.bridge import Bridge
from app.frames import Frame, FramePump, FrameSettings, build_points, obstacle_boxes, scan_frustum
from backend.gateway import Gateway
from backend.geometry import Mount, odom_to_robot
from backend.links import LinkError, LinkState
from backend.protocol import ScanConfig

RECONNECT_DELAYS_S = (1.0, 2.0, 4.0, 8.0)


@dataclass
class Robot:
    """The terminal's record of one connected robot."""

    session: object  # backend.session.RobotSession
    uri: str
    options: dict
    requested: ScanConfig | None = None  # the last config this terminal sent
    user_closed: bool = False
    reconnect_attempt: int = 0

    @property
    def name(self) -> str:
        return self.session.name


def build_frame(robot: str, snapshot, settings: FrameSettings, mount: Mount) -> Frame:
    """Turn one session snapshot into a draw-ready frame (runs on the pump's thread)."""
    xyz, rgba, total = build_points(snapshot.points, snapshot.pose, snapshot.t, settings)
    planar = None
    if snapshot.planar is not None and len(snapshot.planar.xyz):
        planar = odom_to_robot(snapshot.planar.xyz, *snapshot.pose)
    config = snapshot.config.applied
    frustum = scan_frustum(config, mount) if config is not None else None
    perception = snapshot.perception
    lo, hi, blocking = obstacle_boxes(perception.obstacles if perception is not None else ())
    return Frame(robot, xyz, rgba, total, planar, frustum, lo, hi, blocking, snapshot)


class Terminal(QtCore.QObject):
    """Robots and commands; the window observes it through these signals."""

    robots_changed = QtCore.Signal(list, str)  # names, selected name ("" if none)
    frame_ready = QtCore.Signal(object)  # Frame of the selected robot
    event = QtCore.Signal(str, object)  # robot name, backend Event
    message = QtCore.Signal(str, str)  # kind, one line (terminal's own messages)

    def __init__(self, gateway: Gateway | None = None, parent=None):
        super().__init__(parent)
        self.gateway = gateway or Gateway()
        self.bridge = Bridge(self)
        self.robots: dict[str, Robot] = {}
        self.selected: str = ""
        self.auto_reconnect = True
        self.mount = Mount()
        self._pump: FramePump | None = None
        self._settings = FrameSettings()
        self._connecting: set[str] = set()
        self.bridge.receive(self.bridge.event, self._on_event)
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
        mount = self.mount

        def work():
            session = None
            try:
                session = self.gateway.connect(uri, mount=mount, start=False, **options)
                # Subscribe before the link starts, so the log misses nothing (boot config …).
                session.events.subscribe(lambda event, n=session.name: self.bridge.post_event(n, event))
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
        self._select(next(iter(self.robots), ""))

    def select(self, name: str) -> None:
        if name in self.robots and name != self.selected:
            self._select(name)

    def current(self) -> Robot | None:
        return self.robots.get(self.selected)

    def close(self) -> None:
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
            session = robot.session
            self._pump = FramePump(
                lambda: session.snapshot(max_age=self._settings.decay_s),
                lambda snap, settings: build_frame(name, snap, settings, session.mount),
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
        robot = Robot(session, uri, options)
        self.robots[robot.name] = robot
        self.message.emit("link", f"connected {robot.name}")
        self._select(robot.name)

    def _on_connect_failed(self, uri: str, reason: str) -> None:
        self._connecting.discard(uri)
        self.message.emit("error", f"cannot connect {uri}: {reason}")

    # -- display -----------------------------------------------------------------------------
    def set_view_options(self, **changes) -> None:
        known = {k: v for k, v in changes.items() if k in FrameSettings.__dataclass_fields__}
        self._settings = FrameSettings(**{**self._settings.__dict__, **known})
        if self._pump is not None:
            self._pump.update_settings(**known)

    def _on_frame(self, frame: Frame) -> None:
        pump = self._pump
        if frame.robot == self.selected:
            self._watch_link(frame)
            self.frame_ready.emit(frame)
        if pump is not None:
            pump.consumed()

    def _on_event(self, name: str, event) -> None:
        self.event.emit(name, event)

    # -- auto-reconnect ----------------------------------------------------------------------
    def _watch_link(self, frame: Frame) -> None:
        robot = self.robots.get(frame.robot)
        if robot is None or robot.user_closed or not self.auto_reconnect:
            return
        if frame.snapshot.link_state is LinkState.CLOSED and not robot.session.link.running:
            robot.user_closed = True  # this session is finished; a new one replaces it
            delay = RECONNECT_DELAYS_S[min(robot.reconnect_attempt, len(RECONNECT_DELAYS_S) - 1)]
            self.message.emit("link", f"{robot.name}: link closed ({frame.snapshot.link_detail}); "
                                      f"reconnecting in {delay:.0f} s")
            QtCore.QTimer.singleShot(int(delay * 1000), lambda r=robot: self._reconnect(r))

    def _reconnect(self, robot: Robot) -> None:
        if self.robots.get(robot.name) is not robot:
            return  # disconnected meanwhile
        del self.robots[robot.name]
        if robot.name == self.selected:
            self._stop_pump()
        self.gateway.disconnect(robot.session)
        self.connect_robot(robot.uri, **robot.options)

    # -- commands ----------------------------------------------------------------------------
    def set_config(self, config: ScanConfig) -> int | None:
        robot = self.current()
        if robot is None:
            return None
        robot.requested = config
        return robot.session.set_config(config)

    def set_mount(self, upside_down: bool) -> None:
        """Mounting used for robots connected from now on (the session's mount is fixed)."""
        self.mount = Mount(upside_down=upside_down)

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
            robot.session.arbiter.set_limits(max_speed_mm_s=max_speed_mm_s)

    def estop(self) -> None:
        """E-stop every connected robot, not only the selected one: the operator means all."""
        for robot in self.robots.values():
            robot.session.arbiter.estop(robot.session.link.clock(), reason="operator (terminal)")

    def reset_estop(self) -> None:
        arbiter, now = self._arbiter()
        if arbiter is not None:
            arbiter.reset_estop(now)
