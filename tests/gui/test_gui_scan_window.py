"""Scan-window panel → robot: drag a slider, the robot applies the window, new slices obey it."""

from __future__ import annotations


import numpy as np
from PySide6 import QtCore
from PySide6.QtTest import QTest

from backend.points import KIND_MIRRORED
from guisupport import connect_sim, robot_frame_points, snapshot


def mirrored_beta_deg(xyz, mount):
    """β of mirrored robot-frame points (upright mount at the robot origin), by inverting
    P = (|OH| + m·cos2α, −L·sinβ, h + m·sin2α) with m = L·cosβ − |OH|."""
    oh, h = mount.mirror_offset, mount.height
    m = np.hypot(xyz[:, 0] - oh, xyz[:, 2] - h)
    return np.degrees(np.arctan2(-xyz[:, 1], m + oh))


def test_dragging_beta_max_is_applied_and_new_slices_respect_it(qtbot, window):
    session = connect_sim(qtbot, window)
    qtbot.waitUntil(lambda: snapshot(window).config.applied is not None, timeout=10000)
    before = snapshot(window)
    assert before.config.applied.beta_max_cdeg == 2000  # the robot's boot window, ±20°
    old_beta = mirrored_beta_deg(robot_frame_points(before, KIND_MIRRORED), session.mount)
    assert old_beta.max() > 15.0  # the default window really reaches out to 20°

    slider = window.scan_panel.editors["beta_max_cdeg"].slider
    sent = []
    window.scan_panel.config_requested.connect(sent.append)
    slider.setFocus()
    for _ in range(2):  # two page steps of 12 × 0.5°: 20° → 8°, one event per key like a drag
        QTest.keyClick(slider, QtCore.Qt.Key_PageDown)
    QTest.keyClick(slider, QtCore.Qt.Key_Left)  # and a small step: 7.5°
    assert window.scan_panel.editors["beta_max_cdeg"].spin.value() == 7.5  # spin box followed
    qtbot.waitUntil(lambda: snapshot(window).config.applied.beta_max_cdeg == 750
                    and not snapshot(window).config.pending, timeout=10000)
    # rate limit: three changes within 100 ms go out as at most two CONFIG_SETs, the last one exact
    assert 1 <= len(sent) <= 2 and sent[-1].beta_max_cdeg == 750
    qtbot.waitUntil(lambda: window.scan_panel.status["beta_max_cdeg"].text() == "applied 7.5°", timeout=2000)

    applied_at = snapshot(window).t
    qtbot.waitUntil(lambda: snapshot(window).stats.sweeps >= before.stats.sweeps + 3, timeout=20000)
    after = snapshot(window)
    new = robot_frame_points(after, KIND_MIRRORED, since=applied_at + 0.5)
    beta = mirrored_beta_deg(new, session.mount)
    assert len(beta) > 50
    assert beta.max() <= 7.5 + 1.0  # nothing beyond the new window (a sample's β resolution)
    assert beta.min() < -15.0  # β min untouched
    assert (beta > 5.0).any()  # the window still reaches its new edge


def test_clamped_value_is_shown_plainly(qtbot, window):
    connect_sim(qtbot, window)
    qtbot.waitUntil(lambda: snapshot(window).config.applied is not None, timeout=10000)
    editor = window.scan_panel.editors["beta_max_cdeg"]
    editor.slider.setFocus()
    QTest.keyClick(editor.slider, QtCore.Qt.Key_End)  # 30°: wider than the mirror (±25°)
    qtbot.waitUntil(lambda: "beta_max_cdeg" in snapshot(window).config.clamped, timeout=10000)
    applied = snapshot(window).config.applied
    assert applied.beta_max_cdeg < 3000
    qtbot.waitUntil(lambda: "clamped" in window.scan_panel.status["beta_max_cdeg"].text(), timeout=2000)
    text = window.scan_panel.status["beta_max_cdeg"].text()
    assert f"{applied.beta_max_cdeg / 100:.1f}°" in text and "asked 30.0°" in text
    assert editor.value() == 30.0  # the request is not silently replaced
    assert any("clamped" in line for line in window.log.lines())


def test_refusal_stays_visible_until_the_next_request(qtbot):
    from backend.protocol import ScanConfig
    from widgets.scan_panel import ScanWindowPanel

    panel = ScanWindowPanel()
    qtbot.addWidget(panel)
    panel.show_refused("robot error CONFIG_REJECTED (detail 3)")
    panel.show_state(ScanConfig.DEFAULT, ScanConfig.DEFAULT, applied_id=0)  # next display frame
    assert panel.summary.text().startswith("refused: robot error CONFIG_REJECTED")
    sent = []
    panel.config_requested.connect(sent.append)
    QTest.keyClick(panel.editors["settle_ms"].slider, QtCore.Qt.Key_Right)
    assert sent and sent[-1].settle_ms == ScanConfig.DEFAULT.settle_ms + 5
    panel.show_state(sent[-1], ScanConfig.DEFAULT, pending_id=1)
    assert panel.summary.text() == "config #1 sent, waiting for the robot"
