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
