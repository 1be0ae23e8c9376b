"""Stamping a live RobotSession: when each slice's points are stored, when perception ran.

The gateway builds plain `RobotSession`s; `instrument(session)` turns one into a
`TimedSession` (a subclass that only adds stamps) so that the bench measures the very code
the terminal and the gateway run, with nothing in the backend changed for it.
`TimedGateway` does that for every session it opens.
"""
from __future__ import annotations

import threading
import time
from typing import cast

from backend.gateway import Gateway
from backend.session import RobotSession


class TimedSession(RobotSession):
    """A RobotSession that stamps (time.perf_counter) each stored slice and perception run.

    The session runs perception inside `on_bytes` right after a batch that brought slices,
    so a slice is stamped *stored* when that update starts (its points are in the store by
    then), or when `on_bytes` returns if no update ran.  Each update is stamped twice: when
    its verdict (the corridor part the arbiter reads) is published — the session's own stamp,
    taken before a reacting DRIVE goes out — and when it ends (the clustering and tracking
    behind the obstacle boxes done).  Each DRIVE sent is logged with its frame's seq and the
    slices the verdict it was computed from included, so the robot's side of the bench can
    tell which DRIVE on the wire first carried a slice's verdict.
    """

    def _bench_init(self) -> None:
        self.slice_stored = threading.Event()
        self.stored_at: list[float] = []            # when slice k (1-based: index k-1) was stored
        self.verdicts: list[tuple[int, float]] = []  # (slices included, verdict published)
        self.updates: list[tuple[int, float]] = []  # (slices included, end of the update)
        # (frame seq, sent at, slices in the verdict it was computed from)
        self.drives_sent: list[tuple[int, float, int]] = []
        self._bench_verdict_slices = 0  # slices in the verdict the arbiter reads
        self.perception_enabled = True              # False: ingest only (no obstacle verdicts)
        self._bench_included = 0                    # slices in the update being run
        self._bench_in_bytes = False

    @property
    def slice_count(self) -> int:
        return self.counters.slices

    def _stamp_stored(self) -> None:
        missing = self.counters.slices - len(self.stored_at)
        if missing > 0:
            self.stored_at.extend([time.perf_counter()] * missing)

    def on_bytes(self, data, t):
        before = self.counters.slices
        self._bench_in_bytes = True
        try:
            super().on_bytes(data, t)
        finally:
            self._bench_in_bytes = False
        self._stamp_stored()
        if self.counters.slices != before:
            self.slice_stored.set()

    def update_perception(self, t):
        if self._bench_in_bytes:
            self._stamp_stored()
        if not self.perception_enabled:
            return self.perception_cadence.result
        self._bench_included = included = self.counters.slices
        result = super().update_perception(t)
        self.updates.append((included, time.perf_counter()))
        return result

    def _publish_verdict(self, result):
        self._bench_verdict_slices = self._bench_included
        super()._publish_verdict(result)   # a reacting DRIVE goes out in here
        self.verdicts.append((self._bench_included, self.perception_cadence.verdict_published))

    def _send_drive(self, command, drive, t):
        seq = self.wire.encoder.seq
        super()._send_drive(command, drive, t)
        self.drives_sent.append((seq, time.perf_counter(), self._bench_verdict_slices))


def instrument(session: RobotSession) -> TimedSession:
    """The same session object, now stamping (its class swapped for the stamping subclass)."""
    if isinstance(session, TimedSession):
        return session
    session.__class__ = TimedSession
    timed = cast(TimedSession, session)  # mypy cannot follow a __class__ assignment
    timed._bench_init()
    return timed


class TimedGateway(Gateway):
    """A Gateway whose sessions stamp; `capacity` overrides the store size of every session."""

    def __init__(self, capacity: int | None = None, perception: bool = True,
                 drive_reactions: bool = True, **gateway_options):
        super().__init__(**gateway_options)  # e.g. hub=LinkHub(), perception_period_s=1.0
        self._capacity = capacity
        self._perception = perception
        self._drive_reactions = drive_reactions  # False: DRIVE on the 20 Hz tick only (the old way)

    def connect(self, uri, **kwargs):
        start = kwargs.pop("start", True)
        if self._capacity is not None:
            kwargs["capacity"] = self._capacity
        session = instrument(super().connect(uri, start=False, **kwargs))
        session.perception_enabled = self._perception
        session.drive_reactions = self._drive_reactions
        if start:
            session.start()
        return session
