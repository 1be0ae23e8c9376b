"""At the default 1280×800 everything the panels say is on screen: the scan panel needs no
scrolling (whatever the robot answers), the telemetry legend does not cover its curves, and
the 3D view says what its colours mean."""

from __future__ import annotations

import numpy as np
import pytest
from guisupport import qimage_array
from PySide6 import QtCore

from app.frames import LUTS, FrameSettings
from backend.protocol import ScanConfig


def _rect_in(widget, ancestor) -> QtCore.QRect:
    return QtCore.QRect(widget.mapTo(ancestor, QtCore.QPoint(0, 0)), widget.size())


def test_the_scan_panel_fits_its_dock_with_every_field_clamped(qtbot, window):
    panel = window.scan_panel
    scroll = window.docks["scan"].widget()
    asked = ScanConfig(-2500, 2500, 0, 3000, 1000, 1000, 1, 20)  # long texts in every field
    applied = ScanConfig(-2450, 2450, 100, 2900, 900, 990, 2, 19)
    panel.show_refused(
        "the robot refused the scan config (reason 3), a long line to wrap twice or more"
    )
    panel.show_state(asked, applied, clamped=(1 << len(ScanConfig.FIELD_NAMES)) - 1, applied_id=123)
    qtbot.wait(100)
    assert scroll.verticalScrollBar().maximum() == 0  # no scrolling needed …
    viewport = scroll.viewport()
    for label in [panel.summary, panel.vertical_label, *panel.status.values()]:
        box = _rect_in(label, viewport)
        assert viewport.rect().contains(box), label.text()  # … and every line is inside it
    assert "clamped" in panel.status["alpha_max_cdeg"].text()


@pytest.mark.parametrize("seed", range(2))
def test_the_telemetry_legend_is_off_the_curves(qtbot, window, seed):
    rng = np.random.default_rng(seed)
    telemetry = window.telemetry
    for k in range(120):  # a minute of rates, as high as a fast link gives
        telemetry.add_rates(k * 0.5, float(rng.uniform(0, 4000)), float(rng.uniform(0, 40)))
    qtbot.wait(50)
    plot_item = telemetry.plot.getPlotItem()
    assert plot_item.legend is None  # no legend drawn over the data …
    data_area = plot_item.getViewBox().sceneBoundingRect().toRect()
    data_area.translate(telemetry.plot.mapTo(telemetry, QtCore.QPoint(0, 0)))
    legend = _rect_in(telemetry.legend, telemetry)
    assert telemetry.legend.isVisible() and not legend.intersects(data_area)  # … it sits above it
    assert "samples/s" in telemetry.legend.text() and "slices/s" in telemetry.legend.text()


@pytest.mark.parametrize("mode, lo, hi", [("height", "0 m", "1.2 m"), ("range", "0 m", "6 m"),
                                          ("age", "new", "20 s")])
def test_the_3d_view_has_a_colour_legend(qtbot, window, mode, lo, hi):
    view = window.view3d
    view._color_by.setCurrentIndex(["height", "range", "age"].index(mode))  # the option row
    qtbot.wait(50)
    assert window.terminal.frame_settings.color_by == mode
    assert (view.legend_title.text(), view.legend_lo.text(), view.legend_hi.text()) == (
        mode,
        lo,
        hi,
    )
    bar = qimage_array(view.legend_bar.pixmap().toImage())[..., :3].astype(int)
    lut = (LUTS[mode][:, :3] * 255).astype(int)
    assert np.abs(bar[5, 0] - lut[0]).max() <= 2 and np.abs(bar[5, -1] - lut[-1]).max() <= 2
    assert view.legend.isVisible()
    gl, strip = _rect_in(view.gl_widget, view), _rect_in(view.legend, view)
    assert strip.top() >= gl.bottom()  # under the GL area, not hidden by it
    assert FrameSettings().height_range == (0.0, 1.2)  # what the legend's "by height" numbers say


def test_the_bars_hold_every_label_and_a_new_text_relays_out_nothing(qtbot, window):
    from PySide6 import QtWidgets

    from app.window import link_text
    from backend.links import LinkState

    for bar, parent in (
        (window.connection, window.connection),
        (window.statusBar(), window.statusBar()),
    ):
        widgets = [
            w
            for w in bar.findChildren(QtWidgets.QWidget)
            if w.parentWidget() is parent
            and w.isVisible()
            and not isinstance(w, QtWidgets.QSizeGrip)
        ]
        boxes = [w.geometry() for w in widgets]
        for w, box in zip(widgets, boxes, strict=False):
            # nothing pushed off the bar
            assert parent.rect().contains(box), (type(w).__name__, box)
        for i, a in enumerate(boxes):
            assert not any(a.intersects(b) for b in boxes[i + 1:]), a  # nor laid over another

    requests = []

    class Watch(QtCore.QObject):
        def eventFilter(self, obj, event):
            if event.type() == QtCore.QEvent.LayoutRequest and obj is window:
                requests.append(obj)
            return False

    watch = Watch()
    window.installEventFilter(watch)
    qtbot.wait(50)
    requests.clear()
    for age in range(2, 14):  # a silent robot: the link age ticks once a second
        style, text = link_text(LinkState.LOST, float(age), "")
        window.connection.show_state(style, text)
        window.link_status.setText(f"sim://demo: {text}")
        window.view3d.count_label.setText(f"{1000 + age:,} points shown · last 20 s")
        qtbot.wait(5)
    qtbot.wait(50)
    window.removeEventFilter(watch)
    assert requests == []  # labels repainted, the main window (and its docks) not laid out again
    assert window.connection.state.text() == "link lost 13 s"
