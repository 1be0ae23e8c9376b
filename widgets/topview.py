"""The 2D top view: occupancy image, the 360° planar scan, obstacles, corridor and the robot.

Robot frame (x forward drawn up, y left drawn left), metres.  The plot's horizontal axis *is*
robot y, inverted (+y on the left), so its ticks read y: a box at y = +1.2 sits over "1.2",
left of the robot.  The occupancy grid is an ``ImageItem`` (one texture, cheap at any point
count); only the planar scan (a few hundred points a rotation) is a scatter.  Like the 3D view
it only draws float32 arrays it is given.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtGui, QtWidgets

_F32 = np.float32

# Occupancy cell classes (backend.perception CELL_*: 0 unknown, 1 floor, 2 obstacle,
# 3 overhead) → RGBA.  Unknown stays transparent; other values are drawn grey.
_OCCUPANCY_LUT = np.full((256, 4), (120, 120, 120, 160), np.uint8)
_OCCUPANCY_LUT[0] = (0, 0, 0, 0)
_OCCUPANCY_LUT[1] = (44, 70, 78, 255)  # floor seen: free
_OCCUPANCY_LUT[2] = (235, 80, 50, 255)  # obstacle in the robot's height band
_OCCUPANCY_LUT[3] = (130, 100, 200, 255)  # overhead only: passable


def _rect_segments(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x/y of axis-aligned rectangles as segment pairs in *plot* coordinates (horizontal = robot
    y, on an inverted axis; vertical = robot x)."""
    lo = np.asarray(lo, _F32).reshape(-1, 3)
    hi = np.asarray(hi, _F32).reshape(-1, 3)
    corners = np.stack([
        np.stack([lo[:, 0], lo[:, 1]], 1), np.stack([hi[:, 0], lo[:, 1]], 1),
        np.stack([hi[:, 0], hi[:, 1]], 1), np.stack([lo[:, 0], hi[:, 1]], 1),
    ], 1)  # (M, 4, 2) robot x, y
    pairs = np.stack([corners, np.roll(corners, -1, axis=1)], 2).reshape(-1, 2)
    return pairs[:, 1], pairs[:, 0]  # plot x = robot y, plot y = robot x


class TopView(pg.PlotWidget):
    """Plan view around the robot.  Feed it with the ``set_*`` methods."""

    def __init__(self, parent=None):
        super().__init__(parent, background=(22, 26, 34))
        self.setAspectLocked(True)
        self.showGrid(x=True, y=True, alpha=0.25)
        self.setLabel("bottom", "← left   y (m)   right →")
        self.getPlotItem().invertX(True)  # +y (the robot's left) on the left, and the ticks say so
        self.setLabel("left", "forward x (m)")
        self.getPlotItem().hideButtons()
        self._occupancy = pg.ImageItem(axisOrder="row-major")
        self._occupancy.setLookupTable(_OCCUPANCY_LUT)
        self._occupancy.setLevels((0, 255))
        self.addItem(self._occupancy)
        self._corridor = pg.PlotDataItem(pen=pg.mkPen((60, 240, 115), width=2))
        self._boxes = pg.PlotDataItem(pen=pg.mkPen((255, 180, 50), width=2), connect="pairs")
        self._blocking = pg.PlotDataItem(pen=pg.mkPen((255, 60, 40), width=3), connect="pairs")
        self._scan = pg.ScatterPlotItem(size=3, pen=None, brush=pg.mkBrush(120, 220, 255))
        robot = QtWidgets.QGraphicsRectItem(-0.15, -0.175, 0.30, 0.35)
        robot.setPen(pg.mkPen((70, 140, 245), width=2))
        robot.setBrush(QtGui.QBrush(QtGui.QColor(70, 140, 245, 90)))
        self._robot = robot
        for item in (self._corridor, self._boxes, self._blocking, self._scan):
            self.addItem(item)
        self.addItem(robot)
        self.setRange(xRange=(-3, 3), yRange=(-1.5, 4.5))
        self.scan_count = 0
        self.box_count = 0

    def set_robot_size(self, length: float, width: float) -> None:
        self._robot.setRect(QtCore.QRectF(-width / 2, -length / 2, width, length))

    def set_scan(self, xy: np.ndarray | None) -> None:
        """The latest 360° planar scan, (N, 2) or (N, 3) float32 in the robot frame."""
        if xy is None or len(xy) == 0:
            self._scan.setData(x=np.zeros(0, _F32), y=np.zeros(0, _F32))
            self.scan_count = 0
            return
        self._scan.setData(x=xy[:, 1], y=xy[:, 0])
        self.scan_count = len(xy)

    def set_occupancy(
        self, grid: np.ndarray | None, origin_xy=(0.0, 0.0), resolution_m: float = 0.05
    ) -> None:
        """Occupancy grid ``grid[iy, ix]`` (uint8 cell classes) in the robot frame.

        ``origin_xy`` is the robot-frame (x, y) of the corner of cell [0, 0].
        """
        if grid is None or grid.size == 0:
            self._occupancy.clear()
            return
        # Image rows go up the plot (robot +x), columns along the plot's x (robot y).
        self._occupancy.setImage(np.ascontiguousarray(grid.T), autoLevels=False, levels=(0, 255))
        ny, nx = grid.shape
        x0, y0 = float(origin_xy[0]), float(origin_xy[1])
        self._occupancy.setRect(QtCore.QRectF(y0, x0, ny * resolution_m, nx * resolution_m))

    def set_boxes(self, lo: np.ndarray, hi: np.ndarray, in_corridor=None) -> None:
        """Obstacle outlines; those in the corridor (``in_corridor`` mask) are drawn red."""
        lo = np.asarray(lo, _F32).reshape(-1, 3)
        hi = np.asarray(hi, _F32).reshape(-1, 3)
        blocking = np.zeros(len(lo), bool) if in_corridor is None else np.asarray(in_corridor, bool)
        for item, mask in ((self._boxes, ~blocking), (self._blocking, blocking)):
            if mask.any():
                x, y = _rect_segments(lo[mask], hi[mask])
                item.setData(x=x, y=y)
            else:
                item.setData(x=np.zeros(0), y=np.zeros(0))
        self.box_count = len(lo)

    def set_corridor(self, polygon: np.ndarray | None) -> None:
        if polygon is None or len(polygon) < 2:
            self._corridor.setData(x=np.zeros(0), y=np.zeros(0))
            return
        ring = np.vstack([polygon, polygon[:1]]).astype(_F32)
        self._corridor.setData(x=ring[:, 1], y=ring[:, 0])
