"""Telemetry panel: link and robot figures as a table, plus a plot of the last minute."""

from __future__ import annotations

import html
from collections import deque

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtWidgets

from widgets.status import ElidedLabel

ROWS = (
    ("link", "Link"),
    ("security", "Link security"),
    ("samples", "Samples/s"),
    ("lidar", "LIDAR scan"),  # a link that reads the LIDAR itself (rplidar://): mode, samples/s
    ("slices", "Slices/s"),
    ("sweep", "Sweep time"),
    ("frames", "Frames lost / corrupt"),
    ("utilisation", "Link utilisation"),
    ("latency", "Latency p50 / p99"),
    ("battery", "Battery"),
    ("loop", "Robot loop time"),
    ("points", "3D points received"),
)
SAMPLES_RGB = (120, 220, 255)
SLICES_RGB = (255, 190, 60)
HISTORY_S = 60.0
PLOT_PERIOD_S = 1.0
"""The last-minute plot is redrawn at most once a second (of ``t``): on software GL every
repaint re-composes the whole window, and a minute-long trend does not need more."""


def _by_reason(counts: dict) -> str:
    total = sum(counts.values())
    reasons = ", ".join(f"{k} {v:,}" for k, v in counts.items() if v)
    return f"{total:,} refused" + (f" ({reasons})" if reasons else "")


def security_text(
    secured: bool, accepted: int, refused: dict, robot_refused: dict | None = None
) -> str:
    """The "Link security" row: a lock and the frames refused by reason — ours of the robot's
    frames, and the robot's of ours (its LINK_SECURITY) — or the warning."""
    if not secured:
        return "⚠ link not secured (mirrorscan pair)"
    text = f"🔒 secured · {accepted:,} authenticated · {_by_reason(refused)}"
    if robot_refused:
        text += f" · robot: {_by_reason(robot_refused)}"
    return text


class TelemetryPanel(QtWidgets.QWidget):
    """Show figures with :meth:`show_values` and feed the plot with :meth:`add_rates`."""

    def __init__(self, parent=None):
        super().__init__(parent)
        grid = QtWidgets.QGridLayout()
        grid.setContentsMargins(0, 0, 0, 0)
        grid.setVerticalSpacing(1)
        self.values: dict[str, QtWidgets.QLabel] = {}
        self.titles: dict[str, QtWidgets.QLabel] = {}
        for row, (key, title) in enumerate(ROWS):
            value = ElidedLabel("—")  # a long robot name must not widen the dock
            value.setTextInteractionFlags(QtCore.Qt.TextInteractionFlag.TextSelectableByMouse)
            self.titles[key] = QtWidgets.QLabel(title)
            grid.addWidget(self.titles[key], row, 0)
            grid.addWidget(value, row, 1)
            self.values[key] = value
        grid.setColumnStretch(1, 1)

        self.plot = pg.PlotWidget(background=(22, 26, 34))
        self.plot.setMinimumHeight(90)
        self.plot.setMaximumHeight(150)
        self.plot.getPlotItem().hideButtons()
        self.plot.setLabel("bottom", "s")
        self.plot.setXRange(-HISTORY_S, 0, padding=0)
        # The y range is set here, not auto-ranged while painting: a range found during the paint
        # changes the axis and asks for a second repaint (a second composition of the window).
        self.plot.getPlotItem().getViewBox().disableAutoRange()
        self._y_top = 0.0
        self._plotted_t = -float("inf")
        self._samples_curve = self.plot.plot(
            name="samples/s ÷ 100", pen=pg.mkPen(SAMPLES_RGB, width=1.5)
        )
        self._slices_curve = self.plot.plot(name="slices/s", pen=pg.mkPen(SLICES_RGB, width=1.5))
        # The legend is a line above the plot, not an overlay on it: drawn inside, it covered
        # the curves it explains.
        self.legend = QtWidgets.QLabel(
            "&nbsp;&nbsp;&nbsp;".join(
                f'<span style="color: rgb{rgb}">━━</span> {html.escape(name)}'
                for name, rgb in (("samples/s ÷ 100", SAMPLES_RGB), ("slices/s", SLICES_RGB))
            )
        )
        self.legend.setTextFormat(QtCore.Qt.TextFormat.RichText)
        font = self.legend.font()
        font.setPointSizeF(max(6.0, font.pointSizeF() - 1))
        self.legend.setFont(font)
        self._history: deque[tuple[float, float, float]] = deque(maxlen=int(HISTORY_S * 10))

        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(6, 6, 6, 6)
        layout.addLayout(grid)
        layout.addWidget(self.legend)
        layout.addWidget(self.plot, 1)

    def show_values(self, values: dict[str, str]) -> None:
        for key, text in values.items():
            label = self.values.get(key)
            if label is not None:
                label.setText(text)

    def add_rates(self, t: float, samples_per_s: float, slices_per_s: float) -> None:
        """Append one point to the last-minute plot (``t`` in seconds, any clock); the curves
        are redrawn at most every :data:`PLOT_PERIOD_S`."""
        if self._history and t <= self._history[-1][0]:
            return
        self._history.append((t, samples_per_s, slices_per_s))
        while self._history and self._history[0][0] < t - HISTORY_S:
            self._history.popleft()
        if t - self._plotted_t < PLOT_PERIOD_S:
            return
        self._plotted_t = t
        data = np.array(self._history, dtype=np.float32)
        age = data[:, 0] - np.float32(t)
        samples, slices = data[:, 1] / 100.0, data[:, 2]
        self._samples_curve.setData(age, samples)
        self._slices_curve.setData(age, slices)
        top = float(max(samples.max(), slices.max(), 1.0))
        if top > self._y_top or top < 0.5 * self._y_top:  # grow at once, shrink with hysteresis
            self._y_top = top * 1.15
            self.plot.setYRange(0.0, self._y_top, padding=0)

    def clear(self) -> None:
        self._history.clear()
        self._plotted_t = -float("inf")
        self._y_top = 0.0
        self._samples_curve.setData([], [])
        self._slices_curve.setData([], [])
        for label in self.values.values():
            label.setText("—")
