"""The session's event bus: `Event` (one line for a log panel, with its data) and `EventBus`."""
from __future__ import annotations

import collections
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

from backend.observers import Caller

EVENTS_KEPT = 500
EVENT_KINDS = ("link", "config", "mode", "control", "error", "info")


@dataclass(frozen=True)
class Event:
    t: float         # link clock, seconds
    kind: str        # one of EVENT_KINDS
    text: str        # one line for a log panel
    data: dict = field(default_factory=dict)


class EventBus:
    """A tiny thread-safe publish/subscribe bus, one per session (no Qt here).

    Subscribers are called synchronously on the publishing thread — usually the link's I/O
    thread — so they must be quick (a Qt bridge just emits a signal). A subscriber that raises
    is counted in `subscriber_failures` and otherwise ignored: it must not kill a link.
    The last EVENTS_KEPT events are kept for `recent()` (a late GUI, the headless report).
    """

    def __init__(self, keep: int = EVENTS_KEPT):
        self._lock = threading.Lock()
        self.subscribers: Caller[[Event]] = Caller()
        self._recent: collections.deque[Event] = collections.deque(maxlen=keep)
        self.counts: collections.Counter[str] = collections.Counter()

    @property
    def subscriber_failures(self) -> int:
        return self.subscribers.failures

    def subscribe(self, fn: Callable[[Event], None]) -> Callable[[], None]:
        """Call `fn(event)` for every event from now on; returns an unsubscribe function."""
        return self.subscribers.add(fn)

    def publish(self, event: Event) -> None:
        with self._lock:
            self._recent.append(event)
            self.counts[event.kind] += 1
        self.subscribers.call(event)

    def recent(self, kind: str | None = None) -> list[Event]:
        with self._lock:
            return [e for e in self._recent if kind is None or e.kind == kind]
