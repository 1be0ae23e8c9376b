"""The perception cadence: when the session runs `backend.perception` and where its verdict goes.

Perception runs over the rolling store and the latest planar rotation at least every
`period_s` (10 Hz by default) and right after every batch of bytes that brought slices, but
not closer together than `gap_s` — so new 3D data has its obstacle verdict at once, not at the
next tick. On a `LinkHub` an update waits for `hub.when_idle` (no port with bytes waiting), at
most one at a time. `idle_period_s` makes perception on demand: the full rate in AUTO or while
a viewer holds `want()`, a floor update every `idle_period_s` otherwise. While the robot is
silent only a floor of SILENT_PERCEPTION_PERIOD_S remains (only ageing changes the store).
"""
from __future__ import annotations

import math
import random
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from backend.control import Mode
from backend.perception import PerceptionResult, with_planar
from backend.points import PointSet
from backend.session.timing import TIMER_SLACK_S

if TYPE_CHECKING:
    from backend.session.robot import RobotSession

PERCEPTION_PERIOD_S = 0.100     # perception runs at least this often (link clock) …
PERCEPTION_MIN_GAP_S = 0.050    # … and on every slice batch, but not closer together than this
SILENT_PERCEPTION_PERIOD_S = 1.0  # the floor while the robot is lost: only ageing changes the store


class PerceptionCadence:
    """When one session's perception updates run, and the latest verdict."""

    def __init__(self, session: RobotSession, period_s: float, idle_period_s: float | None):
        if not period_s > 0:
            raise ValueError("perception_period_s must be positive")
        if idle_period_s is not None and not idle_period_s > 0:
            raise ValueError("perception_idle_period_s must be positive (or None)")
        self._s = session
        self._lock = session._lock
        self.period_s = float(period_s)
        self.idle_period_s = None if idle_period_s is None else float(idle_period_s)
        self._gap_s = self.period_s * (PERCEPTION_MIN_GAP_S / PERCEPTION_PERIOD_S)
        self.viewers = 0
        self._deferred: float | None = None   # perf_counter of the batch a deferred update is for
        self.result: PerceptionResult | None = None   # the latest verdict
        self.verdict_published = 0.0   # perf_counter when the last verdict was published
        self._planar_set: tuple | None = None   # (Scan, sweeps, PointSet): perception's planar part
        self.next_t = 0.0
        self.last_t = -math.inf
        self._last_batch_t = -math.inf   # the last update a slice batch ran
        # On demand, the first floor period is a fraction of one (by name, reproducibly), so a
        # fleet's floor updates spread over the period instead of coming all in one instant.
        self._phase = (random.Random(session.name).random()
                       if self.idle_period_s is not None else 1.0)

    @property
    def needed(self) -> bool:
        """True while perception runs at its full rate (see RobotSession.perception_needed)."""
        return (self.idle_period_s is None or self.viewers > 0
                or self._s.arbiter.mode is Mode.AUTO)

    def want(self) -> Callable[[], None]:
        """A viewer wants verdicts at the full rate from now on; returns its release."""
        with self._lock:
            self.viewers += 1
        self.next_t = 0.0   # the first verdict comes on the next tick
        self._s._tick_soon()
        released: list[bool] = []

        def release() -> None:
            with self._lock:
                if not released:
                    released.append(True)
                    self.viewers -= 1
        return release

    def update(self, t: float) -> PerceptionResult:
        """One update at link time t (see RobotSession.update_perception)."""
        s = self._s
        max_age = s.perception.params.max_age_s
        planar = s.planar.get()
        sweeps = s.counters.sweeps
        extra = None
        if planar is not None and t - planar.t <= max_age:
            # with_planar(store, …) in the snapshot's own copy; the planar columns are built
            # once per rotation and sweep count, not on every update
            cached = self._planar_set
            if cached is None or cached[0] is not planar or cached[1] != sweeps:
                cached = self._planar_set = (planar, sweeps, with_planar(
                    PointSet.empty(), planar.xyz, planar.t, sweep=sweeps))
            extra = cached[2]
        store = s.points.snapshot(max_age=max_age, now=t, then=extra)
        last = s.arbiter.last_command
        result = s.perception.update(store, s.reports.pose, t,
                                     motion=(last.speed_mm_s / 1000.0, last.turn_mrad_s / 1000.0),
                                     verdict=s._publish_verdict)
        s.counters.perception_updates += 1
        self.last_t = t
        idle = self.idle_period_s
        if s._silent:
            # nothing arrives and AUTO holds on stale data anyway: refresh only for points
            # ageing out, not 10×/s on an unchanged store (a slice or frame ends this at once)
            self.next_t = t + max(self.period_s, SILENT_PERCEPTION_PERIOD_S)
        elif idle is None or self.needed:
            self.next_t = t + self.period_s
        else:
            self.next_t = t + idle * self._phase
            self._phase = 1.0
        return result

    def publish(self, result: PerceptionResult) -> None:
        """The verdict of an update is ready: the arbiter reads it from now on."""
        self.result = result
        self.verdict_published = time.perf_counter()

    def after_batch(self, entered: float, t: float) -> None:
        """A batch of bytes entered at perf_counter `entered` brought slices: the verdict
        follows at once. The gap counts only slice-driven updates: a floor update just before a
        slice must not make the slice wait for the next floor (at 7.5 Hz it lands 33 ms ahead)."""
        if (t - self._last_batch_t >= self._gap_s - TIMER_SLACK_S
                and (self.idle_period_s is None or self.needed)):
            self._last_batch_t = t
            s = self._s
            if s.hub is not None:
                self._defer(entered)
                return
            s.update_perception(t)
            s.counters.add_verdict((self.verdict_published - entered) * 1000.0)

    def tick(self, t: float) -> None:
        """The floor, when no slices come."""
        if t + TIMER_SLACK_S >= self.next_t:
            if self._s.hub is not None:
                self.next_t = math.inf  # until the deferred update has run
                self._defer(None)
            else:
                self._s.update_perception(t)

    def frames_again(self, t: float) -> None:
        """The robot was silent and frames again: back to the full period."""
        if self.next_t != math.inf:   # not while a deferred update waits
            self.next_t = min(self.next_t, t + self.period_s)

    def on_mode(self, data: dict) -> None:
        if data.get("to") == Mode.AUTO.value and self.idle_period_s is not None:
            self.next_t = 0.0  # AUTO needs a fresh verdict now, not at the floor

    def _defer(self, entered: float | None) -> None:
        """On a hub: run the update when the hub's I/O is caught up (at most one waiting)."""
        if self._deferred is None:
            self._deferred = entered
            self._s.hub.when_idle(self._s.link, self._run_deferred)

    def _run_deferred(self) -> None:
        s = self._s
        entered, self._deferred = self._deferred, None
        s.update_perception(s.link.clock())
        if entered is not None:
            s.counters.add_verdict((self.verdict_published - entered) * 1000.0)
