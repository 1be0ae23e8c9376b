"""The scan-window panel: what the mirror sweeps, sent to the robot while you drag.

Each field is a slider and a spin box that move together.  A change is sent when the drag
ends or pauses for :data:`PAUSE_MS` (a typed or stepped value likewise once it rests), at
most one config every :data:`SEND_INTERVAL_MS`, the last value winning: a short drag sends one
config, not one per step (the robot's command channel is slow and half-duplex,
docs/protocol.md, and every config restarts its sweep).  Each field then shows the round
trip: *pending* until the robot's CONFIG_APPLIED echo, then the value the robot applied — and,
where the robot clamped or refused a value, the applied value in orange next to what was
asked, never silently replacing it.

The ranges are the robot's own limits (backend.board, the Uno firmware's board.h), so a
slider never asks for what the robot would clamp.

The panel speaks :class:`backend.protocol.ScanConfig` (centidegrees, ms); the user sees
degrees.  The vertical window is shown as the elevation range of the reflected fan, 2α.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from PySide6 import QtCore, QtGui, QtWidgets

from backend import board
from backend.protocol import ConfigField, ScanConfig, ScanOrder
from widgets.status import ElidedLabel, LinesLabel, show_status

PAUSE_MS = 250
"""A value held this long (a drag that pauses, a spin box left alone) is sent."""
SEND_INTERVAL_MS = 250
"""Rate limit: at most 4 CONFIG_SET a second; a change meanwhile waits, the last one wins."""

PENDING_STYLE = "color: #d8b040;"
APPLIED_STYLE = "color: #60c080;"
CLAMPED_STYLE = "color: #ff8c30; font-weight: bold;"


@dataclass(frozen=True)
class _Field:
    name: str  # ScanConfig field
    label: str
    lo: float
    hi: float
    step: float
    scale: float  # config units per displayed unit (100 for degrees → cdeg)
    suffix: str
    decimals: int = 0
    words: str = ""  # what it is, for a sentence: "robot clamped the window's top to 30°"

    def text(self, value) -> str:
        """A config value (config units) as the panel shows it: "12.5°", "20 ms"."""
        return f"{value / self.scale:.{self.decimals}f}{self.suffix}"


_BETA = board.MIRROR_HALF_WIDTH_CDEG / 100
_ALPHA = (board.ALPHA_LIMIT_MIN_CDEG / 100, board.ALPHA_LIMIT_MAX_CDEG / 100)
FIELDS = (
    _Field("beta_min_cdeg", "β min", -_BETA, _BETA, 0.5, 100, "°", 1, "the window's β min edge"),
    _Field("beta_max_cdeg", "β max", -_BETA, _BETA, 0.5, 100, "°", 1, "the window's β max edge"),
    _Field("alpha_min_cdeg", "Tilt α min", *_ALPHA, 1.0, 100, "°", 0, "the window's bottom"),
    _Field("alpha_max_cdeg", "Tilt α max", *_ALPHA, 1.0, 100, "°", 0, "the window's top"),
    _Field(
        "alpha_step_cdeg",
        "Tilt step",
        board.ALPHA_STEP_MIN_CDEG / 100,
        10.0,
        1.0,
        100,
        "°",
        0,
        "the tilt step",
    ),
    _Field(
        "settle_ms", "Settle", 0.0, float(board.SETTLE_MAX_MS), 5.0, 1, " ms", 0, "the settle time"
    ),
    _Field(
        "planar_every", "Planar every", 0.0, 20.0, 1.0, 1, " rot", 0, "the planar scan interval"
    ),
)
"""The robot's limits (β within the mirror, α the servo's travel, whole-degree steps, settle);
a robot with other limits (a fixed mirror) still clamps, and the panel shows that."""


def field_text(name: str, value) -> str:
    """A ScanConfig field's value as the user reads it ("30°", "interlaced")."""
    if name == "order":
        try:
            return ScanOrder(value).name.lower().replace("_", " ")
        except ValueError:
            return f"order {value}"
    field = next((f for f in FIELDS if f.name == name), None)
    return field.text(value) if field is not None else str(value)


def field_words(name: str) -> str:
    """What a ScanConfig field is, in words ("the window's top")."""
    if name == "order":
        return "the sweep order"
    field = next((f for f in FIELDS if f.name == name), None)
    return field.words if field is not None else name


class LinkedSlider(QtWidgets.QWidget):
    """A horizontal slider and a spin box showing one value; either moves the other.

    ``value_changed(float)`` fires on every change from either control (not on
    :meth:`set_value`); ``released()`` when a slider drag ends.
    """

    value_changed = QtCore.Signal(float)
    released = QtCore.Signal()

    def __init__(
        self, lo: float, hi: float, step: float, suffix: str = "", decimals: int = 0, parent=None
    ):
        super().__init__(parent)
        self._step = step
        self._lo = lo
        self.slider = QtWidgets.QSlider(QtCore.Qt.Orientation.Horizontal)
        self.slider.setRange(0, round((hi - lo) / step))
        self.slider.setPageStep(max(1, round(self.slider.maximum() / 10)))
        self.spin = QtWidgets.QDoubleSpinBox()
        self.spin.setRange(lo, hi)
        self.spin.setSingleStep(step)
        self.spin.setDecimals(decimals)
        self.spin.setSuffix(suffix)
        self.spin.setKeyboardTracking(False)  # typing "15" must not send "1" first
        self.spin.setMinimumWidth(78)
        layout = QtWidgets.QHBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.slider, 1)
        layout.addWidget(self.spin)
        self.slider.valueChanged.connect(self._from_slider)
        self.spin.valueChanged.connect(self._from_spin)
        self.slider.sliderReleased.connect(self.released)
        self._syncing = False

    def value(self) -> float:
        return float(self.spin.value())

    def set_value(self, value: float) -> None:
        """Show ``value`` without announcing it."""
        self._syncing = True
        try:
            self.spin.setValue(value)
            self.slider.setValue(round((value - self._lo) / self._step))
        finally:
            self._syncing = False

    def _from_slider(self, position: int) -> None:
        if self._syncing:
            return
        self._syncing = True
        try:
            self.spin.setValue(self._lo + position * self._step)
        finally:
            self._syncing = False
        self.value_changed.emit(self.value())

    def _from_spin(self, value: float) -> None:
        if self._syncing:
            return
        self._syncing = True
        try:
            self.slider.setValue(round((value - self._lo) / self._step))
        finally:
            self._syncing = False
        self.value_changed.emit(float(value))


class ScanWindowPanel(QtWidgets.QWidget):
    """Edit the scan window; emits :attr:`config_requested` (rate-limited) with a full
    ScanConfig."""

    config_requested = QtCore.Signal(object)  # ScanConfig
    mount_requested = QtCore.Signal(bool)  # upside_down

    def __init__(self, parent=None):
        super().__init__(parent)
        self._requested = ScanConfig.DEFAULT
        self._refused = ""  # the robot's last refusal, shown until the next request
        self._dirty = False
        self._send_timer = QtCore.QTimer(self)
        self._send_timer.setSingleShot(True)
        self._send_timer.timeout.connect(self._flush)
        self._last_sent_ms = -10**9
        self._clock = QtCore.QElapsedTimer()
        self._clock.start()

        # Compact, so the whole panel fits its dock at the default 1280×800 without scrolling:
        # each field's round-trip line is one small-print line under its editor (elided, whole
        # in the tooltip), and the summary at most two lines.
        form = QtWidgets.QGridLayout(self)
        form.setContentsMargins(6, 4, 6, 4)
        form.setVerticalSpacing(0)
        small = self.font()
        small.setPointSizeF(max(6.0, small.pointSizeF() - 1))

        def status_label() -> QtWidgets.QLabel:
            label = ElidedLabel("")
            label.setFont(small)
            label.setFixedHeight(QtGui.QFontMetrics(small).height() + 1)
            return label

        self.editors: dict[str, LinkedSlider] = {}
        self.status: dict[str, QtWidgets.QLabel] = {}
        row = 0
        for f in FIELDS:
            editor = LinkedSlider(f.lo, f.hi, f.step, f.suffix, f.decimals)
            editor.set_value(getattr(ScanConfig.DEFAULT, f.name) / f.scale)
            editor.value_changed.connect(lambda v, name=f.name: self._edited(name, v))
            editor.released.connect(self._flush)
            status = status_label()
            status.setStyleSheet(APPLIED_STYLE)
            form.addWidget(QtWidgets.QLabel(f.label), row, 0)
            form.addWidget(editor, row, 1)
            form.addWidget(status, row + 1, 1)
            self.editors[f.name] = editor
            self.status[f.name] = status
            row += 2

        self.order = QtWidgets.QComboBox()
        self.order.addItems(["Linear", "Back and forth", "Interlaced"])
        self.order.setCurrentIndex(int(ScanConfig.DEFAULT.order))
        self.order.currentIndexChanged.connect(lambda i: self._edited("order", i))
        self.status["order"] = status_label()
        form.addWidget(QtWidgets.QLabel("Sweep order"), row, 0)
        form.addWidget(self.order, row, 1)
        form.addWidget(self.status["order"], row + 1, 1)
        row += 2

        self.mount = QtWidgets.QComboBox()
        self.mount.addItems(["Upright (fan up)", "Upside down (fan down)"])
        self.mount.setToolTip("How the mirror rig sits on the robot: decides where the points go")
        self.mount.currentIndexChanged.connect(lambda i: self.mount_requested.emit(i == 1))
        form.addWidget(QtWidgets.QLabel("Mounting"), row, 0)
        form.addWidget(self.mount, row, 1)
        row += 1

        self.vertical_label = QtWidgets.QLabel("")
        self.vertical_label.setToolTip(
            "Elevation range of the reflected fan: twice the mirror tilt"
        )
        form.addWidget(QtWidgets.QLabel("Vertical window"), row, 0)
        form.addWidget(self.vertical_label, row, 1)
        row += 1
        self.summary = LinesLabel("not connected", lines=2)
        form.addWidget(self.summary, row, 0, 1, 2)
        form.setRowStretch(row + 1, 1)
        self._update_vertical()

    # -- outgoing ----------------------------------------------------------------------------
    def requested(self) -> ScanConfig:
        return self._requested

    def _edited(self, name: str, value: float) -> None:
        field = next((f for f in FIELDS if f.name == name), None)
        raw = int(value) if field is None else round(value * field.scale)
        self._requested = replace(self._requested, **{name: raw})
        self._dirty = True
        self._update_vertical()
        self._send_timer.start(PAUSE_MS)  # each change restarts the wait: sent once it rests

    def _flush(self) -> None:
        """The value rests (the drag ended or paused): send it, or when the last config went
        out less than SEND_INTERVAL_MS ago, once that much time has passed."""
        if not self._dirty:
            return
        wait = SEND_INTERVAL_MS - (self._clock.elapsed() - self._last_sent_ms)
        if wait > 0:
            self._send_timer.start(int(wait))
        else:
            self._send_timer.stop()
            self._send()

    def _send(self) -> None:
        if not self._dirty:
            return
        self._dirty = False
        self._refused = ""
        self._last_sent_ms = self._clock.elapsed()
        self.config_requested.emit(self._requested)

    def _update_vertical(self) -> None:
        c = self._requested
        self.vertical_label.setText(
            f"{2 * c.alpha_min_cdeg / 100:.0f}° … {2 * c.alpha_max_cdeg / 100:.0f}° elevation"
        )

    # -- incoming ----------------------------------------------------------------------------
    def load(self, config: ScanConfig) -> None:
        """Show ``config`` in the editors as the new request base (e.g. the robot's on connect)."""
        self._requested = config
        for f in FIELDS:
            self.editors[f.name].set_value(getattr(config, f.name) / f.scale)
        self.order.blockSignals(True)
        self.order.setCurrentIndex(int(config.order))
        self.order.blockSignals(False)
        self._update_vertical()

    def set_mount(self, upside_down: bool) -> None:
        self.mount.blockSignals(True)
        self.mount.setCurrentIndex(1 if upside_down else 0)
        self.mount.blockSignals(False)

    def show_refused(self, reason: str) -> None:
        """The robot rejected a request: say so (one line) until the next request goes out."""
        self._refused = reason
        show_status(self.summary, f"refused: {reason}", CLAMPED_STYLE)

    def show_state(self, requested: ScanConfig | None, applied: ScanConfig | None,
                   clamped: ConfigField | int = 0, pending_id: int | None = None,
                   applied_id: int | None = None) -> None:
        """Show the round trip of the last config: pending, applied, and what the robot changed.

        ``clamped``: the fields the robot changed (a ``ConfigField`` set, or its wire bit mask).
        """
        refused = self._refused
        clamped = ConfigField(clamped)
        for name in ScanConfig.FIELD_NAMES:
            label = self.status.get(name)
            if label is None:
                continue
            def fmt(v, n=name):
                return field_text(n, v)

            if pending_id is not None:
                show_status(label, f"pending (#{pending_id}) …", PENDING_STYLE)
            elif applied is None:
                show_status(label, "")
            elif ConfigField[name] in clamped:
                asked = getattr(requested, name) if requested is not None else None
                asked_text = f" (asked {fmt(asked)})" if asked is not None else ""
                show_status(
                    label,
                    f"robot clamped to {fmt(getattr(applied, name))}{asked_text}",
                    CLAMPED_STYLE,
                )
            else:
                show_status(label, f"applied {fmt(getattr(applied, name))}", APPLIED_STYLE)
        if refused:
            show_status(self.summary, f"refused: {refused}", CLAMPED_STYLE)
        elif pending_id is not None:
            show_status(
                self.summary, f"config #{pending_id} sent, waiting for the robot", PENDING_STYLE
            )
        elif applied is not None:
            changed = [field_words(n) for n in clamped.names()]
            text = (
                f"robot applied config #{applied_id}" if applied_id is not None else "robot config"
            )
            if changed:
                show_status(self.summary, text + " — clamped " + ", ".join(changed), CLAMPED_STYLE)
            else:
                show_status(self.summary, text, APPLIED_STYLE)
        else:
            show_status(self.summary, "no config from the robot yet")
