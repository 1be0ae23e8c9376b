"""Helpers shared by the GUI tests: connecting the virtual robot, reading the session,
pixel counting, and a virtual robot behind a pseudo-terminal (a serial link that can vanish)."""

from __future__ import annotations

import numpy as np
from linksupport import PtyRobot, repoint_symlink  # noqa: F401  (PtyRobot: GUI tests use it from here)

from backend.geometry import odom_to_robot
from widgets.view3d import BACKGROUND

SIM_SPEED = 8  # simulated seconds per wall second: sweeps take ≈ 0.35 s of wall time


def connect_sim(qtbot, window, uri="sim://demo", timeout_ms=20000, **options):
    """Connect a virtual robot and wait for drawn points and the robot's config."""
    before = len(window.terminal.robots)
    window.connect_robot(uri, speed=options.pop("speed", SIM_SPEED), **options)
    qtbot.waitUntil(lambda: len(window.terminal.robots) > before, timeout=timeout_ms)
    qtbot.waitUntil(lambda: window.view3d.point_count > 0, timeout=timeout_ms)
    return window.terminal.current().session


def snapshot(window):
    return window.terminal.current().session.snapshot()


def non_background(image, tolerance=40) -> int:
    """Pixels of a QImage that differ clearly from the 3D view's background colour."""
    a = qimage_array(image)[..., :3].astype(np.int16)
    return int((np.abs(a - np.array(BACKGROUND, np.int16)).max(axis=2) > tolerance).sum())


def qimage_array(image) -> np.ndarray:
    """(H, W, 4) uint8 copy of a QImage (converted to RGBA8888)."""
    from PySide6 import QtGui

    img = image.convertToFormat(QtGui.QImage.Format_RGBA8888)
    ptr = img.constBits()
    return np.frombuffer(ptr, np.uint8, count=img.sizeInBytes()).reshape(
        img.height(), img.bytesPerLine() // 4, 4)[:, : img.width()].copy()


def robot_frame_points(snap, kind=None, since=None):
    """Points of a snapshot in the robot frame, optionally of one kind and newer than ``since``."""
    pts = snap.points
    mask = np.ones(len(pts), bool)
    if kind is not None:
        mask &= pts.kind == kind
    if since is not None:
        mask &= pts.t >= since
    return odom_to_robot(pts.xyz[mask], *snap.pose)


def drag_slider(slider, to_position: int, steps: int = 12, step_ms: int = 25,
                hold_after: int | None = None, hold_ms: int = 0) -> None:
    """Drag ``slider``'s handle with the mouse to the pixel of ``to_position`` (in slider units),
    in ``steps`` moves ``step_ms`` apart — a user's drag, including the in-between values;
    after move ``hold_after`` the handle is held still (button down) for ``hold_ms``."""
    from PySide6 import QtCore, QtGui, QtWidgets
    from PySide6.QtTest import QTest

    opt = QtWidgets.QStyleOptionSlider()
    slider.initStyleOption(opt)
    style = slider.style()
    handle = style.subControlRect(
        QtWidgets.QStyle.CC_Slider, opt, QtWidgets.QStyle.SC_SliderHandle, slider
    )
    groove = style.subControlRect(
        QtWidgets.QStyle.CC_Slider, opt, QtWidgets.QStyle.SC_SliderGroove, slider
    )
    span = groove.width() - handle.width()
    target_x = groove.x() + handle.width() // 2 + QtWidgets.QStyle.sliderPositionFromValue(
        slider.minimum(), slider.maximum(), to_position, span)
    start = handle.center()
    QTest.mousePress(slider, QtCore.Qt.LeftButton, QtCore.Qt.NoModifier, start)
    for i in range(1, steps + 1):
        pos = QtCore.QPointF(start.x() + (target_x - start.x()) * i / steps, start.y())
        move = QtGui.QMouseEvent(QtCore.QEvent.MouseMove, pos, slider.mapToGlobal(pos),
                                 QtCore.Qt.NoButton, QtCore.Qt.LeftButton, QtCore.Qt.NoModifier)
        QtWidgets.QApplication.sendEvent(slider, move)  # QTest.mouseMove cannot hold a button
        QTest.qWait(step_ms + (hold_ms if i == hold_after else 0))
    QTest.mouseRelease(
        slider, QtCore.Qt.LeftButton, QtCore.Qt.NoModifier, QtCore.QPoint(target_x, start.y())
    )
