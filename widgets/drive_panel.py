"""The drive panel: mode indicator, manual override, arrows, speed limit and the e-stop.

It turns what the user holds (on-screen arrows, arrow keys or WASD) into a setpoint and
emits it at :data:`SETPOINT_HZ` while manual control is on — like ground stations do, so the
robot's 500 ms drive timeout only fires when the terminal really stops talking.  It never
talks to a robot: the window connects its signals to the session's arbiter.

Keys (handled by :meth:`DrivePanel.handle_key`, which the main window calls from an
application-wide filter so they work whatever has focus, except text fields):
arrows / WASD drive, Space or Esc = e-stop, M = toggle manual override.  A gamepad's stick
(app.gamepad) comes in through :meth:`DrivePanel.set_stick` and rides the same 25 Hz stream.
"""

from __future__ import annotations

from PySide6 import QtCore, QtWidgets

from widgets.status import LinesLabel, show_status

SETPOINT_HZ = 25
TURN_MRAD_S_AT_FULL = 1200  # turn rate at full stick, scaled with the speed limit's share

MODE_STYLES = {
    "AUTO": "background: #1f7a3a; color: white;",
    "MANUAL": "background: #c08a10; color: black;",
    "STUCK": "background: #8a3ab9; color: white;",  # AUTO gave up: holding still, says why
    "ESTOP": "background: #d01818; color: white;",
    "IDLE": "background: #3a4250; color: white;",
}

_KEYS: dict[int, str] = {  # Qt.Key members are ints; QKeyEvent.key() returns an int
    QtCore.Qt.Key.Key_Up: "forward", QtCore.Qt.Key.Key_W: "forward",
    QtCore.Qt.Key.Key_Down: "back", QtCore.Qt.Key.Key_S: "back",
    QtCore.Qt.Key.Key_Left: "left", QtCore.Qt.Key.Key_A: "left",
    QtCore.Qt.Key.Key_Right: "right", QtCore.Qt.Key.Key_D: "right",
}
ESTOP_KEYS = (QtCore.Qt.Key.Key_Space, QtCore.Qt.Key.Key_Escape)


class DrivePanel(QtWidgets.QWidget):
    manual_override = QtCore.Signal(bool)  # True: take manual control; False: hand back (stop)
    auto_requested = QtCore.Signal()
    setpoint = QtCore.Signal(int, int)  # speed_mm_s, turn_mrad_s
    speed_limit_changed = QtCore.Signal(int)  # mm/s
    estop_requested = QtCore.Signal()
    estop_reset_requested = QtCore.Signal()

    def __init__(self, parent=None):
        super().__init__(parent)
        self._held: set[str] = set()  # directions held by keys or buttons
        self._stick: tuple[int, int] | None = None  # a gamepad stick's setpoint while deflected
        self._manual = False
        self._mode = "IDLE"

        self.mode_label = QtWidgets.QLabel("IDLE")
        self.mode_label.setAlignment(QtCore.Qt.AlignmentFlag.AlignCenter)
        self.mode_label.setMinimumHeight(34)
        font = self.mode_label.font()
        font.setPointSize(font.pointSize() + 5)
        font.setBold(True)
        self.mode_label.setFont(font)
        # Fixed heights: the reason and gamepad texts change length with the mode and the pad;
        # the buttons below them must not move (a click aimed at Reset must land on it).
        self.reason_label = LinesLabel("", lines=2)
        self.reason_label.setAlignment(QtCore.Qt.AlignmentFlag.AlignCenter)

        self.override_button = QtWidgets.QPushButton("Manual override")
        self.override_button.setCheckable(True)
        self.override_button.setToolTip("Take every axis from the autopilot (key M)")
        self.override_button.toggled.connect(self._override_toggled)
        self.auto_button = QtWidgets.QPushButton("Auto")
        self.auto_button.setToolTip("Hand control to the obstacle-avoiding autopilot")
        self.auto_button.clicked.connect(self.auto_requested)

        self.arrow_buttons: dict[str, QtWidgets.QToolButton] = {}
        arrows = QtWidgets.QGridLayout()
        for name, text, r, c in (("forward", "▲", 0, 1), ("left", "◀", 1, 0), ("back", "▼", 1, 1),
                                 ("right", "▶", 1, 2)):
            b = QtWidgets.QToolButton()
            b.setText(text)
            b.setMinimumSize(40, 32)
            b.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)
            b.pressed.connect(lambda n=name: self._hold(n, True))
            b.released.connect(lambda n=name: self._hold(n, False))
            arrows.addWidget(b, r, c)
            self.arrow_buttons[name] = b

        self.speed_limit = QtWidgets.QSlider(QtCore.Qt.Orientation.Horizontal)
        self.speed_limit.setRange(50, 500)
        self.speed_limit.setSingleStep(10)
        self.speed_limit.setValue(200)
        # arrow keys belong to driving
        self.speed_limit.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)
        self.speed_label = QtWidgets.QLabel()
        self.speed_limit.valueChanged.connect(self._limit_changed)
        self._limit_changed(self.speed_limit.value())

        self.estop_button = QtWidgets.QPushButton("E-STOP")
        self.estop_button.setMinimumHeight(56)
        self.estop_button.setStyleSheet(
            "QPushButton { background: #d01818; color: white; font-size: 20px; font-weight: bold;"
            " border-radius: 6px; } QPushButton:pressed { background: #900; }")
        self.estop_button.setToolTip("Emergency stop (Space or Esc); latched until reset")
        self.estop_button.setFocusPolicy(QtCore.Qt.FocusPolicy.NoFocus)
        self.estop_button.clicked.connect(self.estop_requested)
        self.reset_button = QtWidgets.QPushButton("Reset e-stop")
        self.reset_button.setEnabled(False)
        self.reset_button.clicked.connect(self.estop_reset_requested)
        self.drive_label = QtWidgets.QLabel("command: —")
        # "no gamepad support (pip install …)"
        self.gamepad_label = LinesLabel("Gamepad: none", lines=2)
        self.gamepad_label.setToolTip(
            "Left stick drives; B = e-stop, A = manual override, Start = reset e-stop"
        )

        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(6, 6, 6, 6)
        layout.addWidget(self.mode_label)
        layout.addWidget(self.reason_label)
        buttons = QtWidgets.QHBoxLayout()
        buttons.addWidget(self.override_button, 2)
        buttons.addWidget(self.auto_button, 1)
        layout.addLayout(buttons)
        layout.addLayout(arrows)
        limit = QtWidgets.QHBoxLayout()
        limit.addWidget(QtWidgets.QLabel("Speed limit"))
        limit.addWidget(self.speed_limit, 1)
        limit.addWidget(self.speed_label)
        layout.addLayout(limit)
        layout.addWidget(self.drive_label)
        layout.addWidget(self.gamepad_label)
        layout.addWidget(self.estop_button)
        layout.addWidget(self.reset_button)
        layout.addStretch(1)

        self._timer = QtCore.QTimer(self)
        self._timer.setInterval(1000 // SETPOINT_HZ)
        self._timer.timeout.connect(self._emit_setpoint)
        self.show_mode("IDLE")

    # -- state from the robot ------------------------------------------------------------
    def show_mode(self, mode: str, reason: str = "") -> None:
        """Show the arbiter's mode (AUTO / MANUAL / ESTOP / IDLE) and why it is in it."""
        self._mode = mode
        show_status(self.mode_label, mode, MODE_STYLES.get(mode, MODE_STYLES["IDLE"]))
        if reason:
            show_status(self.reason_label, reason)
        self.reset_button.setEnabled(mode == "ESTOP")
        manual = mode == "MANUAL"
        if manual != self.override_button.isChecked():
            self.override_button.blockSignals(True)
            self.override_button.setChecked(manual)
            self.override_button.blockSignals(False)
        self._set_manual(manual)

    def show_command(self, speed_mm_s: int, turn_mrad_s: int) -> None:
        show_status(self.drive_label, f"command: {speed_mm_s:+d} mm/s, {turn_mrad_s:+d} mrad/s")

    def show_gamepad(self, text: str) -> None:
        """The gamepad's name, "none", or why there is no gamepad support."""
        show_status(self.gamepad_label, f"Gamepad: {text}")

    # -- input ---------------------------------------------------------------------------
    def handle_key(self, key: int, pressed: bool, auto_repeat: bool = False) -> bool:
        """Process a key event; returns True if the key was ours."""
        if key in ESTOP_KEYS:
            if pressed and not auto_repeat:
                self.estop_requested.emit()
            return True
        if key == QtCore.Qt.Key.Key_M:
            if pressed and not auto_repeat:
                self.override_button.toggle()
            return True
        direction = _KEYS.get(key)
        if direction is None:
            return False
        if not auto_repeat:
            self._hold(direction, pressed)
        return True

    def release_all(self) -> None:
        """Forget every held direction (focus lost: a key-up may never come)."""
        self._held.clear()
        if self._manual:
            self._emit_setpoint()

    def _hold(self, direction: str, held: bool) -> None:
        if held:
            self._take_over()
            self._held.add(direction)
        else:
            self._held.discard(direction)
        if self._manual:
            self._emit_setpoint()

    def set_stick(self, speed_mm_s: int, turn_mrad_s: int) -> None:
        """A gamepad setpoint (already limited); (0, 0) means the stick is back at rest.

        Leaving the rest position takes over like pressing a key (so a stick still held
        through an e-stop reset does not start the robot: it must come back to rest first),
        and while deflected the stick wins over the keys.  The 25 Hz timer carries it on;
        only the start and the release are sent at once.
        """
        stick = (int(speed_mm_s), int(turn_mrad_s)) if (speed_mm_s or turn_mrad_s) else None
        changed = (stick is None) != (self._stick is None)
        self._stick = stick
        if changed and stick is not None:
            self._take_over()
        if self._manual and changed:
            self._emit_setpoint()

    def _take_over(self) -> None:
        if not self._manual and self._mode != "ESTOP":
            self.override_button.setChecked(True)  # touching the controls takes over

    def _override_toggled(self, on: bool) -> None:
        if not on:
            self._held.clear()
        self.manual_override.emit(on)
        self._set_manual(on)

    def _set_manual(self, on: bool) -> None:
        self._manual = on
        if on and not self._timer.isActive():
            self._timer.start()
        elif not on:
            self._timer.stop()

    def _limit_changed(self, value: int) -> None:
        self.speed_label.setText(f"{value} mm/s")
        self.speed_limit_changed.emit(int(value))

    def limits(self) -> tuple[int, int]:
        """(speed limit mm/s, turn rate at full input mrad/s) for keys and the gamepad."""
        limit = self.speed_limit.value()
        return limit, max(300, TURN_MRAD_S_AT_FULL * limit // self.speed_limit.maximum())

    def current_setpoint(self) -> tuple[int, int]:
        if self._stick is not None:
            return self._stick
        limit, turn_rate = self.limits()
        forward = ("forward" in self._held) - ("back" in self._held)
        turn = ("left" in self._held) - ("right" in self._held)
        return forward * limit, turn * turn_rate

    def _emit_setpoint(self) -> None:
        speed, turn = self.current_setpoint()
        self.setpoint.emit(speed, turn)
