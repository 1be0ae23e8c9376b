"""Display pacing: frames are drawn from the event loop's idle point (the newest one, once),
the top view and the telemetry plot are redrawn at their own lower rates, and still show the
newest data when their period has passed."""

from __future__ import annotations

import gc
from types import SimpleNamespace

import numpy as np

import app.window as window_module
from app.frames import Frame
from app.terminal import Terminal
from app.window import TOPVIEW_PERIOD_S, freeze_startup_heap
from widgets.telemetry_panel import PLOT_PERIOD_S, TelemetryPanel


def _frame(n_points: int, n_planar: int, robot: str = "r") -> Frame:
    rng = np.random.default_rng(n_points)
    xyz = rng.random((n_points, 3), dtype=np.float32)
    rgba = np.ones((n_points, 4), np.float32)
    planar = rng.random((n_planar, 3), dtype=np.float32)
    empty = np.zeros((0, 3), np.float32)
    return Frame(robot, xyz, rgba, n_points, planar, None, None, empty, empty, np.zeros(0, bool),
                 SimpleNamespace(perception=None))


def test_top_view_is_redrawn_at_most_every_period_and_catches_up(window, monkeypatch):
    clock = [100.0]
    monkeypatch.setattr(window_module.time, "monotonic", lambda: clock[0])
    window._show_scene(_frame(50, 5))
    assert (window.view3d.point_count, window.topview.scan_count) == (50, 5)
    clock[0] += TOPVIEW_PERIOD_S * 0.6
    window._show_scene(_frame(60, 7))  # the 3D view takes every frame …
    assert (window.view3d.point_count, window.topview.scan_count) == (60, 5)  # … the top view waits
    clock[0] += TOPVIEW_PERIOD_S * 0.6
    window._show_scene(_frame(70, 9))  # a period after its last redraw: the newest scan is shown
    assert (window.view3d.point_count, window.topview.scan_count) == (70, 9)
    assert window.scenes_drawn == 3


def test_frames_are_drawn_from_the_loop_newest_only(qtbot):
    terminal = Terminal()
    try:
        terminal.selected = "r"
        drawn = []
        terminal.frame_ready.connect(drawn.append)
        first, second = _frame(10, 1), _frame(20, 2)
        terminal._on_frame(first)
        terminal._on_frame(second)  # arrived before the loop ran: only the newest is drawn
        assert drawn == []  # not drawn inside the signal's slot
        qtbot.waitUntil(lambda: len(drawn) == 1, timeout=2000)
        qtbot.wait(50)
        assert drawn == [second]
        terminal._on_frame(_frame(30, 3, robot="other"))  # not the selected robot: not shown
        qtbot.wait(50)
        assert len(drawn) == 1
    finally:
        terminal.close()


def test_telemetry_plot_redraws_once_a_period_with_every_sample(qtbot):
    panel = TelemetryPanel()
    qtbot.addWidget(panel)
    for k in range(10):  # 10 Hz for just under a period: drawn once, at the first sample
        panel.add_rates(k * PLOT_PERIOD_S / 10, 2000.0 + k, 7.5)
    assert len(panel._samples_curve.getData()[0]) == 1
    panel.add_rates(PLOT_PERIOD_S, 3000.0, 7.5)  # a period later: every sample so far is drawn
    x, y = panel._samples_curve.getData()
    assert len(x) == 11 and y.max() == 30.0
    y_top = panel.plot.getPlotItem().getViewBox().viewRange()[1][1]
    assert y_top >= 30.0  # the fixed y range covers the data


def test_freeze_startup_heap_takes_live_objects_out_of_collection():
    try:
        freeze_startup_heap()
        assert gc.get_freeze_count() > 1000
    finally:
        gc.unfreeze()
