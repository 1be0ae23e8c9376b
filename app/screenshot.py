"""A screenshot of a whole window, GL views included.

``QWidget.grab()`` paints GL areas black (their pixels live in a GL framebuffer, not in the
widget backing store, or in a native window of their own), so each visible GL view's
framebuffer is grabbed and painted over its place in the window grab.
"""

from __future__ import annotations

from collections.abc import Callable

from PySide6 import QtCore, QtGui, QtOpenGLWidgets, QtWidgets

from widgets.view3d import View3D


def grab_window(window: QtWidgets.QWidget) -> QtGui.QImage:
    image = window.grab().toImage().convertToFormat(QtGui.QImage.Format.Format_RGB32)
    painter = QtGui.QPainter(image)
    try:
        views: list[tuple[QtWidgets.QWidget, Callable[[], QtGui.QImage]]]
        views = [(w, w.grabFramebuffer) for w in window.findChildren(QtOpenGLWidgets.QOpenGLWidget)]
        # A GL view in its own native window (a QOpenGLWindow in a window container): the
        # container is where it sits, the view's grab_image() has its pixels.
        views += [(v.gl_widget, v.grab_image) for v in window.findChildren(View3D)
                  if not isinstance(v.gl_widget, QtOpenGLWidgets.QOpenGLWidget)]
        for area, grab in views:
            if not area.isVisible() or area.width() == 0 or area.height() == 0:
                continue
            frame = grab()
            top_left = area.mapTo(window, QtCore.QPoint(0, 0))
            painter.drawImage(QtCore.QRect(top_left, area.size()), frame)
    finally:
        painter.end()
    return image


def save_screenshot(window: QtWidgets.QWidget, path: str) -> str:
    """Save the window (with GL content) in the image type its suffix names (Qt's image
    writer: .png, .jpg, .webp …; app/main.py refuses an unknown suffix up front); returns
    '' or a one-line error."""
    image = grab_window(window)
    if not image.save(str(path)):
        return f"cannot write screenshot {path!r}"
    return ""
