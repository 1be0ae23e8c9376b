"""The link contract: a transport that moves bytes between one robot and its session.

A link owns exactly one I/O thread. It hands received bytes to a *sink* (the session) on that
thread, ticks the sink regularly so periodic frames (heartbeats, drive commands) go out on the
link's own clock, and reports its state. Simulated and replayed robots are links like any
other, so everything above this layer runs unchanged on hardware, a simulation or a recording.
"""
from __future__ import annotations

import enum
import threading
import time
from dataclasses import dataclass
from typing import Protocol


class LinkError(Exception):
    """A link cannot be opened or used; the message is one line meant for the user."""


class LinkState(enum.Enum):
    CONNECTING = "connecting"
    CONNECTED = "connected"
    LOST = "lost"
    RECONNECTING = "reconnecting"
    CLOSED = "closed"


class LinkSink(Protocol):
    """What a link talks to (implemented by `backend.session.RobotSession`)."""

    def on_bytes(self, data: bytes, t: float) -> None: ...
    def on_tick(self, t: float) -> None: ...
    def on_link_state(self, state: LinkState, detail: str) -> None: ...


@dataclass(frozen=True)
class Backoff:
    """Reconnect delays: first, doubling up to a cap (seconds)."""

    first: float = 0.25
    cap: float = 4.0

    def delays(self):
        d = self.first
        while True:
            yield d
            d = min(d * 2, self.cap)


class Link:
    """Base class. Subclasses implement `_run()` (the I/O loop) and `write()`.

    `_run` must return when `self._stop` is set, call `self._emit_bytes` for data,
    `self._tick(t)` at least every 10 ms of link clock, and `self._set_state` on changes.
    """

    #: URI scheme handled by this class, e.g. "serial".
    scheme: str = ""
    #: Rig geometry the link knows (a simulator knows its own rig); None = use the user's.
    mount = None

    def __init__(self, uri: str):
        self.uri = uri
        self._sink: LinkSink | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.state = LinkState.CLOSED

    # -- public API -------------------------------------------------------------------
    def start(self, sink: LinkSink) -> None:
        if self._thread is not None:
            raise RuntimeError("link already started")
        self._sink = sink
        self._stop.clear()
        self._thread = threading.Thread(target=self._run_guarded, name=f"link {self.uri}", daemon=True)
        self._thread.start()

    def write(self, data: bytes) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def clock(self) -> float:
        return time.monotonic()

    def close(self, timeout: float = 2.0) -> None:
        self._stop.set()
        t = self._thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout)
        self._thread = None
        self._set_state(LinkState.CLOSED, "closed")

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # -- for subclasses ----------------------------------------------------------------
    def _run(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _run_guarded(self) -> None:
        try:
            self._run()
        except Exception as exc:  # a bug in a transport must not die silently
            self._set_state(LinkState.CLOSED, f"link thread failed: {type(exc).__name__}: {exc}")
            raise

    def _emit_bytes(self, data: bytes, t: float | None = None) -> None:
        if data and self._sink is not None:
            self._sink.on_bytes(data, self.clock() if t is None else t)

    def _tick(self, t: float | None = None) -> None:
        if self._sink is not None:
            self._sink.on_tick(self.clock() if t is None else t)

    def _set_state(self, state: LinkState, detail: str = "") -> None:
        if state is self.state and state is LinkState.CLOSED:
            return
        self.state = state
        if self._sink is not None:
            self._sink.on_link_state(state, detail)
