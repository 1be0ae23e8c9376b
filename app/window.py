"""The main window: docks around the 3D view, wired to the :class:`~app.terminal.Terminal`.

Layout at 1280×800 (dock widgets; the user may move them, the layout is remembered):

    ┌ connection bar ───────────────────────────────────────────────────────────┐
    │ Scan window │            3D view (central)                │ Drive        │
    │             │                                             │              │
    │ Telemetry   │                                             │ Top view     │
    ├─────────────┴──────────── Event log ────────────────────────┴──────────────┤
    └ status bar: mode (always visible) · link state ──────────────────────────┘

The window only draws: finished frames arrive from the terminal (built off the GUI thread)
and are uploaded to the widgets; user actions become terminal calls.
"""

from __future__ import annotations

import gc
import math
import sys
import time
from typing import cast

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from app.frames import LUTS, FrameSettings
from app.gamepad import GamepadPoller, open_reader
from app.link_keys import LinkKeysControl
from app.options import TerminalOptions
from app.quit_signals import QuitSignals
from app.recording_control import RecordingControl
from app.settings import Settings
from app.terminal import Terminal
from backend.keystore import KeyStore
from backend.links import LinkError, LinkState
from backend.links.discovery import list_ports
from backend.protocol import ErrorCode, ScanConfig
from widgets.connection_bar import ConnectionBar
from widgets.drive_panel import MODE_STYLES, DrivePanel
from widgets.event_log import EventLog
from widgets.event_words import describe
from widgets.profile_panel import ProfilePanel
from widgets.scan_panel import ScanWindowPanel
from widgets.status import ElidedLabel, fix_size, show_status
from widgets.telemetry_panel import TelemetryPanel, security_text
from widgets.topview import TopView
from widgets.view3d import View3D

DEFAULT_SIZE = (1280, 800)
TELEMETRY_PERIOD_S = 0.25  # the figures change slower than the points: 4 Hz is plenty
TOPVIEW_PERIOD_S = 0.1  # the plan view is redrawn at ≤ 10 Hz: on a software renderer each repaint
# costs the GUI thread, and the occupancy image changes at perception's rate anyway
GAMEPAD_START_MS = 300  # open the gamepad after the window is up (importing pygame takes ≈ 0.3 s)
LINK_CAPACITY_BYTES_S = 11_520  # 115200 baud 8N1, the robot's UART (docs/protocol.md)
BOX_RGBA = (1.0, 0.7, 0.2, 1.0)  # obstacle outside the corridor: amber
BOX_BLOCKING_RGBA = (1.0, 0.25, 0.15, 1.0)  # in the corridor: red
_KEY_USERS = (QtWidgets.QAbstractSlider, QtWidgets.QComboBox, QtWidgets.QAbstractItemView)
"""Controls that use the arrow keys themselves: they keep them outside MANUAL."""


def is_text_field(widget) -> bool:
    """Where keys type text: line edits (an editable combo box's too), spin boxes, editable text."""
    if isinstance(widget, (QtWidgets.QLineEdit, QtWidgets.QAbstractSpinBox)):
        return True
    if isinstance(widget, QtWidgets.QComboBox):
        return widget.isEditable()
    if isinstance(widget, (QtWidgets.QPlainTextEdit, QtWidgets.QTextEdit)):
        return not widget.isReadOnly()
    return False


def keys_drive(widget, key: int, manual: bool) -> bool:
    """The window's one key rule: does this key, pressed with the focus on ``widget``, go to the
    drive panel (drive, M, e-stop) rather than to the widget?

    * Space and Esc are the e-stop everywhere, except Space in a text field (it types a space)
      and keys while a popup is open (its keys: Esc closes it) — popups are decided before this;
    * in MANUAL the drive keys (arrows, WASD, M) drive wherever the focus is, except in a text
      field; outside MANUAL they also stay with a control that uses them (slider, list, combo
      box), and elsewhere they take over, as a drive key does.
    """
    text = is_text_field(widget)
    if key == QtCore.Qt.Key.Key_Escape:
        return True
    if key == QtCore.Qt.Key.Key_Space:
        return not text
    if text:
        return False
    return manual or not isinstance(widget, _KEY_USERS)


def link_text(state: LinkState, since_last_frame_s: float, detail: str) -> tuple[str, str]:
    """(style key, text) for the link state shown in the bar and the status line."""
    if state is LinkState.CONNECTED:
        return "connected", "connected"
    # Whole seconds: the label changes once a second, not on every frame (each change repaints
    # two labels, ≈ 2 % of a core at 10 Hz on a silent link, measured with bench/idle_worker.py).
    if state is LinkState.LOST:
        age = f" {since_last_frame_s:.0f} s" if math.isfinite(since_last_frame_s) else ""
        return "lost", f"link lost{age}"
    if state is LinkState.RECONNECTING:
        age = f" (lost {since_last_frame_s:.0f} s)" if math.isfinite(since_last_frame_s) else ""
        return "reconnecting", f"reconnecting …{age}"
    if state is LinkState.CONNECTING:
        return "connecting", "connecting …"
    return "closed", f"closed: {detail}" if detail else "closed"


def colour_legend(color_by: str, settings: FrameSettings) -> tuple[np.ndarray, str, str, str]:
    """(lookup table, title, low end, high end) of the 3D view's colour legend: the table the
    frame builder colours the points with (app.frames), over the range it maps onto it."""
    lut = LUTS.get(color_by, LUTS["height"])
    if color_by == "range":
        return lut, "range", "0 m", f"{settings.range_max_m:g} m"
    if color_by == "age":
        return lut, "age", "new", f"{settings.decay_s:g} s"
    lo, hi = settings.height_range
    return lut, "height", f"{lo:g} m", f"{hi:g} m"


class MainWindow(QtWidgets.QMainWindow):
    def __init__(self, terminal: Terminal | None = None, settings: Settings | None = None,
                 gamepad_reader=open_reader, keys: KeyStore | None = None):
        super().__init__()
        self.setWindowTitle("mirrorscan terminal")
        self.terminal = terminal or Terminal(parent=self)
        self.settings = settings or Settings()
        self.frames_drawn = 0  # frames shown (status always, scene unless frozen)
        self.scenes_drawn = 0  # frames whose points and overlays were uploaded
        self.frozen = False
        self.persist = True  # save layout and options on close
        self._last_telemetry_t = -math.inf
        self._last_topview = -math.inf  # time.monotonic() of the last top view upload
        self._topview_stale = False  # a scene came while the top view waited for its period
        self._scene_xyz = None  # the points array of the scene drawn last (a frame's identity)
        self._scene_frame = None  # and that frame
        self._last_bytes: tuple[float, int] | None = None
        self._loaded_config_for: str = ""
        self._shown_robot: str = ""
        self._mode_event_t = -math.inf   # link time of the last mode transition shown

        self.view3d = View3D()
        self.setCentralWidget(self.view3d)
        self.connection = ConnectionBar()
        bar = QtWidgets.QToolBar("Connection")
        bar.setObjectName("connection_toolbar")
        bar.setMovable(False)
        bar.addWidget(self.connection)
        self.addToolBar(QtCore.Qt.ToolBarArea.TopToolBarArea, bar)

        self.scan_panel = ScanWindowPanel()
        self.telemetry = TelemetryPanel()
        self.profile_panel = ProfilePanel()
        self.drive = DrivePanel()
        self.gamepad = GamepadPoller(self.drive.limits, reader_factory=gamepad_reader, parent=self)
        self.topview = TopView()
        self.log = EventLog()
        self.docks = {}
        self._dock_areas = {}
        for key, title, widget, area in (
            ("scan", "Scan window", self.scan_panel, QtCore.Qt.DockWidgetArea.LeftDockWidgetArea),
            ("telemetry", "Telemetry", self.telemetry, QtCore.Qt.DockWidgetArea.LeftDockWidgetArea),
            ("profile", "Robot", self.profile_panel, QtCore.Qt.DockWidgetArea.RightDockWidgetArea),
            ("drive", "Drive", self.drive, QtCore.Qt.DockWidgetArea.RightDockWidgetArea),
            ("topview", "Top view", self.topview, QtCore.Qt.DockWidgetArea.RightDockWidgetArea),
            ("log", "Event log", self.log, QtCore.Qt.DockWidgetArea.BottomDockWidgetArea),
        ):
            dock = QtWidgets.QDockWidget(title, self)
            dock.setObjectName(f"dock_{key}")
            if key in ("scan", "profile"):
                scroll = QtWidgets.QScrollArea()
                scroll.setWidgetResizable(True)
                scroll.setWidget(widget)
                scroll.setFrameShape(QtWidgets.QFrame.Shape.NoFrame)
                scroll.setHorizontalScrollBarPolicy(QtCore.Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
                dock.setWidget(scroll)
            else:
                dock.setWidget(widget)
            self.addDockWidget(area, dock)
            self.docks[key] = dock
            self._dock_areas[key] = area
        self.setCorner(
            QtCore.Qt.Corner.BottomLeftCorner, QtCore.Qt.DockWidgetArea.LeftDockWidgetArea
        )
        self.setCorner(
            QtCore.Qt.Corner.BottomRightCorner, QtCore.Qt.DockWidgetArea.RightDockWidgetArea
        )
        self._default_layout()
        self.recording = RecordingControl(self.terminal, parent=self)
        file_menu = self.menuBar().addMenu("&File")
        file_menu.addAction(self.recording.action)
        file_menu.addAction("Export points…", lambda: self.recording.ask_export_points(self))
        view_menu = self.menuBar().addMenu("&View")
        for dock in self.docks.values():
            view_menu.addAction(dock.toggleViewAction())
        view_menu.addSeparator()
        view_menu.addAction("Reset layout", self._default_layout)
        robot_menu = self.menuBar().addMenu("&Robot")
        self.calibrate_action = robot_menu.addAction("Calibrate rig…", self.open_calibration)
        self.link_keys = LinkKeysControl(
            self.terminal,
            keys or KeyStore(),
            self.settings,
            parent=self,
            ports=lambda: [p.device for p in list_ports(include_sim=False)],
        )
        robot_menu.addAction(self.link_keys.action)
        self.link_keys.message.connect(lambda kind, text: self.log.add(None, kind, text))

        self.mode_status = QtWidgets.QLabel("IDLE")
        fix_size(self.mode_status, "MANUAL", pad_x=8, pad_y=2)  # its style: padding 2px 8px
        self.mode_status.setAlignment(QtCore.Qt.AlignmentFlag.AlignCenter)
        self.link_status = ElidedLabel("not connected")  # a long robot name is cut, whole on hover
        fix_size(self.link_status, "a-robot-name-1: reconnecting … (lost 888 s)")
        self.statusBar().addPermanentWidget(self.recording.label)
        self.statusBar().addPermanentWidget(self.view3d.count_label)
        self.statusBar().addPermanentWidget(self.link_status)
        self.statusBar().addPermanentWidget(self.mode_status)
        self._show_mode("IDLE")

        self._wire()
        self._restore()
        self.refresh_ports()
        # Start with the keys on the 3D view (not in the URI box), so the arrows drive at once.
        self.view3d.gl_widget.setFocusPolicy(QtCore.Qt.FocusPolicy.StrongFocus)
        self.view3d.gl_widget.setFocus()
        _application().installEventFilter(self)
        QtCore.QTimer.singleShot(GAMEPAD_START_MS, self.gamepad.start)

    # -- layout and settings -----------------------------------------------------------------
    def _default_layout(self) -> None:
        for key, dock in self.docks.items():
            dock.setFloating(False)
            if self.dockWidgetArea(dock) != self._dock_areas[key]:  # moved to another side
                self.addDockWidget(self._dock_areas[key], dock)
            dock.show()
        # a tab behind the top view
        self.tabifyDockWidget(self.docks["topview"], self.docks["profile"])
        self.docks["topview"].raise_()
        self.resizeDocks(
            [self.docks["scan"], self.docks["drive"]], [300, 280], QtCore.Qt.Orientation.Horizontal
        )
        self.resizeDocks(
            [self.docks["scan"], self.docks["telemetry"]],
            [430, 320],
            QtCore.Qt.Orientation.Vertical,
        )
        self.resizeDocks(
            [self.docks["drive"], self.docks["topview"]], [360, 390], QtCore.Qt.Orientation.Vertical
        )
        self.resizeDocks([self.docks["log"]], [120], QtCore.Qt.Orientation.Vertical)

    def _restore(self) -> None:
        geometry = self.settings.geometry()
        if geometry is None or not self.restoreGeometry(geometry):
            self.resize(*DEFAULT_SIZE)
        state = self.settings.window_state()
        if state is not None:
            self.restoreState(state)
        self.view3d.set_options(self.settings.view_options())
        self.drive.speed_limit.setValue(self.settings.speed_limit(self.drive.speed_limit.value()))
        self.connection.auto_reconnect.setChecked(self.settings.auto_reconnect())
        self.terminal.auto_reconnect = self.connection.auto_reconnect.isChecked()
        self.terminal.default_profile = self.settings.robot_profile()
        self._view_options(self.view3d.options())

    def save_settings(self) -> None:
        if not self.persist:
            return
        self.settings.save_window(self.saveGeometry(), self.saveState())
        self.settings.save_view_options(self.view3d.options())
        self.settings.set_speed_limit(self.drive.speed_limit.value())
        self.settings.set_auto_reconnect(self.connection.auto_reconnect.isChecked())
        self.settings.sync()

    def refresh_ports(self) -> None:
        choices = [(p.uri, p.description) for p in list_ports()]
        # a fleet terminal (backend/fleet)
        fleet = getattr(self.terminal.gateway, "discovered_uris", None)
        if fleet is not None:
            choices = [(uri, "fleet robot") for uri in fleet()] + choices
        known = {uri for uri, _ in choices}
        recent = [(uri, "recent") for uri in self.settings.recent_links() if uri not in known]
        self.connection.set_choices(recent + choices if recent else choices)

    # -- wiring ------------------------------------------------------------------------------
    def _wire(self) -> None:
        t = self.terminal
        c = self.connection
        c.connect_requested.connect(self.connect_robot)
        c.disconnect_requested.connect(t.disconnect_robot)
        c.refresh_requested.connect(self.refresh_ports)
        c.robot_selected.connect(t.select)
        c.auto_reconnect_changed.connect(lambda on: setattr(t, "auto_reconnect", bool(on)))
        t.robots_changed.connect(self._robots_changed)
        t.frame_ready.connect(self.show_frame)
        t.robot_event.connect(self._on_event)
        t.message.connect(lambda kind, text: self.log.add(None, kind, text))

        self.profile_panel.profile_applied.connect(self._profile_applied)
        self.profile_panel.message.connect(lambda kind, text: self.log.add(None, kind, text))
        self.recording.message.connect(lambda kind, text: self.log.add(None, kind, text))
        self.scan_panel.config_requested.connect(self._send_config)
        self.scan_panel.mount_requested.connect(self._mount_requested)
        self.view3d.options_changed.connect(self._view_options)
        self.view3d.freeze_toggled.connect(lambda on: setattr(self, "frozen", bool(on)))

        d = self.drive
        d.manual_override.connect(t.take_manual)
        d.auto_requested.connect(t.engage_auto)
        d.setpoint.connect(t.manual_setpoint)
        d.speed_limit_changed.connect(t.set_speed_limit)
        d.estop_requested.connect(t.estop)
        d.estop_reset_requested.connect(t.reset_estop)

        g = self.gamepad  # the pad's intents go the keys' way, through the drive panel
        g.setpoint.connect(d.set_stick)
        g.estop_requested.connect(d.estop_requested)
        g.manual_toggle_requested.connect(d.override_button.toggle)
        g.estop_reset_requested.connect(d.estop_reset_requested)
        g.device_changed.connect(d.show_gamepad)
        g.device_changed.connect(lambda text: self.log.add(None, "info", f"gamepad: {text}"))

    def connect_robot(self, uri: str, **options) -> None:
        # the box names what is being connected, not a stale recent link
        self.connection.uri.setEditText(uri)
        self.terminal.connect_robot(uri, **options)

    def _robots_changed(self, names: list, selected: str) -> None:
        self.connection.set_robots(names, selected)
        if selected != self._shown_robot:  # figures and the plot belong to one robot
            self._shown_robot = selected
            self._mode_event_t = -math.inf
            self._last_telemetry_t = -math.inf
            self._last_bytes = None
            self.telemetry.clear()
            # remembered once it connected: a mistyped or dead URI is not offered again
            if selected:
                self.settings.remember_link(self.terminal.robots[selected].uri)
        if not selected:
            self.connection.show_state("closed", "not connected")
            self.link_status.setText("not connected")
            self.telemetry.clear()
            self._show_mode("IDLE", "no robot connected")
        else:
            self.terminal.set_speed_limit(self.drive.speed_limit.value())
            robot = self.terminal.current()
            assert robot is not None  # the terminal selected it before it said so
            session = robot.session
            self.scan_panel.set_mount(session.mount.upside_down)  # what this robot really uses
            self._show_profile(session.profile, session.mount)

    def _show_profile(self, profile, mount) -> None:
        """The robot's body in the views and its profile in the Robot panel."""
        self.profile_panel.show_profile(profile)
        self.view3d.set_robot(
            profile.length_m,
            profile.width_m,
            profile.height_m,
            (float(mount.translation[0]), float(mount.translation[1]), float(mount.translation[2])),
        )
        self.topview.set_robot_size(profile.length_m, profile.width_m)

    def _profile_applied(self, profile) -> None:
        robot = self.terminal.current()
        if robot is None:
            self.log.add(
                None,
                "info",
                "no robot connected: the profile applies to robots connected from now on",
            )
        else:
            self.terminal.set_profile(profile)
            self._show_profile(profile, robot.session.mount)
        self.terminal.default_profile = profile   # real robots connected later get it too
        if self.persist:
            self.settings.set_robot_profile(profile)

    def open_calibration(self):
        """The guided rig calibration (widgets/calibrate_dialog.py) for the shown robot; its
        result becomes the robot's profile rig, as an applied profile does."""
        from dataclasses import replace

        from backend.session import RobotSession
        from widgets.calibrate_dialog import CalibrateDialog

        robot = self.terminal.current()
        if robot is None or not isinstance(robot.session, RobotSession):
            why = ("no robot connected" if robot is None
                   else "needs the backend in this process: start the terminal with --in-process")
            self.log.add(None, "info", f"calibrate rig: {why}")
            return None
        dialog = self.calibration_dialog = CalibrateDialog(robot.session, self)
        dialog.applied.connect(
            lambda mount: self._profile_applied(replace(robot.session.profile, mount=mount))
        )
        dialog.show()
        return dialog

    def _send_config(self, config: ScanConfig) -> None:
        if self.terminal.set_config(config) is None:
            self.scan_panel.summary.setText("not connected: nothing sent")

    def _mount_requested(self, upside_down: bool) -> None:
        self.terminal.set_mount(upside_down)
        self.log.add(None, "info", "mounting " + ("upside down" if upside_down else "upright")
                     + ": for the shown robot and robots connected from now on")

    def _view_options(self, options: dict) -> None:
        self.terminal.set_view_options(color_by=options["color_by"], decay_s=options["decay_s"],
                                       point_budget=options["point_budget"])
        self.view3d.set_colour_scale(
            *colour_legend(options["color_by"], self.terminal.frame_settings)
        )
        frame = self._scene_frame
        # "All obstacle boxes" shows at once, new data or not
        if frame is not None and not self.frozen:
            self._view3d_boxes(frame)
            self._topview_boxes(frame)

    # -- frames (GUI thread) -----------------------------------------------------------------
    def show_frame(self, frame) -> None:
        if not self.frozen:  # Freeze holds the picture; link, mode and figures stay live
            self._show_scene(frame)
        self._show_status(frame)
        self.frames_drawn += 1

    def _show_scene(self, frame) -> None:
        """Upload one frame's drawables to the 3D view, and to the top view at ≤ 10 Hz.

        The top view goes first: its scene's queued repaint is then processed before the
        window's (low-priority) update request, so both views usually reach the screen in one
        composition of the window (measured: about 1 in 3 top-view frames still takes two)."""
        new = frame.xyz is not self._scene_xyz  # app.scene.SceneGate hands on the same arrays
        # when nothing changed: nothing to upload or repaint
        if not new and not self._topview_stale:
            return
        snap = frame.snapshot
        perception = snap.perception
        now = time.monotonic()
        self._topview_stale = True
        if now - self._last_topview >= TOPVIEW_PERIOD_S or now < self._last_topview:
            self._last_topview = now
            self._topview_stale = False
            self.topview.set_scan(frame.planar)
            self._topview_boxes(frame)
            if perception is not None:
                self.topview.set_corridor(perception.corridor.polygon)
                occ = perception.occupancy
                self.topview.set_occupancy(occ.grid, occ.origin_xy, occ.resolution_m)
        if not new:  # only the top view was behind
            return
        self._scene_xyz, self._scene_frame = frame.xyz, frame
        self.view3d.set_points(frame.xyz, frame.rgba, frame.total_points)
        self.view3d.set_frustum(frame.frustum, frame.frustum_pending)
        self.view3d.set_planar(frame.planar)
        self._view3d_boxes(frame)
        if perception is not None:
            corridor = perception.corridor
            self.view3d.set_corridor(corridor.polygon, corridor.z_min, corridor.z_max)
        self.scenes_drawn += 1

    def _boxes_shown(self, frame) -> np.ndarray:
        """Which of a frame's obstacles get a box: those in or near the corridor (walls and
        things away from the path are structure: their points, the planar scan and the top
        view's occupancy show them), or all with the view's "All obstacle boxes"."""
        near = frame.boxes_near
        if near is None or self.view3d.options()["all_boxes"]:
            return np.ones(len(frame.boxes_lo), bool)
        return near

    def _view3d_boxes(self, frame) -> None:
        shown, blocking = self._boxes_shown(frame), frame.boxes_blocking
        colours = np.where(blocking[shown, None], BOX_BLOCKING_RGBA, BOX_RGBA).astype(np.float32)
        self.view3d.set_boxes(frame.boxes_lo[shown], frame.boxes_hi[shown], colours)

    def _topview_boxes(self, frame) -> None:
        shown = self._boxes_shown(frame)
        self.topview.set_boxes(
            frame.boxes_lo[shown], frame.boxes_hi[shown], frame.boxes_blocking[shown]
        )

    def _show_status(self, frame) -> None:
        snap = frame.snapshot
        style, text = link_text(snap.link_state, snap.since_last_frame_s, snap.link_detail)
        self.connection.show_state(style, text)
        # prominently (docs/security.md)
        warn = "" if snap.stats.link_secured else "⚠ link not secured · "
        show_status(self.link_status, f"{snap.name}: {warn}{text}")
        self._show_config(frame.robot, snap)
        if snap.t > self._mode_event_t:  # never an older mode over one a transition showed (a
            # snapshot of the same link instant may predate it: the clock steps in 10 ms)
            self._show_mode(snap.mode.value)
        self.drive.show_command(int(snap.drive.speed_mm_s), int(snap.drive.turn_mrad_s))
        if snap.t - self._last_telemetry_t >= TELEMETRY_PERIOD_S or snap.t < self._last_telemetry_t:
            self._last_telemetry_t = snap.t
            self._show_telemetry(snap)

    def _show_mode(self, mode: str, reason: str = "") -> None:
        self.drive.show_mode(mode, reason)
        show_status(
            self.mode_status,
            mode,
            MODE_STYLES.get(mode, MODE_STYLES["IDLE"]) + " padding: 2px 8px;",
        )

    def _show_config(self, robot_name: str, snap) -> None:
        config = snap.config
        if (
            config.applied is not None
            and self._loaded_config_for != robot_name
            and not config.pending
        ):
            self._loaded_config_for = robot_name
            self.scan_panel.load(config.applied)  # start editing from what the robot runs
        pending_id = max(config.pending) if config.pending else None
        self.scan_panel.show_state(config.requested, config.applied, config.clamped,
                                   pending_id=pending_id, applied_id=config.applied_id)

    def _show_telemetry(self, snap) -> None:
        s = snap.stats
        values = {
            "link": f"{snap.name} — {snap.link_state.value}",
            "security": security_text(
                s.link_secured, s.link_accepted, s.link_refused, s.robot_refused
            ),
            "samples": f"{s.samples_per_s:,.0f}",
            "lidar": f"{s.lidar_mode} · {s.lidar_samples_per_s:,.0f} samples/s"
            if s.lidar_mode
            else "—",
            "slices": f"{s.slices_per_s:.1f}",
            "sweep": f"{s.sweep_time_s:.2f} s" if s.sweep_time_s else "—",
            "frames": f"{s.frames_lost} / {s.frames_corrupt}  (of {s.frames:,})",
            "latency": f"{s.latency_ms_p50:.2f} / {s.latency_ms_p99:.2f} ms",
            # all of them; the status bar counts those shown
            "points": f"{s.points:,} since connecting",
        }
        if self._last_bytes is not None and snap.t > self._last_bytes[0]:
            rate = (s.bytes_received - self._last_bytes[1]) / (snap.t - self._last_bytes[0])
            values["utilisation"] = f"{rate / LINK_CAPACITY_BYTES_S:.0%}  ({rate / 1000:.1f} kB/s)"
        self._last_bytes = (snap.t, s.bytes_received)
        tm = snap.telemetry
        if tm is not None:
            values["battery"] = f"{tm.battery_mv / 1000:.2f} V"
            values["loop"] = f"{tm.loop_us_max} µs max"
        self.telemetry.show_values(values)
        if snap.link_state is LinkState.CONNECTED:  # while the link is down the plot holds still
            self.telemetry.add_rates(snap.t, s.samples_per_s, s.slices_per_s)

    # -- events (GUI thread) -----------------------------------------------------------------
    def _on_event(self, robot: str, event) -> None:
        kind, text = event.kind, describe(event.kind, event.text, event.data)
        if kind == "error" and event.data.get("code") == ErrorCode.CONFIG_REJECTED:
            kind = "refused"
            if robot == self.terminal.selected:
                self.scan_panel.show_refused(text)
        self.log.add(event.t, kind, text, robot if len(self.terminal.robots) > 1 else "")
        if event.kind == "mode" and robot == self.terminal.selected:
            self.drive.reason_label.setText(event.text)
            if "to" in event.data:
                # Shown at once: a frame built before the transition (they lag under load)
                # must not put the old mode back, nor the override button's old state.
                self._mode_event_t = event.t
                self._show_mode(event.data["to"])

    # -- keys --------------------------------------------------------------------------------
    def eventFilter(self, obj, event) -> bool:
        etype = event.type()
        # Keys reach the QWindow first, then the focus widget: decide at the widget, where we
        # know whether the user is typing into a field (keys_drive).  The 3D view is a native
        # window of its own (no widget behind it): its keys are decided there.  A popup (a
        # completer's list, a combo box's list, a menu) is a window of its own too: its keys
        # are its own, so Esc closes it and e-stops nothing.
        if (
            etype in (QtCore.QEvent.Type.KeyPress, QtCore.QEvent.Type.KeyRelease)
            and (
                obj is self.view3d.gl or isinstance(obj, QtWidgets.QWidget) and obj.window() is self
            )
            and QtWidgets.QApplication.activePopupWidget() is None
        ):
            key = event.key()
            if obj is self.view3d.gl or keys_drive(
                obj, key, self.drive.override_button.isChecked()
            ):
                return self.drive.handle_key(
                    key, etype == QtCore.QEvent.Type.KeyPress, event.isAutoRepeat()
                )
        elif etype == QtCore.QEvent.Type.ApplicationDeactivate:
            self.drive.release_all()
        return False

    def closeEvent(self, event: QtGui.QCloseEvent) -> None:
        self.save_settings()
        _application().removeEventFilter(self)
        self.gamepad.stop()
        self.recording.close()   # the file's summary and footer, before the links close
        self.terminal.close()
        super().closeEvent(event)


def freeze_startup_heap() -> None:
    """Collect once, then move every object alive now (modules, Qt wrappers, the window) out of
    the cyclic collector's reach (``gc.freeze``).  Start-up leaves ≈ 10⁵–10⁶ long-lived objects;
    without this every full collection walks them all — measured 44–62 ms, on whichever thread
    allocated last, holding the GIL, so the GUI thread stalls that long.  Objects created later
    are collected as usual.  Called once by :func:`run_terminal` after the window is built."""
    gc.collect()
    gc.freeze()


def _application() -> QtCore.QCoreApplication:
    """The running application (the window exists only inside one)."""
    app = QtWidgets.QApplication.instance()
    assert app is not None, "no QApplication"
    return app


def make_application(argv: list[str] | None = None) -> QtWidgets.QApplication:
    """The QApplication, with GL contexts shared (a second GL view renders black otherwise)."""
    app = cast("QtWidgets.QApplication | None", QtWidgets.QApplication.instance())
    if app is None:
        QtCore.QCoreApplication.setAttribute(QtCore.Qt.ApplicationAttribute.AA_ShareOpenGLContexts)
        app = QtWidgets.QApplication(argv if argv is not None else sys.argv[:1])
        app.setApplicationName("mirrorscan")
        app.setOrganizationName("mirrorscan")
        app.setStyle("Fusion")
    return app


def run_terminal(options: TerminalOptions) -> int:
    """Run the window: connect ``options.link``; ``--screenshot PATH --quit-after S`` for
    docs/tests."""
    app = make_application()
    status = {"code": 0}
    # from here on; acted on once the loop runs
    signals = QuitSignals(lambda signum: on_quit_signal(signum))
    terminal, unavailable, backend_process = None, None, None
    link = options.link.uri
    fleet = link.startswith("zenoh")  # robots of a fleet on Zenoh (backend/fleet, docs/fleet.md)
    found: list = []
    if fleet:
        from backend.fleet.client import FleetClient
        fleet_client = FleetClient(link)
        terminal = Terminal(gateway=fleet_client)
    elif options.backend_process:   # the default on POSIX (app/main.py)
        from backend.process import BackendProcess
        try:
            backend_process = BackendProcess(rt_priority=options.rt_priority)
            terminal = Terminal(gateway=backend_process)
        except LinkError as exc:   # no child to be had: the backend runs here, as --in-process
            unavailable = str(exc)
    window = MainWindow(terminal=terminal, settings=Settings())
    window.terminal.profile = options.profile
    if fleet:
        found = fleet_client.robot_uris()
        window.log.add(None, "info" if found else "error", f"fleet {fleet_client.fleet}: "
                       f"{len(found)} robots found{'' if found else ' (is a gateway up?)'}")
    elif backend_process is not None:
        window.log.add(None, "info", f"backend in its own process (pid {backend_process.pid}); "
                                     "the rig calibration dialog needs --in-process")
    elif unavailable:
        window.log.add(
            None,
            "error",
            f"backend process not started ({unavailable}): running it in this process",
        )
    screenshot, quit_after = options.screenshot, options.quit_after
    if screenshot:
        window.resize(*DEFAULT_SIZE)  # docs show the default layout, not the last session's
        window._default_layout()
        window.persist = False  # and a docs run must not overwrite the user's layout
    window.show()
    freeze_startup_heap()
    if options.foxglove:
        window.recording.serve(options.foxglove)
    if options.record:
        window.recording.start(options.record)
    for uri in found if fleet else [link]:
        window.connect_robot(uri, **options.link.kwargs())  # only what that link takes

    def finish():
        if screenshot:
            from app.screenshot import save_screenshot
            error = save_screenshot(window, screenshot)
            if error:
                print(f"mirrorscan: {error}", file=sys.stderr)
                status["code"] = 1
        window.close()
        app.quit()

    def on_quit_signal(signum) -> None:
        """Ctrl+C / SIGTERM: stop every robot (ESTOP, sent before the links close), then close
        as the close button does (layout and settings saved); exit 0."""
        if status.get("signal"):
            return  # already closing
        status["signal"] = signum.name
        # also one whose connect has not reached the window yet
        for session in window.terminal.gateway.sessions:
            try:
                session.arbiter.estop(
                    session.link.clock(), reason=f"{signum.name}: the terminal is closing"
                )
            except LinkError:  # a backend process that is gone: its links are closed already
                pass
        window.close()
        app.quit()

    if quit_after is not None or screenshot:
        QtCore.QTimer.singleShot(
            int(1000 * float(quit_after if quit_after is not None else 5.0)), finish
        )
    try:
        app.exec()
    finally:
        signals.close()
    if status.get("signal"):
        saved = "settings saved" if window.persist else "settings left as they were"
        print(f"mirrorscan: {status['signal']}: robots e-stopped, {saved}, closed", file=sys.stderr)
    return status["code"]
