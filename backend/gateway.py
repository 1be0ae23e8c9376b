"""Many robots in one process: a `Gateway` holds one `RobotSession` per open link.

Sessions share nothing — each has its own link thread, decoder, buffers, counters and event
bus — so the gateway is only bookkeeping: open by URI, list, close. The GUI and the headless
run both go through it, so "one terminal, several robots" needs nothing extra.

For a fleet, `Gateway(hub=LinkHub(tick_period_s=0.02), perception_period_s=1.0)` serves every
serial:// and tcp:// robot from one I/O thread (backend/links/hub.py) and runs perception at
1–2 Hz per robot; other links keep their own threads. The gateway closes its hub in `close()`.
"""
from __future__ import annotations

import threading

from backend.geometry import Mount
from backend.links import open_link
from backend.links.hub import LinkHub
from backend.profile import RobotProfile
from backend.session import DEFAULT_CAPACITY, PERCEPTION_PERIOD_S, RobotSession, Session


class Gateway:
    def __init__(self, hub: LinkHub | None = None, perception_period_s: float = PERCEPTION_PERIOD_S,
                 perception_idle_period_s: float | None = None):
        """`hub`: run hub-capable links (serial://, tcp://) on this shared I/O thread (the
        gateway owns it from now on); `perception_period_s`, `perception_idle_period_s`: each
        new session's defaults (RobotSession: None = perception always at the full rate; a
        number = on demand, that floor otherwise)."""
        self._lock = threading.Lock()
        self._sessions: list[RobotSession] = []
        self.hub = hub
        self.perception_period_s = perception_period_s
        self.perception_idle_period_s = perception_idle_period_s

    def connect(self, uri: str, *, name: str | None = None, mount: Mount | None = None,
                profile: RobotProfile | None = None, default_profile: RobotProfile | None = None,
                capacity: int = DEFAULT_CAPACITY, start: bool = True,
                perception_period_s: float | None = None, keys=None, refuse_unsecured: bool = False,
                **link_options) -> RobotSession:
        """Open the link for `uri` (LinkError, one line, on a bad URI or missing port) and
        return its session, started unless `start=False` (then call `session.start()` after
        setting up e.g. a capture or `session.link.stop_at`). `profile`: the robot's
        (None: the link's own — a simulator's scene —, else `default_profile`, else the demo's).
        `keys`, `refuse_unsecured`: the link keys (backend.keystore.KeyStore) and whether a robot
        without one is refused (RobotSession; docs/security.md)."""
        link = open_link(uri, **link_options)
        session = RobotSession(
            link,
            mount=mount,
            profile=profile,
            default_profile=default_profile,
            name=self._unique_name(name or uri),
            capacity=capacity,
            hub=self.hub if link.hub_capable else None,
            perception_period_s=perception_period_s or self.perception_period_s,
            perception_idle_period_s=self.perception_idle_period_s,
            keys=keys,
            refuse_unsecured=refuse_unsecured,
        )
        if start:
            session.start()  # raises LinkError before the session is registered
        with self._lock:
            self._sessions.append(session)
        return session

    def disconnect(self, session: Session) -> None:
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
        if self.hub is not None:
            self.hub.close()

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
