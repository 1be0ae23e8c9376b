"""Scan-window panel → robot: drag a slider, the robot applies the window, new slices obey it."""

from __future__ import annotations


import time

import numpy as np
from PySide6 import QtCore
from PySide6.QtTest import QTest

from backend.points import KIND_MIRRORED
from guisupport import connect_sim, drag_slider, robot_frame_points, snapshot


def mirrored_beta_deg(xyz, mount):
    """β of mirrored robot-frame points of an upright, unyawed mount, by inverting
    P − (x, y, h) = (|OH| + m·cos2α, −L·sinβ, m·sin2α) with m = L·cosβ − |OH|."""
    assert not mount.upside_down and mount.yaw == 0.0
    p = xyz - np.array([mount.x, mount.y, mount.height], np.float32)
    oh = mount.mirror_offset
    m = np.hypot(p[:, 0] - oh, p[:, 2])
    return np.degrees(np.arctan2(-p[:, 1], m + oh))


def test_dragging_beta_max_is_applied_and_new_slices_respect_it(qtbot, window):
    session = connect_sim(qtbot, window)
    assert session.mount == session.link.mount  # the simulated rig, not a default one

    def editor_status():
        return window.scan_panel.status["beta_max_cdeg"].text()

    qtbot.waitUntil(lambda: snapshot(window).config.applied is not None, timeout=10000)
    assert snapshot(window).config.applied.beta_max_cdeg == 2000  # the robot's boot window, ±20°

    def widest_beta():
        beta = mirrored_beta_deg(robot_frame_points(snapshot(window), KIND_MIRRORED), session.mount)
        return beta.max() if len(beta) else -90.0

    qtbot.waitUntil(lambda: widest_beta() > 15.0, timeout=10000)  # the boot window reaches 20°

    editor = window.scan_panel.editors["beta_max_cdeg"]
    sent = []
    window.scan_panel.config_requested.connect(lambda c: sent.append((time.monotonic(), c)))
    drag_slider(editor.slider, editor.slider.maximum() * 38 // 60)  # the slider spans −30…30°: ≈ 8°
    wanted = editor.value()
    assert 4.0 <= wanted <= 12.0 and editor.spin.value() == wanted  # the spin box moved with it
    # The changes went out while dragging, at most one per 100 ms (the release flushes the last).
    assert len(sent) >= 2 and sent[-1][1].beta_max_cdeg == round(wanted * 100)
    gaps = [b[0] - a[0] for a, b in zip(sent, sent[1:-1])]
    assert all(gap >= 0.09 for gap in gaps), gaps
    qtbot.waitUntil(lambda: snapshot(window).config.applied.beta_max_cdeg == round(wanted * 100)
                    and not snapshot(window).config.pending, timeout=10000)
    qtbot.waitUntil(lambda: editor_status() == f"applied {wanted:.1f}°", timeout=2000)

    at_apply = snapshot(window)
    applied_at = at_apply.t
    qtbot.waitUntil(lambda: snapshot(window).stats.sweeps >= at_apply.stats.sweeps + 2, timeout=20000)
    after = snapshot(window)
    new = robot_frame_points(after, KIND_MIRRORED, since=applied_at + 0.5)
    beta = mirrored_beta_deg(new, session.mount)
    assert len(beta) > 50
    assert beta.max() <= wanted + 1.0  # nothing beyond the new window (a sample's β resolution)
    assert beta.min() < -15.0  # β min untouched
    assert (beta > wanted - 2.5).any()  # the window still reaches its new edge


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


def test_choosing_upside_down_mounting_flips_the_shown_robots_points(qtbot, window):
    session = connect_sim(qtbot, window)
    height = session.mount.height
    qtbot.waitUntil(lambda: (robot_frame_points(snapshot(window), KIND_MIRRORED)[:, 2] > height + 0.05).any(),
                    timeout=10000)
    window.scan_panel.mount.setCurrentIndex(1)     # what the user picks in the combo box
    qtbot.waitUntil(lambda: session.mount.upside_down, timeout=5000)
    assert session.mount.x == session.link.mount.x  # the rest of the rig is kept
    qtbot.waitUntil(lambda: len(robot_frame_points(snapshot(window), KIND_MIRRORED)) > 50, timeout=10000)
    z = robot_frame_points(snapshot(window), KIND_MIRRORED)[:, 2]
    assert np.all(z <= height + 1e-3)              # every point now below the LIDAR: fan down
