"""A screenshot of a whole window, GL views included.

``QWidget.grab()`` paints GL areas black (their pixels live in a GL framebuffer, not in the
widget backing store), so each visible QOpenGLWidget's framebuffer is grabbed and painted
over its place in the window grab.
"""

from __future__ import annotations

from PySide6 import QtCore, QtGui, QtOpenGLWidgets, QtWidgets


def grab_window(window: QtWidgets.QWidget) -> QtGui.QImage:
    image = window.grab().toImage().convertToFormat(QtGui.QImage.Format_RGB32)
    painter = QtGui.QPainter(image)
    try:
        for view in window.findChildren(QtOpenGLWidgets.QOpenGLWidget):
            if not view.isVisible() or view.width() == 0 or view.height() == 0:
                continue
            frame = view.grabFramebuffer()
            top_left = view.mapTo(window, QtCore.QPoint(0, 0))
            painter.drawImage(QtCore.QRect(top_left, view.size()), frame)
    finally:
        painter.end()
    return image


def save_screenshot(window: QtWidgets.QWidget, path: str) -> str:
    """Save the window (with GL content) as PNG; returns '' or a one-line error."""
    image = grab_window(window)
    if not image.save(str(path), "PNG"):
        return f"cannot write screenshot {path!r}"
    return ""
