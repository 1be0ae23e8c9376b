"""The guided "Calibrate rig" dialog: record wall scans at two stations, fit, apply.

The recording and the fit are the backend's (backend/calibration_run.py's LiveStation on the
robot's running session, backend/calibration.py); this widget only steps the user through
them, shows progress, the residuals before/after and the estimates, or the refusal's reason.
The fit runs on a worker thread; a timer polls progress (Qt objects stay on the GUI thread).
"""
from __future__ import annotations

import html
import math
import threading

from PySide6 import QtCore, QtWidgets

from backend.calibration import ANGLE_PARAMS, CalibrationRefused, calibrate
from backend.calibration_run import LiveStation

STATION_SECONDS = 10.0
POLL_MS = 100
STEPS = (
    "Park the robot facing a flat, plain wall about <b>0.8 m</b> away (nothing in front of it, "
    "the wall at least 30° wide to each side) and press <i>Record station</i>.",
    "Move the robot straight back to about <b>2.5 m</b> from the same wall and record again.",
    "Press <i>Fit</i>. (More stations are allowed; one alone cannot tell |OH| from the servo's "
    "gain.)",
)


class CalibrateDialog(QtWidgets.QDialog):
    """Calibrate the rig of `session` (a running backend.session.RobotSession). `applied`
    is emitted with the calibrated Mount when the user applies it."""

    applied = QtCore.Signal(object)

    def __init__(self, session, parent=None, *, seconds: float = STATION_SECONDS):
        super().__init__(parent)
        self.setWindowTitle("Calibrate rig")
        self.session = session
        self.seconds = seconds
        self.stations: list = []
        self.calibration = None
        self.refusal = ""
        self._station: LiveStation | None = None
        self._fit_thread: threading.Thread | None = None
        self._fit_state: dict = {}

        self.instructions = QtWidgets.QLabel()
        self.instructions.setWordWrap(True)
        self.station_list = QtWidgets.QLabel("no station recorded")
        self.progress = QtWidgets.QProgressBar()
        self.progress.setRange(0, 100)
        self.status = QtWidgets.QLabel("")
        self.status.setWordWrap(True)
        self.results = QtWidgets.QLabel("")
        self.results.setTextFormat(QtCore.Qt.TextFormat.RichText)
        self.results.setWordWrap(True)
        self.record_button = QtWidgets.QPushButton("Record station")
        self.fit_button = QtWidgets.QPushButton("Fit")
        self.apply_button = QtWidgets.QPushButton("Apply to the robot's profile")
        self.close_button = QtWidgets.QPushButton("Close")
        self.record_button.clicked.connect(self.record_station)
        self.fit_button.clicked.connect(self.fit)
        self.apply_button.clicked.connect(self.apply)
        self.close_button.clicked.connect(self.reject)

        buttons = QtWidgets.QHBoxLayout()
        for b in (self.record_button, self.fit_button, self.apply_button, self.close_button):
            buttons.addWidget(b)
        layout = QtWidgets.QVBoxLayout(self)
        for w in (self.instructions, self.station_list, self.progress, self.status, self.results):
            layout.addWidget(w)
        layout.addLayout(buttons)
        self._timer = QtCore.QTimer(self)
        self._timer.setInterval(POLL_MS)
        self._timer.timeout.connect(self._poll)
        self._update_buttons()

    # -- steps -----------------------------------------------------------------------------
    def set_session(self, session) -> None:
        """Record the next stations from another session (another link to the same robot)."""
        self.session = session

    def record_station(self) -> None:
        if self._busy:
            return
        self.calibration, self.refusal = None, ""
        self.results.setText("")
        self._station = LiveStation(self.session, self.seconds)
        self._station.start()
        self.status.setText(
            f"station {len(self.stations) + 1}: sending the calibration scan (α 0…30°)"
        )
        self._timer.start()
        self._update_buttons()

    def fit(self) -> None:
        if self._busy or not self.stations:
            return
        self.calibration, self.refusal = None, ""
        state = self._fit_state = {"progress": (0.0, "starting"), "done": False}
        stations, mount = list(self.stations), self.session.mount

        def work():
            try:
                state["result"] = calibrate(
                    stations,
                    mount,
                    progress=lambda f, text: state.__setitem__("progress", (f, text)),
                )
            except CalibrationRefused as exc:
                state["refusal"] = str(exc)
            except Exception as exc:  # a bug must show as a message, not kill the dialog
                state["refusal"] = f"the fit failed: {type(exc).__name__}: {exc}"
            state["done"] = True

        self._fit_thread = threading.Thread(target=work, name="calibration fit", daemon=True)
        self._fit_thread.start()
        self._timer.start()
        self._update_buttons()

    def apply(self) -> None:
        if self.calibration is None:
            return
        self.applied.emit(self.calibration.mount)
        self.status.setText("applied: the robot reconstructs with the calibrated rig from now on")
        self.apply_button.setEnabled(False)

    # -- polling ---------------------------------------------------------------------------
    @property
    def _busy(self) -> bool:
        return self._station is not None or (
            self._fit_thread is not None and not self._fit_state.get("done")
        )

    def _poll(self) -> None:
        if self._station is not None:
            fraction, text = self._station.progress()
            self.progress.setValue(int(fraction * 100))
            self.status.setText(f"station {len(self.stations) + 1}: {text}")
            if self._station.done or self._station.stalled:
                stalled = not self._station.recorder.recording
                obs = self._station.finish()
                self._station = None
                if stalled:
                    self.status.setText(
                        "the robot did not start the calibration scan: "
                        "is it connected and scanning?"
                    )
                else:
                    self.stations.append(obs)
                    self.status.setText(f"station {len(self.stations)} recorded")
                self._show_stations()
        elif self._fit_thread is not None:
            fraction, text = self._fit_state["progress"]
            self.progress.setValue(int(fraction * 100))
            self.status.setText(f"fit: {text}")
            if self._fit_state.get("done"):
                self._fit_thread = None
                self.calibration = self._fit_state.get("result")
                self.refusal = self._fit_state.get("refusal", "")
                self._show_result()
        if not self._busy:
            self._timer.stop()
        self._update_buttons()

    # -- display ---------------------------------------------------------------------------
    def _show_stations(self) -> None:
        self.station_list.setText("<br>".join(
            f"station {k + 1}: {len(o)} mirrored, {o.planar_beta.size} planar samples"
            for k, o in enumerate(self.stations)) or "no station recorded")

    def _show_result(self) -> None:
        if self.calibration is None:
            self.status.setText("")
            self.results.setText(
                f"<span style='color:#b00'><b>Refused:</b> {html.escape(self.refusal)}</span>"
            )
            return
        r = self.calibration
        rows = "".join(
            f"<tr><td>{name}</td><td align='right'>{_shown(name, value)}</td>"
            f"<td align='right'>± {_shown(name, r.std[name])}</td></tr>"
            for name, value in r.estimates.items()
        )
        self.status.setText("fit done")
        self.results.setText(
            f"<b>Off the wall:</b> rms {r.rms_before_mm:.1f} mm → {r.rms_after_mm:.1f} mm, "
            f"p95 {r.p95_before_mm:.1f} → {r.p95_after_mm:.1f} mm ({r.samples_used} samples)"
            f"<table cellspacing='6'>{rows}</table>")

    def _update_buttons(self) -> None:
        busy = self._busy
        self.record_button.setEnabled(not busy)
        self.fit_button.setEnabled(not busy and bool(self.stations))
        self.apply_button.setEnabled(not busy and self.calibration is not None)
        step = min(len(self.stations), len(STEPS) - 1)
        self.instructions.setText(f"<b>Step {step + 1} of {len(STEPS)}.</b> {STEPS[step]}")

    def done(self, code: int) -> None:  # closing: stop recording, keep the robot as it was
        if self._station is not None:
            self._station.finish()
            self._station = None
        self._timer.stop()
        super().done(code)


def _shown(name: str, value: float) -> str:
    if name in ANGLE_PARAMS:
        return f"{math.degrees(value):.3f}°"
    if name == "mirror_offset":
        return f"{value * 1000:.2f} mm"
    return f"{value:.4f}"
