"""Walls read as structure, obstacles near the path as boxes: after the robot turns, the walls
of a room break into many flat boxes (perception tiles long clusters); the views box only what
is in or near the drive corridor, unless the user asks for every box."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.frames import NEAR_CORRIDOR_M, FrameSettings, near_corridor
from app.scene import build_frame
from backend.geometry import Mount
from backend.perception import Perception, PerceptionParams, corridor_polygon
from backend.points import KIND_PLANAR, PointSet


def _room(rng, heading: float) -> np.ndarray:
    """Odometry-frame points: three walls of a 4 × 7 m room seen in the scan plane (z 0.15 m),
    the front one also higher up, and three boxes placed for a robot at the origin turned to
    ``heading``: ahead, beside its path, across the room."""
    parts = []
    for (x0, y0), (x1, y1) in (((-3, 2), (4, 2)), ((-3, -2), (4, -2)), ((4, -2), (4, 2))):
        s = np.linspace(0, 1, int(math.hypot(x1 - x0, y1 - y0) / 0.02))
        parts.append(np.stack([x0 + s * (x1 - x0), y0 + s * (y1 - y0), np.full_like(s, 0.15)], 1))
    s = np.linspace(-2, 2, 200)
    for z in (0.4, 0.7, 1.0):
        parts.append(np.stack([np.full_like(s, 4.0), s, np.full_like(s, z)], 1))
    c, s_ = math.cos(heading), math.sin(heading)
    for rx, ry in ((1.2, 0.0), (1.0, -0.6), (2.5, 1.3)):  # 0.3 m boxes, 0.1 … 0.4 m high
        g = rng.uniform(-0.15, 0.15, (300, 2))
        cx, cy = c * rx - s_ * ry, s_ * rx + c * ry  # robot frame → odometry frame
        parts.append(np.column_stack([cx + g[:, 0], cy + g[:, 1], rng.uniform(0.1, 0.4, 300)]))
    return np.concatenate(parts).astype(np.float32)


def _frame(heading: float, seed: int):
    rng = np.random.default_rng(seed)
    xyz = _room(rng, heading)
    points = PointSet(xyz, np.full(len(xyz), 1.0), np.zeros(len(xyz), np.uint32),
                      np.full(len(xyz), KIND_PLANAR, np.uint8))
    pose = (0.0, 0.0, heading)
    result = Perception(PerceptionParams(max_age_s=60.0, range_m=6.0)).update(points, pose, 1.0)
    snap = SimpleNamespace(points=points, pose=pose, t=1.0, planar=None, perception=result,
                           config=SimpleNamespace(applied=None, pending={}))
    return build_frame("r", snap, FrameSettings(), Mount())


def _gap(lo, hi, polygon) -> float:
    """Brute force: the distance between a box's footprint and the corridor's outline (0 inside),
    from both outlines sampled every 5 mm."""
    def ring(points):
        points = np.asarray(points, float)
        out = []
        for a, b in zip(points, np.roll(points, -1, axis=0), strict=False):
            n = max(2, int(np.hypot(*(b - a)) / 0.005))
            out.append(a + (b - a) * np.linspace(0, 1, n)[:, None])
        return np.concatenate(out)

    rect = ring([(lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1])])
    outline = ring(polygon)
    inside = ((outline[:, 0] >= lo[0]) & (outline[:, 0] <= hi[0]) & (outline[:, 1] >= lo[1])
              & (outline[:, 1] <= hi[1])).any()
    if inside:
        return 0.0
    d = np.hypot(rect[:, None, 0] - outline[None, :, 0], rect[:, None, 1] - outline[None, :, 1])
    return float(d.min())


@pytest.mark.parametrize("heading_deg, seed", [(0, 0), (30, 1), (55, 2), (-40, 3)])
def test_only_obstacles_near_the_path_are_boxed(qtbot, window, heading_deg, seed):
    frame = _frame(math.radians(heading_deg), seed)
    everything = len(frame.boxes_lo)
    polygon = frame.snapshot.perception.corridor.polygon
    window._show_scene(frame)
    shown = window.view3d.box_count
    assert everything >= 10  # the walls came apart in tiles …
    assert 1 <= shown <= 5  # … but what is drawn is the box ahead and what is beside the path
    assert window.topview.box_count == shown  # the top view draws the same ones
    near = frame.boxes_near
    for lo, hi, n, blocking in zip(
        frame.boxes_lo, frame.boxes_hi, near, frame.boxes_blocking, strict=False
    ):
        gap = _gap(lo, hi, polygon)
        assert n == (blocking or gap <= NEAR_CORRIDOR_M) or abs(gap - NEAR_CORRIDOR_M) < 0.03, (
            lo,
            hi,
            gap,
        )
    assert frame.boxes_blocking.any() and near[frame.boxes_blocking].all()  # the box ahead is red

    window.view3d._all_boxes.setChecked(True)  # the user asks for every box: shown at once
    assert window.view3d.box_count == everything and window.topview.box_count == everything
    window.view3d._all_boxes.setChecked(False)
    assert window.view3d.box_count == shown
    assert window.view3d.options()["all_boxes"] is False  # remembered with the view's options


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-2.0, 2.0),
    st.booleans(),
    st.booleans(),
    st.lists(
        st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(0.02, 1.5), st.floats(0.02, 1.5)),
        min_size=1,
        max_size=12,
    ),
)
def test_near_corridor_agrees_with_brute_force(curvature, in_place, reverse, boxes):
    polygon = corridor_polygon(curvature, PerceptionParams(), in_place, reverse)
    lo = np.array([(x, y, 0.0) for x, y, _, _ in boxes], np.float32)
    hi = np.array([(x + w, y + d, 0.5) for x, y, w, d in boxes], np.float32)
    near = near_corridor(lo, hi, polygon)
    for k in range(len(lo)):
        gap = _gap(lo[k], hi[k], polygon)
        if abs(gap - NEAR_CORRIDOR_M) > 0.03:  # the sampled outline is good to a few cm
            assert near[k] == (gap <= NEAR_CORRIDOR_M), (lo[k], hi[k], gap)
