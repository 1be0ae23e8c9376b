"""The window's one key rule (app.window.keys_drive, README "Keys"): in MANUAL the drive keys
drive wherever the focus is, except in a text field; Space and Esc are the e-stop everywhere,
except Space in a text field and Esc while a popup is open (it closes the popup).

Keys are sent with QTest to the widget that has the focus, as Qt delivers them; what the
drive panel makes of them is read from its signals, so no robot is needed."""

from __future__ import annotations

import pytest
from PySide6 import QtCore, QtWidgets
from PySide6.QtTest import QTest


class Spy:
    """Counts a signal's emissions and keeps their arguments."""

    def __init__(self, signal):
        self.calls: list[tuple] = []
        signal.connect(lambda *args: self.calls.append(args))


def _touch(qtbot, slider):
    """Press and release the mouse on a slider's handle: it takes the focus, the value stays."""
    slider.window().activateWindow()
    qtbot.waitUntil(slider.window().isActiveWindow, timeout=5000)
    opt = QtWidgets.QStyleOptionSlider()
    slider.initStyleOption(opt)
    handle = slider.style().subControlRect(QtWidgets.QStyle.CC_Slider, opt,
                                           QtWidgets.QStyle.SC_SliderHandle, slider)
    qtbot.mouseClick(slider, QtCore.Qt.LeftButton, pos=handle.center())
    assert slider.hasFocus()


def _manual(window):
    window.drive.override_button.setChecked(True)  # no robot: the panel is in manual by itself
    assert window.drive.override_button.isChecked()


@pytest.mark.parametrize("key", [QtCore.Qt.Key_Up, QtCore.Qt.Key_Right, QtCore.Qt.Key_W])
def test_in_manual_a_touched_slider_does_not_take_the_drive_keys(qtbot, window, key):
    panel = window.scan_panel
    slider = panel.editors["alpha_max_cdeg"].slider
    _touch(qtbot, slider)
    _manual(window)
    configs, setpoints = Spy(panel.config_requested), Spy(window.drive.setpoint)
    before = slider.value()
    QTest.keyPress(slider, key)
    try:
        # it drives …
        qtbot.waitUntil(lambda: any(s != (0, 0) for s in setpoints.calls), timeout=2000)
    finally:
        QTest.keyRelease(slider, key)
    qtbot.wait(2 * panel_send_interval())
    assert slider.value() == before  # … and the slider did not move
    assert configs.calls == []  # nor was a config sent


def panel_send_interval() -> int:
    from widgets.scan_panel import SEND_INTERVAL_MS

    return SEND_INTERVAL_MS


def test_outside_manual_a_slider_keeps_its_arrows_and_space_is_the_estop(qtbot, window):
    slider = window.scan_panel.editors["alpha_max_cdeg"].slider
    _touch(qtbot, slider)
    estops, overrides = Spy(window.drive.estop_requested), Spy(window.drive.manual_override)
    before = slider.value()
    QTest.keyClick(slider, QtCore.Qt.Key_Right)
    assert slider.value() == before + 1 and overrides.calls == []  # the slider's key: no takeover
    QTest.keyClick(slider, QtCore.Qt.Key_Space)
    assert len(estops.calls) == 1  # Space is the e-stop on a slider too


def test_in_a_text_field_keys_type_but_esc_is_the_estop(qtbot, window):
    _manual(window)
    estops, setpoints = Spy(window.drive.estop_requested), Spy(window.drive.setpoint)
    spin = window.scan_panel.editors["settle_ms"].spin
    spin.setFocus()
    before = spin.value()
    QTest.keyClick(spin, QtCore.Qt.Key_Up)  # a spin box is a text field: Up steps it
    assert spin.value() > before
    edit = window.connection.uri.lineEdit()
    edit.setFocus()
    edit.setText("sim://demo")
    QTest.keyClick(edit, QtCore.Qt.Key_Space)
    QTest.keyClick(edit, QtCore.Qt.Key_W)
    assert edit.text() == "sim://demo w" and estops.calls == []  # typed, no e-stop
    assert all(s == (0, 0) for s in setpoints.calls)  # and nothing driven
    QTest.keyClick(edit, QtCore.Qt.Key_Escape)
    assert len(estops.calls) == 1


def test_esc_closes_the_completer_without_an_estop(qtbot, window):
    bar = window.connection
    bar.set_choices([("sim://demo", "virtual robot"), ("serial:///dev/ttyUSB0", "USB serial")])
    edit = bar.uri.lineEdit()
    edit.setFocus()
    edit.clear()
    estops = Spy(window.drive.estop_requested)
    QTest.keyClicks(edit, "ser")
    popup = bar.uri.completer().popup()
    qtbot.waitUntil(popup.isVisible, timeout=2000)  # suggestions listed under the box …
    assert edit.text() == "ser"  # … not written into what is being typed
    QTest.keyClick(QtWidgets.QApplication.activePopupWidget() or popup, QtCore.Qt.Key_Escape)
    qtbot.waitUntil(lambda: not popup.isVisible(), timeout=2000)
    assert estops.calls == []  # Esc closed the list
    QTest.keyClick(edit, QtCore.Qt.Key_Escape)
    assert len(estops.calls) == 1  # and with no list open it is the e-stop again
