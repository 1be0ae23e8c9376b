"""Which display frames get built: the selected robot's snapshots → draw-ready frames, and
only when there is something new to draw (:class:`SceneGate`).

The frame pump (app.frames.FramePump) calls the gate on its own thread at ≤ 30 Hz; the gate
looks at the session without its points first and builds a frame (:func:`build_frame`) only
when something new arrived, points aged out or the user changed how it is drawn.  Otherwise
the last frame is handed on with the new status and the same arrays, which the window
recognises and neither uploads nor repaints — on a software GL renderer, drawing 30 frames a
second of an unchanged picture took 70–97 % of a core (bench/b_cpu.py).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import TYPE_CHECKING

from app.frames import (
    Frame,
    FrameSettings,
    build_points,
    near_corridor,
    obstacle_boxes,
    scan_frustum,
)
from backend.geometry import Mount, odom_to_robot
from backend.links import LinkState

if TYPE_CHECKING:
    from backend.session import Session


def build_frame(robot: str, snapshot, settings: FrameSettings, mount: Mount,
                now: float | None = None) -> Frame:
    """Turn one session snapshot into a draw-ready frame (runs on the pump's thread); ``now``
    is the link time the points' ages count from (default the snapshot's)."""
    now = snapshot.t if now is None else now
    xyz, rgba, total = build_points(snapshot.points, snapshot.pose, now, settings)
    planar = None
    if snapshot.planar is not None and len(snapshot.planar.xyz):
        planar = odom_to_robot(snapshot.planar.xyz, *snapshot.pose)
    config = snapshot.config
    frustum = scan_frustum(config.applied, mount) if config.applied is not None else None
    pending = config.pending[max(config.pending)] if config.pending else None
    frustum_pending = scan_frustum(pending, mount) if pending is not None else None
    perception = snapshot.perception
    lo, hi, blocking = obstacle_boxes(perception.obstacles if perception is not None else ())
    near = (
        near_corridor(lo, hi, perception.corridor.polygon if perception is not None else None)
        | blocking
    )
    return Frame(
        robot, xyz, rgba, total, planar, frustum, frustum_pending, lo, hi, blocking, snapshot, near
    )


AGEING_REDRAW_S = 1.0
"""With nothing new arriving on a live link, the picture still changes as points age out of
the decay window (or, coloured by age, darken) and out of perception's: redrawn for that at
most once a link-clock second."""
STATUS_PERIOD_S = 0.1
"""A frame whose picture is unchanged carries only the status (link age, mode, figures): at
most 10 a second."""
QUIET_AFTER_S = 0.5
QUIET_LOOK_S = 0.25
"""After QUIET_AFTER_S (wall clock) without anything new, the robot is looked at (and its
status shown) only every QUIET_LOOK_S instead of at the pump's rate: a session snapshot costs
≈ 1.5 ms, a status refresh about as much on the GUI thread; new data is then drawn within
QUIET_LOOK_S."""


def scene_key(snapshot, settings: FrameSettings) -> tuple[tuple, tuple]:
    """(new, ageing): what a frame's drawables are made of, short of the points themselves.

    ``new`` changes when data arrives (points, a planar rotation, a perception of newer data,
    the pose, the config) or the user changes the view's options; ``ageing`` when perception,
    which also runs with no new data (on the link's ticks), lets old points go.  Counters and
    values, not object identities: a backend process's snapshot is a fresh copy each time."""
    stats, config, seen = snapshot.stats, snapshot.config, snapshot.perception
    looked = None
    ageing: tuple[int, ...] = ()
    if seen is not None:
        c = seen.corridor
        looked = (seen.newest_t, c.turn_rad_per_m, c.in_place, c.reverse, c.length_m)
        ageing = (seen.n_points, seen.n_voxels)
    new = (stats.points, stats.planar_scans, looked, snapshot.pose,
           config.applied, config.applied_id, tuple(sorted(config.pending)), settings)
    return new, ageing


class SceneGate:
    """Builds a robot's display frames — the drawables only when there is something new.

    Each call (the frame pump's, ≤ 30 Hz) first takes a snapshot without points.  If nothing
    new arrived (:func:`scene_key`) and nothing has aged out since the last build, the last
    frame is handed on with the new snapshot (its status: link, mode, figures) and the very
    same arrays, which the window recognises and neither uploads nor repaints; at most every
    STATUS_PERIOD_S, and after QUIET_AFTER_S the robot is only looked at every QUIET_LOOK_S.
    Otherwise the full snapshot is taken and the frame built.

    While the link is not connected (lost, reconnecting, closed) the picture holds: the decay
    window stays anchored at the last frame received, so nothing ages out and a silent robot
    costs the GUI — and a software GL rasteriser — nothing; the link state says it is stale.
    """

    def __init__(self, name: str, session: Session, clock=time.monotonic):
        self._name = name
        self._session = session
        self._clock = clock
        self._key: tuple | None = None
        self._frame: Frame | None = None
        self._built_t = -math.inf  # link time of the last build's snapshot
        self._ages_at = math.inf  # link time at which the oldest point drawn leaves the window
        self._built = self._delivered = self._next_look = -math.inf  # wall clock

    def invalidate(self) -> None:
        """Build the next frame whatever the key says (the user changed how it is drawn)."""
        self._key = None
        self._next_look = -math.inf

    def __call__(self, settings: FrameSettings) -> Frame | None:
        """The next frame, or None when there is nothing to show yet (the pump skips it)."""
        session, now, light = self._session, self._clock(), None
        if self._frame is not None and self._key is not None:
            if now < self._next_look:
                return None
            light = session.snapshot(points=False)
            if not self._changed(light, settings, self._key):
                if now - self._built >= QUIET_AFTER_S:
                    self._next_look = now + QUIET_LOOK_S
                if now - self._delivered < STATUS_PERIOD_S:
                    return None
                self._delivered = now
                return replace(self._frame, snapshot=light)
        self._built = self._delivered = now
        held = _held_s(light if light is not None else session.snapshot(points=False))
        snap = session.snapshot(max_age=settings.decay_s + held, max_points=settings.point_budget)
        frame = build_frame(self._name, snap, settings, session.mount, now=snap.t - held)
        self._key, self._frame, self._built_t = scene_key(snap, settings), frame, snap.t
        t = snap.points.t if snap.points is not None else None
        if t is None or not len(t):
            self._ages_at = math.inf
        elif settings.color_by == "age":
            self._ages_at = snap.t
        else:
            self._ages_at = float(t[0]) + settings.decay_s
        return frame

    def _changed(self, light, settings: FrameSettings, key: tuple) -> bool:
        new, ageing = scene_key(light, settings)
        if new != key[0]:
            return True
        if light.link_state is not LinkState.CONNECTED or light.t < self._built_t + AGEING_REDRAW_S:
            return False
        return ageing != key[1] or light.t >= self._ages_at


def _held_s(snapshot) -> float:
    """How far the decay window is held back: since the last frame while the link is down."""
    if snapshot.link_state is LinkState.CONNECTED or not math.isfinite(snapshot.since_last_frame_s):
        return 0.0
    return snapshot.since_last_frame_s
