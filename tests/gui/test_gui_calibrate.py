"""The guided "Calibrate rig" dialog on real sessions of the virtual robot (pytest-qt)."""
from __future__ import annotations

import math

import pytest
from PySide6.QtCore import Qt

from backend.gateway import Gateway
from widgets.calibrate_dialog import CalibrateDialog


@pytest.fixture
def gateway():
    g = Gateway()
    yield g
    g.close()


def _session(gateway, uri):
    return gateway.connect(uri, speed="max", seed=7)


def _record(qtbot, dialog):
    before = len(dialog.stations)
    qtbot.mouseClick(dialog.record_button, Qt.LeftButton)
    assert not dialog.record_button.isEnabled()  # one thing at a time
    qtbot.waitUntil(lambda: len(dialog.stations) == before + 1, timeout=60000)


def test_two_stations_fit_and_apply(qtbot, gateway):
    dialog = CalibrateDialog(_session(gateway, "sim://wall-near"), seconds=5.0)
    qtbot.addWidget(dialog)
    dialog.show()
    assert not dialog.fit_button.isEnabled() and "Step 1" in dialog.instructions.text()
    _record(qtbot, dialog)
    assert "Step 2" in dialog.instructions.text() and "station 1:" in dialog.station_list.text()
    # the same rig (seed) 2.5 m from its wall
    dialog.set_session(_session(gateway, "sim://wall-far"))
    _record(qtbot, dialog)
    qtbot.mouseClick(dialog.fit_button, Qt.LeftButton)
    qtbot.waitUntil(lambda: dialog.calibration is not None or bool(dialog.refusal), timeout=60000)
    assert dialog.calibration is not None, dialog.refusal
    assert "rms" in dialog.results.text() and "→" in dialog.results.text()
    with qtbot.waitSignal(dialog.applied) as applied:
        qtbot.mouseClick(dialog.apply_button, Qt.LeftButton)
    assert math.degrees(applied.args[0].servo_hysteresis) == pytest.approx(0.5, abs=0.1)
    assert "applied" in dialog.status.text()


def test_one_station_is_refused_with_the_reason(qtbot, gateway):
    dialog = CalibrateDialog(_session(gateway, "sim://wall-far"), seconds=5.0)
    qtbot.addWidget(dialog)
    dialog.show()
    _record(qtbot, dialog)
    qtbot.mouseClick(dialog.fit_button, Qt.LeftButton)
    qtbot.waitUntil(lambda: bool(dialog.refusal), timeout=60000)
    assert "Refused" in dialog.results.text() and "mirror_offset" in dialog.results.text()
    assert not dialog.apply_button.isEnabled()


def test_the_window_offers_it_and_says_why_not_without_a_robot(qtbot, window):
    assert window.calibrate_action.text().startswith("Calibrate rig")
    assert window.open_calibration() is None
    assert "calibrate rig: no robot connected" in "\n".join(window.log._lines)
