"""Stamping a live RobotSession: when each slice's points are stored, when perception ran.

The gateway builds plain `RobotSession`s; `instrument(session)` turns one into a
`TimedSession` (a subclass that only adds stamps) so that the bench measures the very code
the terminal and the gateway run, with nothing in the backend changed for it.
`TimedGateway` does that for every session it opens.
"""
from __future__ import annotations

import threading
import time

from backend.gateway import Gateway
from backend.session import RobotSession


class TimedSession(RobotSession):
    """A RobotSession that stamps (time.perf_counter) each stored slice and perception run."""

    def _bench_init(self) -> None:
        self.slice_stored = threading.Event()
        self.stored_at: list[float] = []            # when slice k (0-based) was stored
        self.updates: list[tuple[int, float]] = []  # (slices included, end of the update)
        self.verdict_on_arrival = False             # run perception right after each slice
        self.perception_enabled = True              # False: ingest only (no obstacle verdicts)

    @property
    def slice_count(self) -> int:
        return self._slices

    def on_bytes(self, data, t):
        before = self._slices
        super().on_bytes(data, t)
        if self._slices != before:
            self.stored_at.extend([time.perf_counter()] * (self._slices - before))
            if self.verdict_on_arrival:
                self.update_perception(t)
            self.slice_stored.set()

    def update_perception(self, t):
        if not self.perception_enabled:
            return self._perception_result
        included = self._slices
        result = super().update_perception(t)
        self.updates.append((included, time.perf_counter()))
        return result


def instrument(session: RobotSession) -> TimedSession:
    """The same session object, now stamping (its class swapped for the stamping subclass)."""
    if not isinstance(session, TimedSession):
        session.__class__ = TimedSession
        session._bench_init()
    return session


class TimedGateway(Gateway):
    """A Gateway whose sessions stamp; `capacity` overrides the store size of every session."""

    def __init__(self, capacity: int | None = None, perception: bool = True):
        super().__init__()
        self._capacity = capacity
        self._perception = perception

    def connect(self, uri, **kwargs):
        start = kwargs.pop("start", True)
        if self._capacity is not None:
            kwargs["capacity"] = self._capacity
        session = instrument(super().connect(uri, start=False, **kwargs))
        session.perception_enabled = self._perception
        if start:
            session.start()
        return session
