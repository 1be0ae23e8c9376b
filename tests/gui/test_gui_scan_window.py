"""Scan-window panel → robot: drag a slider, the robot applies the window, new slices obey it."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest
from guisupport import connect_sim, drag_slider, robot_frame_points, snapshot
from PySide6 import QtCore
from PySide6.QtTest import QTest

from backend.points import KIND_MIRRORED
from backend.protocol import ScanConfig
from widgets.scan_panel import FIELDS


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
    drag_slider(editor.slider, editor.slider.maximum() * 33 // 50)  # the slider spans −25…25°: ≈ 8°
    wanted = editor.value()
    assert 4.0 <= wanted <= 12.0 and editor.spin.value() == wanted  # the spin box moved with it
    # A short drag without a pause: one config, the last value, when the drag ends.
    assert [c.beta_max_cdeg for _, c in sent] == [round(wanted * 100)]
    qtbot.waitUntil(lambda: snapshot(window).config.applied.beta_max_cdeg == round(wanted * 100)
                    and not snapshot(window).config.pending, timeout=10000)
    qtbot.waitUntil(lambda: editor_status() == f"applied {wanted:.1f}°", timeout=2000)

    at_apply = snapshot(window)
    applied_at = at_apply.t
    qtbot.waitUntil(
        lambda: snapshot(window).stats.sweeps >= at_apply.stats.sweeps + 2, timeout=20000
    )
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
    QTest.keyClick(editor.slider, QtCore.Qt.Key_End)  # the slider ends at the mirror's edge …
    qtbot.waitUntil(lambda: snapshot(window).config.applied.beta_max_cdeg == 2500, timeout=10000)
    assert (
        "beta_max_cdeg" not in snapshot(window).config.clamped.names()
    )  # … so the robot takes it as is
    # A request beyond the robot's limits (what a panel for another rig could ask) is clamped,
    # and the answer is shown next to the request, in the field and in words in the log.
    window.terminal.set_config(replace(snapshot(window).config.applied, alpha_max_cdeg=3400))
    qtbot.waitUntil(
        lambda: "alpha_max_cdeg" in snapshot(window).config.clamped.names(), timeout=10000
    )
    assert snapshot(window).config.applied.alpha_max_cdeg == 3000
    status = window.scan_panel.status["alpha_max_cdeg"]
    qtbot.waitUntil(lambda: "clamped" in status.text(), timeout=2000)
    assert "robot clamped to 30°" in status.text() and "asked 34°" in status.text()
    assert editor.value() == 25.0  # the editor keeps the user's value
    qtbot.waitUntil(
        lambda: any("robot clamped the window's top to 30°" in line for line in window.log.lines()),
        timeout=2000,
    )


def test_refusal_stays_visible_until_the_next_request(qtbot):
    from widgets.scan_panel import ScanWindowPanel

    panel = ScanWindowPanel()
    qtbot.addWidget(panel)
    panel.show_refused("robot error CONFIG_REJECTED (detail 3)")
    panel.show_state(ScanConfig.DEFAULT, ScanConfig.DEFAULT, applied_id=0)  # next display frame
    assert panel.summary.text().startswith("refused: robot error CONFIG_REJECTED")
    sent = []
    panel.config_requested.connect(sent.append)
    QTest.keyClick(panel.editors["settle_ms"].slider, QtCore.Qt.Key_Right)
    qtbot.waitUntil(lambda: bool(sent), timeout=2000)  # once the value rests
    assert sent[-1].settle_ms == ScanConfig.DEFAULT.settle_ms + 5
    panel.show_state(sent[-1], ScanConfig.DEFAULT, pending_id=1)
    assert panel.summary.text() == "config #1 sent, waiting for the robot"


def test_choosing_upside_down_mounting_flips_the_shown_robots_points(qtbot, window):
    session = connect_sim(qtbot, window)
    height = session.mount.height
    qtbot.waitUntil(
        lambda: (robot_frame_points(snapshot(window), KIND_MIRRORED)[:, 2] > height + 0.05).any(),
        timeout=10000,
    )
    window.scan_panel.mount.setCurrentIndex(1)     # what the user picks in the combo box
    qtbot.waitUntil(lambda: session.mount.upside_down, timeout=5000)
    assert session.mount.x == session.link.mount.x  # the rest of the rig is kept
    qtbot.waitUntil(
        lambda: len(robot_frame_points(snapshot(window), KIND_MIRRORED)) > 50, timeout=10000
    )
    z = robot_frame_points(snapshot(window), KIND_MIRRORED)[:, 2]
    assert np.all(z <= height + 1e-3)              # every point now below the LIDAR: fan down


def _panel(qtbot):
    from widgets.scan_panel import ScanWindowPanel

    panel = ScanWindowPanel()
    qtbot.addWidget(panel)
    panel.resize(320, 600)
    panel.show()
    qtbot.waitExposed(panel)
    sent = []
    panel.config_requested.connect(lambda c: sent.append((time.monotonic(), c)))
    return panel, sent


@pytest.mark.parametrize("seed", range(3))
def test_a_short_drag_sends_one_config_the_last_value(qtbot, seed):
    from widgets.scan_panel import SEND_INTERVAL_MS

    rng = np.random.default_rng(seed)
    panel, sent = _panel(qtbot)
    name = ("beta_min_cdeg", "alpha_max_cdeg", "settle_ms")[seed]
    editor = panel.editors[name]
    target = int(rng.integers(0, editor.slider.maximum() + 1))
    drag_slider(editor.slider, target, steps=int(rng.integers(6, 16)), step_ms=20)
    assert editor.slider.value() != editor.slider.minimum() or target == 0
    qtbot.wait(2 * SEND_INTERVAL_MS)  # nothing more follows
    field = next(f for f in FIELDS if f.name == name)
    assert [getattr(c, name) for _, c in sent] == [round(editor.value() * field.scale)]


def test_a_drag_that_pauses_sends_the_held_value_then_the_last(qtbot):
    from widgets.scan_panel import PAUSE_MS, SEND_INTERVAL_MS

    panel, sent = _panel(qtbot)
    editor = panel.editors["alpha_max_cdeg"]
    held = []
    editor.slider.sliderMoved.connect(lambda v: held.append(v))
    drag_slider(editor.slider, editor.slider.maximum(), steps=10, step_ms=20,
                hold_after=5, hold_ms=PAUSE_MS + 200)
    qtbot.wait(2 * SEND_INTERVAL_MS)
    values = [c.alpha_max_cdeg for _, c in sent]
    assert len(values) == 2  # the paused value, then the final one: not one per step
    assert values[-1] == round(editor.value() * 100) == 3000
    assert values[0] < values[-1] and values[0] // 100 in held
    assert sent[1][0] - sent[0][0] >= SEND_INTERVAL_MS / 1000 * 0.9


def test_typed_values_go_out_once_they_rest(qtbot):
    panel, sent = _panel(qtbot)
    spin = panel.editors["settle_ms"].spin
    for _ in range(6):  # stepping the spin box six times in a row
        QTest.keyClick(spin, QtCore.Qt.Key_Up)
    qtbot.waitUntil(lambda: bool(sent), timeout=2000)
    qtbot.wait(400)
    assert [c.settle_ms for _, c in sent] == [ScanConfig.DEFAULT.settle_ms + 30]


def test_the_ranges_are_the_robots_limits(qtbot):
    from backend import board

    panel, sent = _panel(qtbot)
    limits = {"beta_min_cdeg": (-board.MIRROR_HALF_WIDTH_CDEG, board.MIRROR_HALF_WIDTH_CDEG),
              "beta_max_cdeg": (-board.MIRROR_HALF_WIDTH_CDEG, board.MIRROR_HALF_WIDTH_CDEG),
              "alpha_min_cdeg": (board.ALPHA_LIMIT_MIN_CDEG, board.ALPHA_LIMIT_MAX_CDEG),
              "alpha_max_cdeg": (board.ALPHA_LIMIT_MIN_CDEG, board.ALPHA_LIMIT_MAX_CDEG),
              "settle_ms": (0, board.SETTLE_MAX_MS)}
    for name, (lo, hi) in limits.items():
        field = next(f for f in FIELDS if f.name == name)
        editor = panel.editors[name]
        editor.slider.setValue(editor.slider.maximum())  # the slider's far end …
        assert round(editor.value() * field.scale) == hi, name  # … is the robot's limit
        editor.slider.setValue(editor.slider.minimum())
        assert round(editor.value() * field.scale) == lo, name
    step = next(f for f in FIELDS if f.name == "alpha_step_cdeg")
    assert round(step.lo * step.scale) == board.ALPHA_STEP_MIN_CDEG
    # Whatever the sliders ask, the robot's own rules leave it as it is.
    from backend.sim.firmware_model import clamp_config

    qtbot.waitUntil(lambda: bool(sent), timeout=2000)
    assert clamp_config(sent[-1][1])[1] == 0
