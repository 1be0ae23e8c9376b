"""The 3D view: live points, robot body, obstacle boxes, drive corridor and scan-window frustum.

Everything is drawn in the **robot frame** (x forward, y left, z up, metres, origin on the
floor under the robot's centre), so the robot stays put and the world moves past it — what a
driver wants.  The widget only draws what it is given: float32 arrays prepared off the GUI
thread (``app/frames.py``).  It never decimates, colours or transforms points itself.

A small tool row above the GL area holds the view options (colour mode, decay, point size,
grid/axes, camera presets); changes are announced with :attr:`View3D.options_changed` so the
frame builder can recolour and re-decimate.
"""

from __future__ import annotations

import atexit
import os

import numpy as np
import pyqtgraph.opengl as gl
import shiboken6
from pyqtgraph.opengl.GLViewWidget import GLViewMixin
from PySide6 import QtCore, QtGui, QtOpenGL, QtWidgets

from widgets.status import ElidedLabel, fix_size

NATIVE_GL_WINDOW = os.environ.get("MIRRORSCAN_GL_WIDGET") != "1"
"""Draw the 3D view in a native window of its own (:class:`GLViewWindow` in a window
container) — the default.  ``MIRRORSCAN_GL_WIDGET=1`` in the environment selects pyqtgraph's
QOpenGLWidget instead (e.g. where native child windows misbehave)."""


class GLViewWindow(GLViewMixin, QtOpenGL.QOpenGLWindow):
    """pyqtgraph's GL view (items, camera, mouse orbit / pan / zoom) as a QOpenGLWindow.

    A QOpenGLWidget's frame is a texture the whole top-level window is re-composed with, through
    GL, on every frame — on a software renderer (Mesa llvmpipe) that composition of 1280 × 800
    is a large share of a frame.  A native window swaps only its own surface, and the rest of
    the window is repainted only when it changes.
    """

    def devicePixelRatioF(self) -> float:  # noqa: N802 - what GLViewMixin asks of a widget
        return float(self.devicePixelRatio())

    def rect(self) -> QtCore.QRect:  # what pyqtgraph's text items ask of a widget
        return QtCore.QRect(0, 0, self.width(), self.height())


_CONTAINERS: list = []


@atexit.register
def _delete_containers() -> None:
    # A window container still alive when PySide destroys the QApplication at exit (e.g. a
    # closed window waiting for deleteLater, as in the GUI tests) segfaults there (PySide6
    # 6.12.1, gdb: QWindowContainer::toplevelAboutToBeDestroyed from ~QApplication). Deleting
    # the containers (and with them their GL windows) first avoids it.  Registered after
    # PySide's own exit handler, so it runs before it (atexit is last in, first out).
    for container in _CONTAINERS:
        if shiboken6.Shiboken.isValid(container):
            shiboken6.Shiboken.delete(container)
    _CONTAINERS.clear()


BACKGROUND = (22, 26, 34)
"""Background colour (RGB 0–255): not black, so a view that failed to render cannot pass for one."""

COLOR_MODES = ("height", "range", "age")
LEGEND_BAR_PX = 160

CAMERA_PRESETS = {
    # name: (distance m, elevation deg, azimuth deg, centre in the robot frame)
    "driver": (2.8, 24.0, 180.0, (1.5, 0.0, 0.2)),
    "top": (7.0, 90.0, 180.0, (1.5, 0.0, 0.0)),
    "iso": (6.0, 32.0, 215.0, (1.3, 0.0, 0.2)),
}

_BOX_EDGES = np.array(
    [
        (0, 1),
        (1, 3),
        (3, 2),
        (2, 0),
        (4, 5),
        (5, 7),
        (7, 6),
        (6, 4),
        (0, 4),
        (1, 5),
        (2, 6),
        (3, 7),
    ],
    dtype=np.intp,
)
_F32 = np.float32


def box_edge_segments(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The 12 edges of each axis-aligned box as line-segment end points, (M·24, 3) float32."""
    lo = np.asarray(lo, _F32).reshape(-1, 3)
    hi = np.asarray(hi, _F32).reshape(-1, 3)
    bits = np.array([(i & 1, i >> 1 & 1, i >> 2 & 1) for i in range(8)], dtype=bool)  # corner → hi?
    corners = np.where(bits[None, :, :], hi[:, None, :], lo[:, None, :])  # (M, 8, 3)
    return corners[:, _BOX_EDGES.ravel(), :].reshape(-1, 3).astype(_F32, copy=False)


def _box_mesh(size: tuple[float, float, float], centre: tuple[float, float, float]) -> gl.MeshData:
    sx, sy, sz = size
    cx, cy, cz = centre
    v = np.array(
        [(x, y, z) for z in (-0.5, 0.5) for y in (-0.5, 0.5) for x in (-0.5, 0.5)], dtype=_F32
    )
    v = v * np.array([sx, sy, sz], _F32) + np.array([cx, cy, cz], _F32)
    faces = np.array([
        (0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
        (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3),
    ])
    return gl.MeshData(vertexes=v, faces=faces)


class _Lines(gl.GLLinePlotItem):
    """Line segments that cost nothing while they have none: pyqtgraph sets up the GL state,
    matrices and attribute pointers of an empty item on every frame (≈ 0.3 ms of the GUI
    thread each under llvmpipe), and the frustum, corridor and boxes are often empty."""

    def paint(self):
        if self.pos is not None and len(self.pos):
            super().paint()


class _Points(gl.GLScatterPlotItem):
    """A scatter item that skips its paint while empty (as :class:`_Lines`)."""

    def paint(self):
        if self.pos is not None and len(self.pos):
            super().paint()


class View3D(QtWidgets.QWidget):
    """GL view plus its option row.  Feed it with the ``set_*`` methods (float32 arrays)."""

    freeze_toggled = QtCore.Signal(bool)
    """The user froze (True) or unfroze the display; the robot and its data keep running."""

    options_changed = QtCore.Signal(dict)
    """Emitted with :meth:`options` (colour mode, decay, point size, point budget …) on any
    change."""

    def __init__(self, parent=None):
        super().__init__(parent)
        # self.gl: the GL view (items, camera, grabFramebuffer, frameSwapped); self.gl_widget:
        # the widget it sits in, in the layout (the same object for the QOpenGLWidget).
        if NATIVE_GL_WINDOW:
            self.gl = GLViewWindow()
            self.gl_widget = QtWidgets.QWidget.createWindowContainer(self.gl, self)
            _CONTAINERS[:] = [c for c in _CONTAINERS if shiboken6.Shiboken.isValid(c)] + [
                self.gl_widget
            ]
        else:
            self.gl = self.gl_widget = gl.GLViewWidget()
        self.gl.setBackgroundColor(QtGui.QColor(*BACKGROUND))
        self.gl_widget.setMinimumSize(320, 240)
        # The GL area covers the whole widget: without these, every GL frame also repaints the
        # raster area beneath it (this widget and the main window, ≈ 500 × 570 px) and uploads it
        # again for the window's composition — measured 106 raster repaints in 4 s at 30 fps.
        self.gl_widget.setAttribute(QtCore.Qt.WidgetAttribute.WA_OpaquePaintEvent)
        self.gl_widget.setAttribute(QtCore.Qt.WidgetAttribute.WA_NoSystemBackground)

        self._grid = gl.GLGridItem()
        self._grid.setSize(12, 12)
        self._grid.setSpacing(0.5, 0.5)
        self._grid.setColor((110, 120, 140, 110))
        self._axes = gl.GLAxisItem()
        self._axes.setSize(0.6, 0.6, 0.6)
        self._points = _Points(pos=np.zeros((0, 3), _F32), size=3.0, pxMode=True)
        self._points.setGLOptions("opaque")
        self._robot = gl.GLMeshItem(meshdata=_box_mesh((0.35, 0.30, 0.5), (0.0, 0.0, 0.25)),
                                    color=(0.25, 0.55, 0.95, 0.35), shader="shaded", smooth=False,
                                    glOptions="translucent")
        self._lidar = gl.GLMeshItem(meshdata=_box_mesh((0.07, 0.07, 0.05), (0.0, 0.0, 0.15)),
                                    color=(0.9, 0.9, 0.95, 1.0), shader="shaded", smooth=False)
        self._planar = _Points(pos=np.zeros((0, 3), _F32), size=2.0, pxMode=True,
                                            color=(0.45, 0.85, 1.0, 0.9))
        self._planar.setGLOptions("opaque")
        self._boxes = _Lines(
            pos=np.zeros((0, 3), _F32), mode="lines", width=2.0, antialias=True
        )
        self._boxes.setGLOptions("opaque")
        self._corridor = _Lines(pos=np.zeros((0, 3), _F32), mode="lines", width=2.0,
                                           color=(0.2, 0.95, 0.45, 0.9), antialias=True)
        self._frustum = _Lines(pos=np.zeros((0, 3), _F32), mode="lines", width=1.0,
                                          color=(1.0, 0.85, 0.2, 0.7), antialias=True)
        self._frustum_pending = _Lines(
            pos=np.zeros((0, 3), _F32),
            mode="lines",
            width=1.0,
            color=(0.75, 0.75, 0.8, 0.45),
            antialias=True,
        )
        for item in (
            self._grid,
            self._axes,
            self._lidar,
            self._points,
            self._planar,
            self._boxes,
            self._corridor,
            self._frustum,
            self._frustum_pending,
            self._robot,
        ):
            self.gl.addItem(item)
        self.point_count = 0
        self.box_count = 0

        self._color_by = QtWidgets.QComboBox()
        self._color_by.addItems([f"by {m}" for m in COLOR_MODES])
        self._color_by.setToolTip("Colour the points by height, range from the robot, or age")
        self._decay = QtWidgets.QDoubleSpinBox()
        self._decay.setRange(1.0, 600.0)
        self._decay.setDecimals(0)
        self._decay.setValue(20.0)
        self._decay.setSuffix(" s")
        self._decay.setToolTip("Decay: points older than this are not drawn")
        self._size = QtWidgets.QDoubleSpinBox()
        self._size.setRange(1.0, 10.0)
        self._size.setSingleStep(1.0)
        self._size.setDecimals(0)
        self._size.setValue(3.0)
        self._size.setSuffix(" px")
        self._size.setToolTip("Point size")
        self._budget = QtWidgets.QSpinBox()
        self._budget.setRange(10, 1000)
        self._budget.setSingleStep(10)
        self._budget.setValue(30)  # app/frames.py DEFAULT_POINT_BUDGET, in thousands
        self._budget.setSuffix(" k")
        self._budget.setToolTip("Level of detail: at most this many thousand points are drawn;\n"
                                "more are thinned evenly (lower it if the view is sluggish)")
        self._show_grid = QtWidgets.QCheckBox("Grid")
        self._show_grid.setChecked(True)
        self._show_axes = QtWidgets.QCheckBox("Axes")
        self._show_axes.setChecked(True)
        # Not in the option row (no room at 1280 px): the window puts it in its status bar.
        self.count_label = ElidedLabel("no points shown")
        fix_size(self.count_label, "100,000 of 1,000,000 points shown · last 600 s")
        self.count_label.setToolTip(
            '3D points drawn in the view: those of the decay window ("last 20 s"),\n'
            'thinned to the level of detail ("100,000 of 412,000")'
        )

        # A tool bar, not a plain row: on a narrow window its last items fold into a "»" menu
        # instead of forcing the window wider.  Prefixes instead of labels keep it short.
        row = QtWidgets.QToolBar("3D view options")
        row.setIconSize(QtCore.QSize(16, 16))
        for prefix, box in (("decay ", self._decay), ("size ", self._size), ("max ", self._budget)):
            box.setPrefix(prefix)
        for widget in (self._color_by, self._decay, self._size, self._budget, self._show_grid,
                       self._show_axes):
            row.addWidget(widget)
        row.addSeparator()
        self.preset_buttons = {}
        for name in CAMERA_PRESETS:
            def preset(n: str = name) -> None:
                self.set_camera(n)

            action = row.addAction(name.capitalize(), preset)
            action.setToolTip(f"Camera preset: {name}")
            self.preset_buttons[name] = row.widgetForAction(action)
        row.addSeparator()
        self.freeze_action = row.addAction("Freeze")
        self.freeze_action.setCheckable(True)
        self.freeze_action.setToolTip("Hold the picture to look at it; the robot keeps scanning")
        self.freeze_action.toggled.connect(self.freeze_toggled)
        self.options_bar = row

        # The colour legend: a strip under the GL area (a widget over a native GL window would
        # be hidden by it), filled by the window with the lookup table the points are coloured by.
        self.legend = QtWidgets.QWidget()
        strip = QtWidgets.QHBoxLayout(self.legend)
        strip.setContentsMargins(6, 1, 6, 1)
        self.legend_title, self.legend_lo, self.legend_hi = (QtWidgets.QLabel() for _ in range(3))
        self.legend_bar = QtWidgets.QLabel()
        self.legend_bar.setFixedSize(LEGEND_BAR_PX, 10)
        for label in (self.legend_title, self.legend_lo, self.legend_bar, self.legend_hi):
            strip.addWidget(label)
        strip.addStretch(1)
        self._all_boxes = QtWidgets.QCheckBox("All obstacle boxes")
        self._all_boxes.setToolTip(
            "Off: boxes only for what is in or near the drive corridor (red: in it);\n"
            "walls and things away from the path are shown by their points.\n"
            "On: a box for every obstacle perception reports."
        )
        strip.addWidget(self._all_boxes)

        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.setSpacing(0)
        layout.addWidget(row)
        layout.addWidget(self.gl_widget, 1)
        layout.addWidget(self.legend)

        self._color_by.currentIndexChanged.connect(self._emit_options)
        self._decay.valueChanged.connect(self._emit_options)
        self._budget.valueChanged.connect(self._emit_options)
        self._size.valueChanged.connect(self._on_size)
        self._show_grid.toggled.connect(self._grid.setVisible)
        self._show_axes.toggled.connect(self._axes.setVisible)
        self._all_boxes.toggled.connect(self._emit_options)
        self.set_camera("iso")

    # -- options ---------------------------------------------------------------------------
    def options(self) -> dict:
        return {
            "color_by": COLOR_MODES[self._color_by.currentIndex()],
            "decay_s": float(self._decay.value()),
            "point_size": float(self._size.value()),
            "point_budget": int(self._budget.value()) * 1000,
            "grid": self._show_grid.isChecked(),
            "axes": self._show_axes.isChecked(),
            "all_boxes": self._all_boxes.isChecked(),
        }

    def set_options(self, options: dict) -> None:
        """Restore saved options; unknown or bad values are ignored."""
        mode = options.get("color_by")
        if mode in COLOR_MODES:
            self._color_by.setCurrentIndex(COLOR_MODES.index(mode))
        for key, box, scale in (("decay_s", self._decay, 1), ("point_size", self._size, 1),
                                ("point_budget", self._budget, 1000)):
            try:
                value = float(options[key]) / scale
            except (KeyError, TypeError, ValueError):
                continue
            if isinstance(box, QtWidgets.QSpinBox):
                box.setValue(int(value))
            else:
                box.setValue(value)
        for key, check in (
            ("grid", self._show_grid),
            ("axes", self._show_axes),
            ("all_boxes", self._all_boxes),
        ):
            if key in options:
                check.setChecked(str(options[key]).lower() in ("1", "true"))

    def _on_size(self, value: float) -> None:
        self._points.setData(size=float(value))
        self._emit_options()

    def _emit_options(self, *_):
        self.options_changed.emit(self.options())

    def set_colour_scale(self, lut: np.ndarray, title: str, lo_text: str, hi_text: str) -> None:
        """The legend: ``lut`` (256 × 4 float RGBA, 0–1) from ``lo_text`` (left) to ``hi_text``."""
        colours = (np.clip(np.asarray(lut, np.float32)[:, :3], 0.0, 1.0) * 255).astype(np.uint8)
        columns = colours[np.linspace(0, len(colours) - 1, LEGEND_BAR_PX).round().astype(np.intp)]
        rgb = np.ascontiguousarray(np.broadcast_to(columns[None, :, :], (10, LEGEND_BAR_PX, 3)))
        image = QtGui.QImage(
            rgb.data, LEGEND_BAR_PX, 10, 3 * LEGEND_BAR_PX, QtGui.QImage.Format.Format_RGB888
        )
        self.legend_bar.setPixmap(QtGui.QPixmap.fromImage(image.copy()))
        self.legend_title.setText(title)
        self.legend_lo.setText(lo_text)
        self.legend_hi.setText(hi_text)

    def set_camera(self, preset: str) -> None:
        distance, elevation, azimuth, centre = CAMERA_PRESETS[preset]
        self.gl.setCameraPosition(pos=QtGui.QVector3D(*centre), distance=distance,
                                  elevation=elevation, azimuth=azimuth)

    # -- scene -----------------------------------------------------------------------------
    def set_points(self, xyz: np.ndarray, rgba: np.ndarray, total: int | None = None) -> None:
        """Draw these points ((N, 3) and (N, 4) float32); ``total`` = points before decimation."""
        self._points.setData(pos=xyz, color=rgba)
        self.point_count = len(xyz)
        window = f"shown · last {self._decay.value():.0f} s"  # what the number counts
        if total is None or total == len(xyz):
            self.count_label.setText(f"{len(xyz):,} points {window}")
        else:
            self.count_label.setText(f"{len(xyz):,} of {total:,} points {window}")

    def set_planar(self, xyz: np.ndarray | None) -> None:
        """The latest 360° planar scan ((K, 3) float32, robot frame), drawn small and cyan."""
        self._planar.setData(pos=np.zeros((0, 3), _F32) if xyz is None else xyz)

    def set_boxes(self, lo: np.ndarray, hi: np.ndarray, rgba: np.ndarray) -> None:
        """Obstacle boxes: (M, 3) corners and one (M, 4) float32 colour per box (the window
        passes those that matter to the drive, or all of them: :meth:`options` "all_boxes")."""
        segments = box_edge_segments(lo, hi)
        colors = np.repeat(np.asarray(rgba, _F32).reshape(-1, 4), 24, axis=0)
        self._boxes.setData(pos=segments, color=colors if len(colors) else (1.0, 0.3, 0.2, 1.0))
        self.box_count = len(np.asarray(lo).reshape(-1, 3))

    def set_corridor(
        self, polygon: np.ndarray | None, z_min: float = 0.0, z_max: float = 0.0
    ) -> None:
        """The drive corridor: its (K, 2) footprint outline drawn at z_min and z_max, with posts."""
        if polygon is None or len(polygon) < 2:
            self._corridor.setData(pos=np.zeros((0, 3), _F32))
            return
        ring = np.asarray(polygon, _F32).reshape(-1, 2)
        nxt = np.roll(ring, -1, axis=0)
        posts = ring[:: max(1, len(ring) // 8)]  # a few uprights, not one per outline vertex
        k, n = len(ring), len(posts)
        segs = np.empty((2 * k + n, 2, 3), _F32)
        for i, z in enumerate((z_min, z_max)):
            segs[i * k:(i + 1) * k, 0, :2] = ring
            segs[i * k:(i + 1) * k, 1, :2] = nxt
            segs[i * k:(i + 1) * k, :, 2] = z
        segs[2 * k:, 0, :2] = posts
        segs[2 * k:, 1, :2] = posts
        segs[2 * k:, 0, 2] = z_min
        segs[2 * k:, 1, 2] = z_max
        self._corridor.setData(pos=segs.reshape(-1, 3))

    def set_frustum(self, segments: np.ndarray | None, pending: np.ndarray | None = None) -> None:
        """The scan window's frustum as (S, 3) float32 segment end points (pairs), yellow; a
        requested window the robot has not applied yet is drawn faint grey beside it."""
        empty = np.zeros((0, 3), _F32)
        self._frustum.setData(pos=empty if segments is None else segments)
        self._frustum_pending.setData(pos=empty if pending is None else pending)

    def set_robot(self, length: float, width: float, height: float,
                  lidar_xyz: tuple[float, float, float] = (0.0, 0.0, 0.15)) -> None:
        """The robot's body (a see-through box on the floor) and where its LIDAR sits."""
        self._robot.setMeshData(meshdata=_box_mesh((length, width, height), (0.0, 0.0, height / 2)))
        self._lidar.setMeshData(meshdata=_box_mesh((0.07, 0.07, 0.05), lidar_xyz))

    def grab_image(self) -> QtGui.QImage:
        """The rendered GL framebuffer (a plain widget grab shows GL areas black)."""
        return self.gl.grabFramebuffer()
