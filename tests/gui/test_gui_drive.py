"""Manual takeover from the window: override, drive with keys, see the mode and the robot
move in the simulator; e-stop stops it and stays latched until reset."""

from __future__ import annotations

import math

from guisupport import connect_sim, snapshot
from PySide6 import QtCore, QtWidgets
from PySide6.QtTest import QTest

from backend.control import Mode


def _moved(a, b) -> float:
    return math.hypot(b.pose[0] - a.pose[0], b.pose[1] - a.pose[1])


def test_manual_override_keys_and_estop(qtbot, window):
    # Simulated time at 4x: the arbiter's 500 ms stale-input stop is on the link clock, and the
    # window's 25 Hz setpoints must stay well inside it (40 ms wall = 160 ms simulated).
    connect_sim(qtbot, window, speed=4)
    drive = window.drive
    target = window.view3d.gl  # keys go to whatever has focus (not a text field)

    qtbot.mouseClick(drive.override_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: snapshot(window).mode is Mode.MANUAL, timeout=5000)
    qtbot.waitUntil(lambda: drive.mode_label.text() == "MANUAL", timeout=2000)
    assert window.mode_status.text() == "MANUAL"  # the status bar shows it too, always
    assert any("MANUAL" in line for line in window.log.lines())  # transition logged with its reason

    start = snapshot(window)
    QTest.keyPress(target, QtCore.Qt.Key_Up)
    try:
        qtbot.waitUntil(lambda: snapshot(window).drive.speed_mm_s > 50, timeout=5000)
        qtbot.waitUntil(lambda: _moved(start, snapshot(window)) > 0.10, timeout=10000)
    finally:
        QTest.keyRelease(target, QtCore.Qt.Key_Up)
    moved = snapshot(window)
    assert moved.pose[0] > start.pose[0] + 0.08  # forward is +x
    qtbot.waitUntil(lambda: "command: +" in drive.drive_label.text(), timeout=2000)

    # Turn left with A while driving: the heading grows (counter-clockwise).
    QTest.keyPress(target, QtCore.Qt.Key_A)
    try:
        qtbot.waitUntil(lambda: snapshot(window).pose[2] > moved.pose[2] + 0.1, timeout=10000)
    finally:
        QTest.keyRelease(target, QtCore.Qt.Key_A)

    QTest.keyPress(target, QtCore.Qt.Key_Up)  # moving again when the e-stop hits
    qtbot.waitUntil(lambda: snapshot(window).drive.speed_mm_s > 50, timeout=5000)
    QTest.keyClick(target, QtCore.Qt.Key_Space)
    QTest.keyRelease(target, QtCore.Qt.Key_Up)
    qtbot.waitUntil(lambda: snapshot(window).mode is Mode.ESTOP, timeout=5000)
    assert snapshot(window).drive.speed_mm_s == 0  # at once, no ramp
    qtbot.waitUntil(
        lambda: drive.mode_label.text() == "ESTOP" and drive.reset_button.isEnabled(), timeout=2000
    )

    # Stopped: over one simulated second the robot does not move (after it halts).
    qtbot.waitUntil(lambda: snapshot(window).telemetry.motor_left == 0
                    and snapshot(window).telemetry.motor_right == 0, timeout=10000)
    halted = snapshot(window)
    qtbot.waitUntil(lambda: snapshot(window).t > halted.t + 1.0, timeout=10000)
    assert _moved(halted, snapshot(window)) < 0.01

    # Latched: driving keys are refused while in ESTOP.
    QTest.keyPress(target, QtCore.Qt.Key_Up)
    qtbot.wait(200)
    QTest.keyRelease(target, QtCore.Qt.Key_Up)
    assert snapshot(window).mode is Mode.ESTOP and snapshot(window).drive.speed_mm_s == 0

    qtbot.mouseClick(drive.reset_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: snapshot(window).mode is Mode.IDLE, timeout=5000)
    qtbot.waitUntil(lambda: drive.mode_label.text() == "IDLE", timeout=2000)
    assert not drive.override_button.isChecked()


def test_auto_then_a_drive_key_takes_over_at_once(qtbot, window):
    connect_sim(qtbot, window, speed=4)
    qtbot.mouseClick(window.drive.auto_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: snapshot(window).mode is Mode.AUTO, timeout=5000)
    qtbot.waitUntil(lambda: window.mode_status.text() == "AUTO", timeout=2000)
    assert not window.drive.override_button.isChecked()
    QTest.keyPress(window.view3d.gl, QtCore.Qt.Key_S)  # backwards: manual wins over AUTO
    try:
        qtbot.waitUntil(lambda: snapshot(window).mode is Mode.MANUAL, timeout=5000)
        qtbot.waitUntil(lambda: snapshot(window).drive.speed_mm_s < 0, timeout=5000)
    finally:
        QTest.keyRelease(window.view3d.gl, QtCore.Qt.Key_S)
    qtbot.waitUntil(lambda: window.drive.override_button.isChecked(), timeout=2000)


def test_estop_button_stops_every_robot(qtbot, window):
    first = connect_sim(qtbot, window, "sim://demo")
    second = connect_sim(qtbot, window, "sim://demo", seed=1)
    qtbot.mouseClick(window.drive.estop_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(
        lambda: first.snapshot().mode is Mode.ESTOP and second.snapshot().mode is Mode.ESTOP,
        timeout=5000,
    )


def test_keys_drive_from_the_start_but_not_while_typing(qtbot, window):
    connect_sim(qtbot, window, speed=4)
    window.activateWindow()
    qtbot.waitUntil(lambda: window.isActiveWindow(), timeout=5000)
    focus = QtWidgets.QApplication.focusWidget()
    assert focus is window.view3d.gl_widget  # not the URI box: the arrows drive at once
    uri_edit = window.connection.uri.lineEdit()
    uri_edit.setFocus()
    QTest.keyClick(uri_edit, QtCore.Qt.Key_W)  # typing a "w" into the link box …
    assert uri_edit.text().endswith("w") and not window.drive.override_button.isChecked()
    assert snapshot(window).mode is Mode.IDLE  # … does not take manual control
    QTest.keyClick(uri_edit, QtCore.Qt.Key_Escape)  # but Esc is an e-stop even there
    qtbot.waitUntil(lambda: snapshot(window).mode is Mode.ESTOP, timeout=5000)


def _button_geometry(drive):
    buttons = [drive.override_button, drive.auto_button, drive.estop_button, drive.reset_button,
               *drive.arrow_buttons.values()]
    return [
        b.geometry().translated(b.parentWidget().mapTo(drive, QtCore.QPoint(0, 0))) for b in buttons
    ]


def test_the_drive_buttons_hold_still_across_modes_and_reasons(qtbot, window):
    drive = window.drive
    qtbot.wait(100)
    start = _button_geometry(drive)
    # What the arbiter says on its transitions (backend.control), short and long; and the
    # gamepad line with and without support.
    steps = [
        ("AUTO", "IDLE → AUTO: operator (terminal)"),
        ("MANUAL", "AUTO → MANUAL: operator took over from AUTO"),
        (
            "MANUAL",
            "MANUAL → MANUAL: manual input overrides AUTO after the robot lost its link for a "
            "while",
        ),
        ("ESTOP", "MANUAL → ESTOP: e-stop: operator (terminal)"),
        ("IDLE", "ESTOP → IDLE: e-stop reset"),
        ("IDLE", ""),
    ]
    for k, (mode, reason) in enumerate(steps):
        window._show_mode(mode, reason)  # as for the shown robot's mode and its last transition
        drive.show_gamepad(
            "no gamepad support (pip install mirrorscan[gamepad])" if k % 2 else "none"
        )
        qtbot.wait(30)
        assert drive.mode_label.text() == mode
        assert _button_geometry(drive) == start, (mode, reason)
    assert drive.reason_label.toolTip() == ""  # the last reason fit (a cut one shows in full there)
    window._show_mode("MANUAL", steps[2][1] * 3)
    assert _button_geometry(drive) == start
    assert drive.reason_label.text() == steps[2][1] * 3  # kept whole …
    assert drive.reason_label.toolTip() == steps[2][1] * 3  # … and shown whole on hover
