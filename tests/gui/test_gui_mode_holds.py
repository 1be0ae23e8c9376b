"""A mode the operator asks for holds (issue: leaving MANUAL flipped back within ~50 ms).

Real widgets, real clicks, the virtual robot streaming: each switch is tried 20 times, with and
without a drive key held down before the click, and the mode must still be the one asked for
well after every setpoint in flight has arrived (150 ms wall; the drive panel sends at 25 Hz).
"""
from __future__ import annotations

import pytest
from guisupport import connect_sim, snapshot
from PySide6 import QtCore
from PySide6.QtTest import QTest

from backend.control import Mode

TRIES = 20
# ≈ 4 keep-alive periods (25 Hz): a setpoint in flight would have flipped it by then
SETTLE_MS = 150


def _arbiter_mode(window) -> Mode:
    return snapshot(window).mode


def _click(qtbot, button):
    qtbot.mouseClick(button, QtCore.Qt.LeftButton)


def _wait_mode(qtbot, window, mode: Mode):
    """Until the arbiter is in the mode; the next click comes at once (a quick operator)."""
    qtbot.waitUntil(lambda: _arbiter_mode(window) is mode, timeout=5000)


def _holds(qtbot, window, mode: Mode) -> bool:
    """The window shows the mode asked for, and it is still the arbiter's and the window's
    after SETTLE_MS more (the label follows the frames, which lag under load)."""
    qtbot.waitUntil(lambda: window.drive.mode_label.text() == mode.value, timeout=5000)
    qtbot.wait(SETTLE_MS)
    return _arbiter_mode(window) is mode and window.drive.mode_label.text() == mode.value


@pytest.mark.parametrize("key_held", [False, True], ids=["no-key", "key-held"])
def test_switches_out_of_manual_hold(qtbot, window, key_held):
    # real time: at 4x the robot's 500 ms DRIVE watchdog is 125 ms of wall time, which a link
    # thread stalled under load can miss (a ROBOT_STOPPED -> IDLE no operator asked for)
    connect_sim(qtbot, window, speed=1)
    drive, target = window.drive, window.view3d.gl
    # (name, the key held in MANUAL, the button clicked, the mode that must hold); run in this
    # order each try: MANUAL → AUTO, AUTO → MANUAL → AUTO, MANUAL → IDLE (un-toggling)
    switches = [("MANUAL→AUTO", QtCore.Qt.Key_Up, drive.auto_button, Mode.AUTO),
                ("AUTO→MANUAL→AUTO", QtCore.Qt.Key_Left, drive.auto_button, Mode.AUTO),
                ("MANUAL→IDLE", QtCore.Qt.Key_Up, drive.override_button, Mode.IDLE)]
    held = dict.fromkeys([name for name, *_ in switches], 0)
    for _ in range(TRIES):
        for name, key, button, mode in switches:
            _click(qtbot, drive.override_button)
            _wait_mode(qtbot, window, Mode.MANUAL)
            if key_held:
                QTest.keyPress(target, key)
                qtbot.wait(60)
            _click(qtbot, button)
            held[name] += _holds(qtbot, window, mode)
            if key_held:
                QTest.keyRelease(target, key)
    assert held == dict.fromkeys(held, TRIES)
    # Nothing bounced: exactly the six transitions asked for per try, each by the operator.
    transitions = list(window.terminal.current().session.arbiter.transitions)
    assert [t["to"] for t in transitions] == [
        "MANUAL",
        "AUTO",
        "MANUAL",
        "AUTO",
        "MANUAL",
        "IDLE",
    ] * TRIES
    assert all(t["reason"].startswith("operator") for t in transitions)
