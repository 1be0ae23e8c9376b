"""The 3D view's empty items cost no GL work, and drawn as soon as they have something."""

from __future__ import annotations

import numpy as np
import pyqtgraph.opengl as gl
from guisupport import qimage_array

from widgets.view3d import View3D


def _painted(monkeypatch) -> dict:
    """Count the calls that reach pyqtgraph's own line and scatter paint, per item."""
    counts: dict = {}
    for cls in (gl.GLLinePlotItem, gl.GLScatterPlotItem):
        paint = cls.paint

        def counted(self, paint=paint):
            counts[id(self)] = counts.get(id(self), 0) + 1
            return paint(self)

        monkeypatch.setattr(cls, "paint", counted)
    return counts


def _render(qtbot, view):
    view.gl.update()
    qtbot.wait(100)
    return view.grab_image()


def test_empty_items_are_not_painted_and_filled_ones_are(qtbot, monkeypatch):
    counts = _painted(monkeypatch)
    view = View3D()
    qtbot.addWidget(view)
    view.resize(480, 360)
    view.show()
    qtbot.waitExposed(view)
    view.set_camera("top")
    empty = _render(qtbot, view)
    assert counts.get(id(view._points), 0) == 0
    items = (view._planar, view._boxes, view._corridor, view._frustum, view._frustum_pending)
    assert all(counts.get(id(item), 0) == 0 for item in items)  # nothing to draw: no GL set-up

    view.set_corridor(np.array([[0.5, -0.4], [2.5, -0.4], [2.5, 0.4], [0.5, 0.4]]), 0.0, 0.5)
    view.set_planar(np.array([[x, y, 0.1] for x in np.linspace(0.5, 2.5, 40)
                              for y in (-1.0, 1.0)], np.float32))
    drawn = _render(qtbot, view)
    assert counts.get(id(view._corridor), 0) > 0 and counts.get(id(view._planar), 0) > 0
    assert counts.get(id(view._frustum), 0) == 0  # still empty
    changed = (np.abs(qimage_array(drawn)[..., :3].astype(np.int16)
                      - qimage_array(empty)[..., :3].astype(np.int16)).max(axis=2) > 30).sum()
    assert changed > 200  # the corridor and the scan reach the screen

    view.set_corridor(None)  # emptied again: no longer drawn
    before = counts[id(view._corridor)]
    gone = _render(qtbot, view)
    assert counts[id(view._corridor)] == before
    assert (qimage_array(gone)[..., :3] != qimage_array(drawn)[..., :3]).any()
