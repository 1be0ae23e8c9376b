"""The GL view really renders: points and obstacle boxes show up in its framebuffer; the top
view draws the planar scan and the occupancy image."""

from __future__ import annotations

import numpy as np
import pytest
from guisupport import connect_sim, non_background, qimage_array, snapshot
from PySide6 import QtCore


def _render(qtbot, window):
    window.view3d.gl.update()
    qtbot.wait(50)
    return window.view3d.grab_image()


def _changed_pixels(a, b, tolerance=30) -> int:
    return int((np.abs(qimage_array(a)[..., :3].astype(np.int16)
                       - qimage_array(b)[..., :3].astype(np.int16)).max(axis=2) > tolerance).sum())


def test_framebuffer_shows_points_and_obstacle_boxes(qtbot, window):
    connect_sim(qtbot, window)
    window.view3d.set_camera("iso")
    # The demo room has furniture in front of the robot: perception reports it as obstacles.
    qtbot.waitUntil(
        lambda: window.view3d.box_count > 0 and window.view3d.point_count > 1500, timeout=20000
    )
    window.view3d.freeze_action.trigger()  # hold the picture: only what the test hides changes
    scenes, frames = window.scenes_drawn, window.frames_drawn
    qtbot.waitUntil(lambda: window.frames_drawn > frames + 3, timeout=5000)  # status stays live …
    assert window.scenes_drawn == scenes  # … the picture does not

    full = _render(qtbot, window)
    assert full.width() > 300 and full.height() > 200
    assert non_background(full) > 2000  # a black or empty view fails here

    points_item, boxes_item = window.view3d._points, window.view3d._boxes
    points_item.setVisible(False)
    without_points = _render(qtbot, window)
    points_item.setVisible(True)
    boxes_item.setVisible(False)
    without_boxes = _render(qtbot, window)
    boxes_item.setVisible(True)
    points_px, boxes_px = (
        _changed_pixels(full, without_points),
        _changed_pixels(full, without_boxes),
    )
    assert points_px > 2000  # the points are drawn (≈ 7000 px here) …
    assert boxes_px > 1000  # … and so are the obstacle boxes near the path (≈ 2000 px, 6 boxes)

    window.view3d.freeze_action.trigger()  # unfreeze: the picture is live again
    qtbot.waitUntil(lambda: window.scenes_drawn > scenes + 3, timeout=5000)


def test_level_of_detail_caps_the_points_drawn(qtbot, window):
    connect_sim(qtbot, window)
    qtbot.waitUntil(lambda: window.view3d.point_count > 1500, timeout=20000)
    window.view3d._budget.setValue(10)  # the option row's "Max 10 k": the terminal follows it
    assert window.terminal._settings.point_budget == 10_000
    window.terminal.set_view_options(point_budget=500)  # below the row's minimum, for a small scene
    qtbot.waitUntil(lambda: 250 <= window.view3d.point_count <= 500, timeout=5000)
    assert window.view3d.count_label.text().startswith(f"{window.view3d.point_count:,} of ")
    assert non_background(_render(qtbot, window)) > 200


def test_top_view_draws_planar_scan_and_occupancy(qtbot, window):
    connect_sim(qtbot, window)
    qtbot.waitUntil(lambda: window.topview.scan_count > 100, timeout=20000)

    def occupancy_has(*cells):
        image = window.topview._occupancy.image
        return image is not None and all((image == c).any() for c in cells)

    qtbot.waitUntil(lambda: occupancy_has(2), timeout=20000)  # obstacle cells (the walls)
    assert non_background(window.topview.grab().toImage()) > 2000
    cells = int((window.topview._occupancy.image == 2).sum())
    for item in (window.topview._scan, window.topview._boxes, window.topview._blocking):
        item.setVisible(False)  # leave only the occupancy image on the plot
    grab = qimage_array(window.topview.grab().toImage())[..., :3].astype(np.int16)
    obstacle_colour = np.abs(grab - np.array((235, 80, 50), np.int16)).max(axis=2) < 25
    assert obstacle_colour.sum() >= min(cells, 50)  # the occupancy image is really drawn


@pytest.mark.parametrize("seed", range(4))
def test_top_view_draws_the_robots_left_on_the_left_under_its_own_y(qtbot, seed):
    from widgets.topview import TopView

    rng = np.random.default_rng(seed)
    view = TopView()
    qtbot.addWidget(view)
    view.resize(300, 360)
    view.show()
    qtbot.waitExposed(view)
    y = float(rng.uniform(0.6, 2.0)) * (1 if seed % 2 == 0 else -1)  # left of the robot for y > 0
    x = float(rng.uniform(0.5, 3.0))
    lo, hi = (
        np.array([[x - 0.1, y - 0.1, 0.0]], np.float32),
        np.array([[x + 0.1, y + 0.1, 0.3]], np.float32),
    )
    view.set_boxes(lo, hi, np.array([True]))  # drawn red
    grid = np.zeros((140, 140), np.uint8)  # 5 cm cells around the robot, origin at (−3.5, −3.5)
    iy, ix = int((y + 3.5) / 0.05), int((x + 3.5) / 0.05)
    grid[iy, ix] = 2  # an obstacle cell at (x, y)
    view.set_occupancy(grid, (-3.5, -3.5), 0.05)
    qtbot.wait(50)

    vb = view.getPlotItem().getViewBox()
    robot_px = vb.mapViewToScene(QtCore.QPointF(0.0, 0.0)).x()
    box_px = vb.mapViewToScene(QtCore.QPointF(*_centre_of(view._blocking))).x()
    assert (box_px < robot_px) == (y > 0)  # +y (the robot's left) is drawn left
    # The axis reads robot y where the box is: the view coordinate under it is +y, not −y.
    assert vb.mapSceneToView(QtCore.QPointF(box_px, 0.0)).x() == pytest.approx(y, abs=0.01)
    ticks = list(view.getPlotItem().getAxis("bottom").tickValues(*vb.viewRange()[0], 300)[0][1])
    left_tick = vb.mapViewToScene(QtCore.QPointF(max(ticks), 0.0)).x()
    assert left_tick < robot_px  # the largest tick value is on the left

    # Pixels: the red outline and the occupancy cell sit on the same side as the box.
    image = qimage_array(view.grab().toImage())[..., :3].astype(np.int16)
    red = np.abs(image - np.array((255, 60, 40), np.int16)).max(axis=2) < 40
    cell = np.abs(image - np.array((235, 80, 50), np.int16)).max(axis=2) < 20
    robot_col = view.mapFromScene(QtCore.QPointF(robot_px, 0.0)).x()
    for mask in (red, cell):
        cols = np.nonzero(mask.any(axis=0))[0]
        assert len(cols), "drawn"
        assert (cols.mean() < robot_col) == (y > 0)


def _centre_of(item):
    xs, ys = item.getData()
    return float(np.mean(xs)), float(np.mean(ys))


def test_the_two_point_counts_say_what_they_count(qtbot, window):
    import re

    connect_sim(qtbot, window)
    qtbot.waitUntil(lambda: window.telemetry.values["points"].text() != "—", timeout=10000)
    window.view3d.freeze_action.trigger()  # hold the drawn count still while reading both
    qtbot.wait(100)
    shown = re.fullmatch(r"([\d,]+) points shown · last 20 s", window.view3d.count_label.text())
    assert shown, window.view3d.count_label.text()  # the status bar: what is drawn, of which window
    assert int(shown[1].replace(",", "")) == window.view3d.point_count
    assert window.telemetry.titles["points"].text() == "3D points received"
    received = re.fullmatch(r"([\d,]+) since connecting", window.telemetry.values["points"].text())
    assert received, window.telemetry.values["points"].text()  # the telemetry: every one so far
    assert int(received[1].replace(",", "")) <= snapshot(window).stats.points
    window.view3d.freeze_action.trigger()


def test_default_level_of_detail_is_the_frame_builders(window):
    from app.frames import DEFAULT_POINT_BUDGET

    # the option row starts at the default budget, and the terminal draws with it
    assert window.view3d.options()["point_budget"] == DEFAULT_POINT_BUDGET == 30_000
    assert window.terminal._settings.point_budget == DEFAULT_POINT_BUDGET
