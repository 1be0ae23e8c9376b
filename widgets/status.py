"""Status labels that are refreshed at display rate but restyled only when they change.

``setStyleSheet`` re-polishes the widget (style sheet parse + layout): cheap once, wasteful
30 times a second for a dozen labels whose state rarely changes.
"""

from __future__ import annotations

from PySide6 import QtWidgets


def show_status(label: QtWidgets.QLabel, text: str, style: str = "") -> None:
    """Set ``label``'s text and style sheet, touching each only if it differs."""
    if label.text() != text:
        label.setText(text)
    if label.styleSheet() != style:
        label.setStyleSheet(style)


class ElidedLabel(QtWidgets.QLabel):
    """A one-line label that never widens its layout: text wider than the label is elided in
    the middle ("replay:///tmp/…/run.mscap — connected") and shown whole in the tooltip.

    A plain QLabel asks for its text's full width as its minimum, so a long value — a robot
    named by a long URI — widens the dock holding it and shrinks the 3D view beside it.
    :meth:`text` returns the full text.
    """

    def __init__(self, text: str = "", parent=None):
        super().__init__(parent)
        self._full = ""
        self.setSizePolicy(
            QtWidgets.QSizePolicy.Policy.Ignored, QtWidgets.QSizePolicy.Policy.Preferred
        )
        self.setText(text)

    def text(self) -> str:  # noqa: D102 - the full text, not the elided one shown
        return self._full

    def setText(self, text: str) -> None:  # noqa: N802 - Qt's name
        self._full = text
        self._elide()

    def minimumSizeHint(self):  # noqa: N802
        hint = super().minimumSizeHint()
        hint.setWidth(self.fontMetrics().horizontalAdvance("…") + 2 * self.margin())
        return hint

    def sizeHint(self):  # noqa: N802
        hint = super().sizeHint()
        hint.setWidth(
            min(
                hint.width(),
                self.fontMetrics().horizontalAdvance(self._full) + 2 * self.margin() + 2,
            )
        )
        return hint

    def resizeEvent(self, event) -> None:  # noqa: N802
        super().resizeEvent(event)
        self._elide()

    def _elide(self) -> None:
        from PySide6 import QtCore

        room = max(0, self.contentsRect().width() - 2 * self.margin())
        shown = (
            self.fontMetrics().elidedText(self._full, QtCore.Qt.TextElideMode.ElideMiddle, room)
            if room
            else self._full
        )
        if shown != super().text():
            super().setText(shown)
        tip = self._full if shown != self._full else ""
        if self.toolTip() != tip:
            self.setToolTip(tip)


class LinesLabel(QtWidgets.QLabel):
    """A word-wrapped label of a fixed number of lines: whatever its text, it is as tall, so
    what is laid out below it never moves.  Text longer than the lines is cut with "…" and
    shown whole in the tooltip; :meth:`text` returns the full text."""

    def __init__(self, text: str = "", lines: int = 2, parent=None):
        super().__init__(parent)
        self._full = ""
        self._lines = lines
        self.setWordWrap(True)
        self.setSizePolicy(QtWidgets.QSizePolicy.Policy.Ignored, QtWidgets.QSizePolicy.Policy.Fixed)
        self.setFixedHeight(lines * self.fontMetrics().lineSpacing() + 2 * self.margin() + 2)
        self.setText(text)

    def text(self) -> str:  # noqa: D102 - the full text
        return self._full

    def setText(self, text: str) -> None:  # noqa: N802 - Qt's name
        self._full = text
        self._fit()

    def resizeEvent(self, event) -> None:  # noqa: N802
        super().resizeEvent(event)
        self._fit()

    def _fit(self) -> None:
        from PySide6 import QtCore

        width = max(1, self.contentsRect().width() - 2 * self.margin())
        fm = self.fontMetrics()
        shown = self._full
        flags = int(QtCore.Qt.TextFlag.TextWordWrap | self.alignment())
        room = QtCore.QRect(0, 0, width, 10 ** 6)
        while (
            shown and fm.boundingRect(room, flags, shown).height() > self._lines * fm.lineSpacing()
        ):
            shown = shown[: max(0, len(shown) - max(1, len(shown) // 20) - 1)].rstrip() + "…"
            if shown == "…":
                break
        if shown != super().text():
            super().setText(shown)
        tip = self._full if shown != self._full else ""
        if self.toolTip() != tip:
            self.setToolTip(tip)


def fix_size(label: QtWidgets.QLabel, widest: str, pad_x: int = 0, pad_y: int = 0) -> None:
    """Give a one-line label a fixed size, room for ``widest``: a label whose size can change
    asks its layout to recompute on every new text, and in a tool bar or the status bar that
    relays out the whole main window (its docks included) — measured once a second with the
    link age ticking.  A fixed-size label's new text only repaints the label.  ``pad_x`` /
    ``pad_y``: the padding its style sheet adds on each side (px)."""
    fm = label.fontMetrics()
    # Not Ignored: a layout takes an Ignored widget's size hint as 0 wide and lays the rest out
    # over it.
    label.setSizePolicy(QtWidgets.QSizePolicy.Policy.Fixed, QtWidgets.QSizePolicy.Policy.Fixed)
    label.setFixedSize(fm.horizontalAdvance(widest) + 2 * pad_x + 4, fm.height() + 2 * pad_y + 2)
