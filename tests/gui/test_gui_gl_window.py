"""The 3D view in its own native GL window (widgets.view3d.GLViewWindow in a window container):
the mouse orbits and zooms it, drive keys and Esc work while it has the focus, its framebuffer
can be read, and docks still move around it (and back with Reset layout)."""

from __future__ import annotations

from guisupport import connect_sim, non_background, snapshot
from PySide6 import QtCore, QtGui, QtWidgets
from PySide6.QtTest import QTest

from backend.control import Mode
from widgets.view3d import NATIVE_GL_WINDOW, GLViewWindow


def _send_mouse(target, kind, pos, button, buttons):
    event = QtGui.QMouseEvent(kind, QtCore.QPointF(pos), QtCore.QPointF(target.mapToGlobal(pos)),
                              button, buttons, QtCore.Qt.NoModifier)
    QtWidgets.QApplication.sendEvent(target, event)


def test_the_gl_view_is_a_native_window_that_orbits_and_zooms(qtbot, window):
    view = window.view3d.gl
    if NATIVE_GL_WINDOW:
        assert isinstance(view, GLViewWindow)
        assert (
            window.view3d.gl_widget is not view and window.view3d.gl_widget.width() == view.width()
        )
    azimuth, elevation, distance = (
        view.opts["azimuth"],
        view.opts["elevation"],
        view.opts["distance"],
    )
    centre = QtCore.QPoint(view.width() // 2, view.height() // 2)
    left = QtCore.Qt.LeftButton
    _send_mouse(view, QtCore.QEvent.MouseButtonPress, centre, left, left)
    for dx in (10, 20, 40):
        _send_mouse(
            view,
            QtCore.QEvent.MouseMove,
            centre + QtCore.QPoint(dx, dx // 2),
            QtCore.Qt.NoButton,
            left,
        )
    _send_mouse(
        view,
        QtCore.QEvent.MouseButtonRelease,
        centre + QtCore.QPoint(40, 20),
        left,
        QtCore.Qt.NoButton,
    )
    # left-drag orbits
    assert view.opts["azimuth"] != azimuth and view.opts["elevation"] != elevation

    wheel = QtGui.QWheelEvent(
        QtCore.QPointF(centre),
        QtCore.QPointF(view.mapToGlobal(centre)),
        QtCore.QPoint(),
        QtCore.QPoint(0, 240),
        QtCore.Qt.NoButton,
        QtCore.Qt.NoModifier,
        QtCore.Qt.NoScrollPhase,
        False,
    )
    QtWidgets.QApplication.sendEvent(view, wheel)
    assert view.opts["distance"] < distance  # the wheel zooms in


def test_drive_keys_and_esc_while_the_gl_window_has_the_focus(qtbot, window):
    connect_sim(qtbot, window, speed=4)
    view = window.view3d.gl
    QTest.keyPress(view, QtCore.Qt.Key_W)  # a drive key takes over at once
    try:
        qtbot.waitUntil(lambda: snapshot(window).mode is Mode.MANUAL, timeout=5000)
    finally:
        QTest.keyRelease(view, QtCore.Qt.Key_W)
    QTest.keyClick(view, QtCore.Qt.Key_Escape)
    qtbot.waitUntil(lambda: snapshot(window).mode is Mode.ESTOP, timeout=5000)


def test_the_gl_window_draws_frames_and_its_framebuffer_has_the_points(qtbot, window):
    connect_sim(qtbot, window)
    swaps = [0]
    window.view3d.gl.frameSwapped.connect(lambda: swaps.__setitem__(0, swaps[0] + 1))
    window.view3d.freeze_action.trigger()
    for _ in range(5):
        window.view3d.gl.update()
        qtbot.wait(40)
    assert swaps[0] >= 2
    image = window.view3d.grab_image()
    assert (image.width(), image.height()) == (
        window.view3d.gl_widget.width(),
        window.view3d.gl_widget.height(),
    )
    assert non_background(image) > 500


def test_docks_move_and_float_around_the_gl_window(qtbot, window):
    gl_width = window.view3d.gl.width()
    dock = window.docks["scan"]
    window.addDockWidget(QtCore.Qt.RightDockWidgetArea, dock)
    window.docks["telemetry"].setFloating(True)
    qtbot.wait(200)
    assert window.dockWidgetArea(dock) == QtCore.Qt.RightDockWidgetArea
    assert window.view3d.gl.width() != gl_width  # the GL window follows the central area …
    assert window.view3d.gl.width() == window.view3d.gl_widget.width()
    window._default_layout()
    qtbot.wait(200)
    assert window.view3d.gl.width() == window.view3d.gl_widget.width()  # … both ways
    assert window.dockWidgetArea(dock) == QtCore.Qt.LeftDockWidgetArea
