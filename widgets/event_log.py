"""Event log: mode transitions with reasons, link events, refused configs — newest at the bottom."""

from __future__ import annotations

import html

from PySide6 import QtCore, QtGui, QtWidgets

MAX_LINES = 2000

KIND_COLOURS = {
    "mode": "#f0c040",
    "link": "#70b0ff",
    "config": "#80d090",
    "refused": "#ff8c30",
    "error": "#ff5050",
    "estop": "#ff5050",
}


class EventLog(QtWidgets.QPlainTextEdit):
    """Read-only, bounded log.  ``add(t, kind, text, robot)``; ``lines()`` for tests and export."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setReadOnly(True)
        self.setMaximumBlockCount(MAX_LINES)
        # Long lines (an error with a long URI) wrap: cut off behind a scroll bar they went unread.
        self.setLineWrapMode(QtWidgets.QPlainTextEdit.LineWrapMode.WidgetWidth)
        self.setHorizontalScrollBarPolicy(QtCore.Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        font = QtGui.QFontDatabase.systemFont(QtGui.QFontDatabase.SystemFont.FixedFont)
        self.setFont(font)
        self._lines: list[str] = []

    def add(self, t: float | None, kind: str, text: str, robot: str = "") -> None:
        stamp = "        " if t is None else f"{t:8.2f}"
        who = f"[{robot}] " if robot else ""
        line = f"{stamp}  {kind:<7} {who}{text}"
        self._lines.append(line)
        if len(self._lines) > MAX_LINES:
            del self._lines[: len(self._lines) - MAX_LINES]
        colour = KIND_COLOURS.get(kind, "#c8ccd4")
        self.appendHtml(
            f'<span style="color:{colour}; white-space:pre-wrap">{html.escape(line)}</span>'
        )

    def lines(self) -> list[str]:
        return list(self._lines)
