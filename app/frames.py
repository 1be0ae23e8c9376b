"""Draw-ready frames: session snapshots turned into float32 arrays the widgets just upload.

All NumPy work of the display happens here, on the :class:`FramePump`'s thread, never on the
GUI thread: taking the snapshot, moving points from the odometry frame into the robot frame,
level of detail (decimation to a point budget), colouring, and the scan-window frustum.  The
GUI thread receives a finished :class:`Frame` through a queued signal and only calls
``setData``.  Nothing here imports Qt except :class:`FramePump`'s signal carrier.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field, replace

import numpy as np

from backend.geometry import Mount, odom_to_robot
from backend.points import PointSet
from backend.protocol import ScanConfig

_F32 = np.float32

DEFAULT_POINT_BUDGET = 30_000
"""At most this many points are drawn: GLScatterPlotItem costs per point on the GUI thread,
so more are decimated evenly. 30 k (was 100 k until issue 18): on a 2-core Xeon with Mesa
llvmpipe the 100 k budget missed 20 fps at 100 k stored points; 30 k draws 3.4× the frames
with half the stall in the same run (docs/performance.md, view3d)."""

FRUSTUM_REACH_M = 2.5


@dataclass(frozen=True)
class FrameSettings:
    """What the user chose in the 3D view's option row."""

    color_by: str = "height"  # height | range | age
    decay_s: float = 20.0
    point_budget: int = DEFAULT_POINT_BUDGET
    height_range: tuple[float, float] = (0.0, 1.2)
    range_max_m: float = 6.0


@dataclass(frozen=True)
class Frame:
    """Everything one display refresh draws, in the robot frame, float32."""

    robot: str
    xyz: np.ndarray  # (N, 3) drawn points
    rgba: np.ndarray  # (N, 4)
    total_points: int  # points in the decay window before decimation
    planar: np.ndarray | None  # (K, 3) latest 360° planar scan
    frustum: np.ndarray | None  # (S, 3) segment end points of the applied scan window
    # the newest requested window, while the robot has not applied it
    frustum_pending: np.ndarray | None
    boxes_lo: np.ndarray  # (M, 3) obstacle boxes' lower corners (robot frame of the perception)
    boxes_hi: np.ndarray  # (M, 3) upper corners
    boxes_blocking: np.ndarray  # (M,) bool: the obstacle is in the drive corridor
    snapshot: object = field(repr=False)  # the session snapshot this frame came from
    boxes_near: np.ndarray | None = None  # (M,) bool: in or near the drive corridor (None: all)


# -- colour maps (256 × 4 float32 lookup tables) ---------------------------------------------

def _lut(anchors: list[tuple[float, float, float]]) -> np.ndarray:
    stops = np.linspace(0.0, 1.0, len(anchors))
    x = np.linspace(0.0, 1.0, 256)
    lut = np.ones((256, 4), _F32)
    for c in range(3):
        lut[:, c] = np.interp(x, stops, [a[c] for a in anchors])
    return lut


LUTS = {
    # blue (floor) → cyan → green → yellow → red (high)
    "height": _lut(
        [
            (0.15, 0.25, 0.95),
            (0.1, 0.8, 0.95),
            (0.2, 0.9, 0.3),
            (0.98, 0.9, 0.15),
            (0.95, 0.2, 0.15),
        ]
    ),
    # near = warm, far = cool
    "range": _lut([(1.0, 0.35, 0.2), (1.0, 0.85, 0.2), (0.3, 0.9, 0.5), (0.3, 0.55, 1.0)]),
    # newest bright white-cyan → oldest dim blue
    "age": _lut([(0.95, 1.0, 1.0), (0.3, 0.8, 1.0), (0.15, 0.3, 0.6)]),
}


def colour_points(
    xyz: np.ndarray, t: np.ndarray, now: float, settings: FrameSettings
) -> np.ndarray:
    """One RGBA colour per point from its height, horizontal range or age."""
    if settings.color_by == "range":
        value = np.hypot(xyz[:, 0], xyz[:, 1]) / _F32(settings.range_max_m)
    elif settings.color_by == "age":
        value = ((now - t) / max(settings.decay_s, 1e-3)).astype(_F32)
    else:
        lo, hi = settings.height_range
        value = (xyz[:, 2] - _F32(lo)) / _F32(max(hi - lo, 1e-3))
    index = np.clip(value * 255.0, 0, 255).astype(np.intp)
    return LUTS.get(settings.color_by, LUTS["height"])[index]


def decimate(points: PointSet, budget: int) -> PointSet:
    """At most ``budget`` points, evenly strided, always keeping the newest."""
    n = len(points)
    if n <= budget:
        return points
    stride = math.ceil(n / budget)
    return points.select(slice((n - 1) % stride, None, stride))


def scan_frustum(config: ScanConfig, mount: Mount, reach_m: float = FRUSTUM_REACH_M) -> np.ndarray:
    """The volume the mirror sweeps as line segments (pairs of robot-frame points), float32.

    Rays start where they meet the mirror (L = |OH|/cos β) and run to ``reach_m`` of path.
    Drawn: the mirror edge, the far edge at α min and α max, and the four corner rays.
    """
    b0, b1 = sorted((config.beta_min_cdeg / 100.0, config.beta_max_cdeg / 100.0))
    a0, a1 = sorted((config.alpha_min_cdeg / 100.0, config.alpha_max_cdeg / 100.0))
    beta = np.radians(np.linspace(b0, b1, 9))
    near = mount.mirror_offset / np.cos(beta)

    def at(alpha_deg, distance):
        return mount.points_from_samples(np.radians(alpha_deg), beta, distance)

    far_lo, far_hi = at(a0, reach_m), at(a1, reach_m)
    mirror = at(a0, near)
    segments = []
    for ring in (far_lo, far_hi, mirror):
        segments.append(np.stack([ring[:-1], ring[1:]], 1))
    for end in (0, -1):
        segments.append(np.stack([mirror[[end, end]], np.stack([far_lo[end], far_hi[end]])], 1))
    alphas = np.linspace(a0, a1, 7)
    for end in (0, -1):  # the far corners' vertical arcs
        arc = np.stack(
            [mount.points_from_samples(np.radians(a), beta[[end]], reach_m)[0] for a in alphas]
        )
        segments.append(np.stack([arc[:-1], arc[1:]], 1))
    return np.concatenate(segments).reshape(-1, 3).astype(_F32)


def obstacle_boxes(obstacles) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lo, hi, in_corridor) arrays of perception obstacles, float32 / bool."""
    if not obstacles:
        empty = np.zeros((0, 3), _F32)
        return empty, empty, np.zeros(0, bool)
    lo = np.array([o.lo for o in obstacles], _F32)
    hi = np.array([o.hi for o in obstacles], _F32)
    return lo, hi, np.array([o.in_corridor for o in obstacles], bool)


NEAR_CORRIDOR_M = 0.5
"""An obstacle matters to the drive (and gets a box in the views) when its footprint is in the
corridor or within this of it; the rest — walls to the side, furniture across the room — is
structure, shown by its points, the planar scan and the top view's occupancy."""


def near_corridor(lo: np.ndarray, hi: np.ndarray, polygon: np.ndarray | None,
                  margin_m: float = NEAR_CORRIDOR_M, spacing_m: float = 0.05) -> np.ndarray:
    """(M,) bool: boxes whose footprint comes within ``margin_m`` of the corridor's outline or
    lies inside it.  The outline is sampled every ``spacing_m`` (distances are good to half of
    that); a footprint with the whole corridor inside it counts as near."""
    lo = np.asarray(lo, _F32).reshape(-1, 3)
    hi = np.asarray(hi, _F32).reshape(-1, 3)
    if not len(lo) or polygon is None or len(polygon) < 2:
        return np.zeros(len(lo), bool)
    ring = np.asarray(polygon, np.float64).reshape(-1, 2)
    edges = np.roll(ring, -1, axis=0) - ring
    steps = np.maximum(1, np.ceil(np.hypot(edges[:, 0], edges[:, 1]) / spacing_m)).astype(np.intp)
    k = np.repeat(np.arange(len(ring)), steps)
    f = (np.arange(len(k)) - np.repeat(np.cumsum(steps) - steps, steps)) / np.repeat(steps, steps)
    outline = ring[k] + edges[k] * f[:, None]  # (P, 2)
    dx = np.maximum(
        np.maximum(lo[:, None, 0] - outline[None, :, 0], outline[None, :, 0] - hi[:, None, 0]), 0.0
    )
    dy = np.maximum(
        np.maximum(lo[:, None, 1] - outline[None, :, 1], outline[None, :, 1] - hi[:, None, 1]), 0.0
    )
    near = (dx * dx + dy * dy).min(axis=1) <= margin_m * margin_m
    inside = _inside(ring, (lo[:, :2] + hi[:, :2]) / 2)  # a small box well inside the corridor
    return near | inside


def _inside(ring: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Points inside a polygon (even-odd rule), vectorised over points and edges."""
    x, y = xy[:, None, 0], xy[:, None, 1]
    x0, y0 = ring[None, :, 0], ring[None, :, 1]
    x1, y1 = np.roll(ring, -1, axis=0)[None, :, 0], np.roll(ring, -1, axis=0)[None, :, 1]
    crosses = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        at = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return ((crosses & (x < at)).sum(axis=1) % 2) == 1


def build_points(points: PointSet, pose: tuple[float, float, float], now: float,
                 settings: FrameSettings) -> tuple[np.ndarray, np.ndarray, int]:
    """(xyz, rgba, total): decay-window points in the robot frame, decimated and coloured."""
    if len(points) and points.strided_from is None:
        recent = points.select(points.t >= now - settings.decay_s)
        total = len(recent)
    else:  # already cut to the decay window and strided by the session's snapshot
        recent, total = points, points.represented
    shown = decimate(recent, settings.point_budget)
    xyz = odom_to_robot(shown.xyz, *pose) if len(shown) else np.zeros((0, 3), _F32)
    rgba = colour_points(xyz, shown.t, now, settings) if len(shown) else np.zeros((0, 4), _F32)
    return xyz, rgba, total


class FramePump:
    """Builds frames for one robot session at ≤ ``rate_hz`` on its own thread.

    ``snapshot_fn()`` returns the session snapshot; ``frame_fn(snapshot, settings)`` turns it
    into a :class:`Frame`; ``deliver(frame)`` hands it over (the bridge's queued signal);
    ``on_error(text)`` is told once, in one line, when building frames starts failing;
    a ``frame_fn`` that returns None has nothing to show this time (nothing is delivered).
    A frame is only built after the previous one was consumed (:meth:`consumed`), so a slow
    GUI gets fewer frames instead of a growing queue.
    """

    def __init__(self, snapshot_fn, frame_fn, deliver, on_error=None, rate_hz: float = 30.0):
        self._snapshot_fn = snapshot_fn
        self._frame_fn = frame_fn
        self._deliver = deliver
        self._on_error = on_error
        self._period = 1.0 / rate_hz
        self._settings = FrameSettings()
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._ready.set()
        self._thread: threading.Thread | None = None
        self.error: str = ""

    @property
    def settings(self) -> FrameSettings:
        return self._settings

    def update_settings(self, **changes) -> None:
        self._settings = replace(self._settings, **changes)  # swapped whole: no lock needed

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="frame pump", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        self._ready.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    def consumed(self) -> None:
        """The GUI has drawn the last frame: the next one may be built."""
        self._ready.set()

    def _run(self) -> None:
        next_due = time.monotonic()
        while not self._stop.is_set():
            if not self._ready.wait(0.5):
                continue
            delay = next_due - time.monotonic()
            if delay > 0 and self._stop.wait(delay):
                break
            next_due = max(next_due + self._period, time.monotonic())
            if self._stop.is_set():
                break
            try:
                frame = self._frame_fn(self._snapshot_fn(), self._settings)
            except Exception as exc:  # keep drawing the last frame; say why once
                message = f"display frame failed: {type(exc).__name__}: {exc}"
                if message != self.error:
                    self.error = message
                    if self._on_error is not None:
                        self._on_error(message)
                continue
            self.error = ""
            if frame is None:  # the frame function has nothing new to show this time
                continue
            self._ready.clear()
            self._deliver(frame)


__all__ = [
    "Frame",
    "FrameSettings",
    "FramePump",
    "build_points",
    "colour_points",
    "decimate",
    "near_corridor",
    "obstacle_boxes",
    "scan_frustum",
    "DEFAULT_POINT_BUDGET",
    "NEAR_CORRIDOR_M",
]
