"""Many robots in one process: a `Gateway` holds one `RobotSession` per open link.

Sessions share nothing — each has its own link thread, decoder, buffers, counters and event
bus — so the gateway is only bookkeeping: open by URI, list, close. The GUI and the headless
run both go through it, so "one terminal, several robots" needs nothing extra.
"""
from __future__ import annotations

import threading

from backend.geometry import Mount
from backend.links import open_link
from backend.session import DEFAULT_CAPACITY, RobotSession


class Gateway:
    def __init__(self):
        self._lock = threading.Lock()
        self._sessions: list[RobotSession] = []

    def connect(self, uri: str, *, name: str | None = None, mount: Mount | None = None,
                capacity: int = DEFAULT_CAPACITY, start: bool = True, **link_options) -> RobotSession:
        """Open the link for `uri` (LinkError, one line, on a bad URI or missing port) and
        return its session, started unless `start=False` (then call `session.start()` after
        setting up e.g. a capture or `session.link.stop_at`)."""
        link = open_link(uri, **link_options)
        session = RobotSession(link, mount=mount, name=self._unique_name(name or uri), capacity=capacity)
        if start:
            session.start()  # raises LinkError before the session is registered
        with self._lock:
            self._sessions.append(session)
        return session

    def disconnect(self, session: RobotSession) -> None:
        """Stop a session and forget it (no-op if it is not ours)."""
        with self._lock:
            if session not in self._sessions:
                return
            self._sessions.remove(session)
        session.stop()

    @property
    def sessions(self) -> list[RobotSession]:
        with self._lock:
            return list(self._sessions)

    def close(self) -> None:
        for session in self.sessions:
            self.disconnect(session)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _unique_name(self, name: str) -> str:
        with self._lock:
            taken = {s.name for s in self._sessions}
        candidate, n = name, 1
        while candidate in taken:
            n += 1
            candidate = f"{name} #{n}"
        return candidate
