"""The link contract: a transport that moves bytes between one robot and its session.

A link owns exactly one I/O thread. It hands received bytes to a *sink* (the session) on that
thread, ticks the sink regularly so periodic frames (heartbeats, drive commands) go out on the
link's own clock, and reports its state. Simulated and replayed robots are links like any
other, so everything above this layer runs unchanged on hardware, a simulation or a recording.

Lifecycle: `start(sink)` first calls `_open()` on the caller's thread — so a missing port or an
unreachable host raises `LinkError` right there, as one line — then starts the I/O thread.
The thread runs until `close()`, or until the link clock reaches `stop_at` (used by the
headless run: "run for exactly 20 link-clock seconds"), or until the source ends (a replay).

A stream link (serial://, tcp://) can instead be started on a shared `LinkHub`
(`start(sink, hub=hub)`, backend/links/hub.py): one thread then serves a whole fleet, with
the same sink calls, states and loss/reconnect behaviour.
"""
from __future__ import annotations

import collections
import enum
import select
import socket
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from backend.geometry import Mount
    from backend.profile import RobotProfile

#: A link ticks its sink at least this often (seconds of link clock).
TICK_S = 0.010
IDLE_WAIT_S = 0.050   # a StreamLink's thread wakes at least this often, even with nothing due


class LinkError(Exception):
    """A link cannot be opened or used; the message is one line meant for the user."""


class LinkState(enum.Enum):
    CONNECTING = "connecting"
    CONNECTED = "connected"
    LOST = "lost"
    RECONNECTING = "reconnecting"
    CLOSED = "closed"


class LinkSink(Protocol):
    """What a link talks to (implemented by `backend.session.RobotSession`).

    All three are called on the link's I/O thread (or a hub's), with ``t`` the link clock.

    ``on_tick(t)`` returns when the sink next needs a tick: a time on the link clock (the
    clock of ``t``; a deadline, not a delay), the earliest of the sink's own deadlines — for
    a `RobotSession` its next HEARTBEAT, DRIVE, reacting DRIVE, spaced SECURE frame, config
    resend, perception update or silence check, always a finite time. ``None``, or a time
    not after ``t``, says "no deadline of mine": the sink is ticked again one period on.
    What a link does with the answer:

    * a stream link that sleeps in select() (serial:// on POSIX, tcp://) ticks the sink then
      (or ``t + TICK_S``), waking meanwhile for bytes and writes without ticking it; one that
      polls its port ticks it on every read timeout and ignores the answer; either ticks it
      every TICK_S while it waits to reconnect;
    * a ``LinkHub`` ticks it then (or one ``tick_period_s`` on), never sooner than one period
      after its previous tick and never later than ``MAX_WAIT_S`` from now;
    * a link with a clock of its own (sim://, replay://) ticks it every TICK_S and ignores it.

    A sink whose next deadline moves earlier because of another thread (a mode change) asks
    for a tick: ``Link.request_tick()``, or ``hub.request_tick(link)`` on a hub.
    """

    def on_bytes(self, data: bytes, t: float) -> None: ...
    def on_tick(self, t: float) -> float | None: ...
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


class WriteQueue:
    """Bytes waiting for the link thread to send them; thread-safe and bounded.

    Writers (GUI thread, session) never block. When more than `max_bytes` are waiting, the
    oldest chunks are dropped and counted: on a stalled link a stale DRIVE is worse than none.
    """

    def __init__(self, max_bytes: int = 64 * 1024):
        self.max_bytes = max_bytes
        self._chunks: collections.deque[bytes] = collections.deque()
        self._size = 0
        self._lock = threading.Lock()
        self.dropped_bytes = 0

    def put(self, data: bytes) -> None:
        if not data:
            return
        with self._lock:
            self._chunks.append(bytes(data))
            self._size += len(data)
            while self._size > self.max_bytes and self._chunks:
                old = self._chunks.popleft()
                self._size -= len(old)
                self.dropped_bytes += len(old)

    def take(self) -> bytes:
        """Everything waiting, in order, as one bytes object (b"" if nothing)."""
        with self._lock:
            if not self._chunks:
                return b""
            data = b"".join(self._chunks)
            self._chunks.clear()
            self._size = 0
            return data

    def discard(self) -> int:
        """Drop everything waiting (e.g. when the link goes down); returns the byte count."""
        with self._lock:
            n = self._size
            self._chunks.clear()
            self._size = 0
            self.dropped_bytes += n
            return n

    def __len__(self) -> int:
        return self._size


class Pacer:
    """Paces a link whose clock is virtual (simulation, replay) against wall time.

    `speed` 1 = real time, 20 = twenty times faster, 0 = unpaced (as fast as possible).
    Pacing decides only *when* a step runs, never what it computes, so results do not depend
    on the speed. If the link falls more than `max_lag` behind (slow machine) it re-anchors
    instead of catching up in a burst.
    """

    def __init__(self, speed: float = 1.0, max_lag: float = 0.25):
        self.speed = speed
        self.max_lag = max_lag
        self._anchor: tuple[float, float, float] | None = None  # (wall, link_t, speed)

    def reanchor(self) -> None:
        self._anchor = None

    def delay(self, link_t: float) -> float:
        """Wall seconds to wait before the step at `link_t` is due (0 = run it now)."""
        speed, now = self.speed, time.perf_counter()
        if speed <= 0:
            return 0.0
        if self._anchor is None or self._anchor[2] != speed:
            self._anchor = (now, link_t, speed)
        wall0, t0, _ = self._anchor
        ahead = wall0 + (link_t - t0) / speed - now
        if ahead < -self.max_lag:
            self._anchor = (now, link_t, speed)
            return 0.0
        return ahead if ahead > 0.001 else 0.0


class Link:
    """Base class. Subclasses implement `_run()` (the I/O loop) and `write()`, and may
    implement `_open()` (synchronous first connection, raising LinkError).

    `_run` must return when `_should_stop()` is true, call `self._emit_bytes` for data,
    `self._tick(t)` at least every TICK_S of link clock, and `self._set_state` on changes.
    """

    #: URI scheme handled by this class, e.g. "serial".
    scheme: str = ""
    #: Rig geometry the link knows (a simulator knows its own rig); None = use the user's.
    mount: Mount | None = None
    #: The robot's profile where the link knows it (``sim://``: from the scene), else None.
    profile: RobotProfile | None = None
    #: True if the link can run on a shared `LinkHub` instead of its own thread.
    hub_capable = False

    def __init__(self, uri: str):
        self.uri = uri
        self._sink: LinkSink | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.state = LinkState.CLOSED
        self.detail = ""
        #: Link-clock time at which the I/O thread ends by itself (None = run until close()).
        self.stop_at: float | None = None
        #: Why the thread ended by itself, if it did (a replay sets "end of capture").
        self._end_detail = "ended"
        #: The shared hub serving this link instead of its own thread (None = own thread).
        self._hub = None
        self._hub_done = threading.Event()  # set by the hub when it has let go of the link

    # -- public API -------------------------------------------------------------------
    def start(self, sink: LinkSink, hub=None) -> None:
        """Open the transport (LinkError on failure, raised here) and start the I/O thread —
        or, with `hub` (a `backend.links.hub.LinkHub`), hand the open link to the hub's thread."""
        if self._thread is not None or self.running:
            raise RuntimeError("link already started")
        if hub is not None and not self.hub_capable:
            raise LinkError(f"{self.scheme}:// links run on their own thread, not on a shared hub")
        self._sink = sink
        self._stop.clear()
        self._set_state(LinkState.CONNECTING, f"opening {self.uri}")
        try:
            self._open()
        except LinkError as exc:
            self._set_state(LinkState.CLOSED, str(exc))
            raise
        if hub is not None:
            self._hub = hub
            self._hub_done.clear()
            try:
                hub.attach(self)
            except LinkError as exc:
                self._hub = None
                self._close_transport()
                self._set_state(LinkState.CLOSED, str(exc))
                raise
            return
        self._thread = threading.Thread(
            target=self._run_guarded, name=f"link {self.uri}", daemon=True
        )
        self._thread.start()

    def write(self, data: bytes) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def clock(self) -> float:
        return time.monotonic()

    def request_tick(self) -> None:
        """Something due changed from another thread (a mode change): tick the sink soon.
        A link whose thread ticks every few ms anyway need not do anything."""

    def _wake_up(self) -> None:
        """Wake the I/O thread if it is waiting (a write was queued, close() was called)."""

    def close(self, timeout: float = 2.0) -> None:
        self._stop.set()
        self._wake_up()
        if self._hub is not None:
            self._hub.detach(self, timeout)  # the hub thread lets go before the transport closes
            self._hub = None
        t = self._thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout)
        self._thread = None
        self._close_transport()
        self._set_state(LinkState.CLOSED, "closed")

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for the I/O thread to end by itself (stop_at reached, replay finished).
        Returns True if it has ended."""
        if self._hub is not None:
            return self._hub_done.wait(timeout)
        t = self._thread
        if t is None:
            return True
        t.join(timeout)
        return not t.is_alive()

    @property
    def io_thread_id(self) -> int | None:
        """The OS id (`native_id`) of the thread doing this link's I/O — its own or the hub's;
        None before start or after it ended."""
        thread = self._hub.thread if self._hub is not None else self._thread
        return thread.native_id if thread is not None and thread.is_alive() else None

    @property
    def running(self) -> bool:
        if self._hub is not None:
            return not self._hub_done.is_set()
        return self._thread is not None and self._thread.is_alive()

    # -- for subclasses ----------------------------------------------------------------
    def _open(self) -> None:
        """First connection, on the caller's thread; raise LinkError (one line) on failure."""

    def _close_transport(self) -> None:
        """Release the OS resource (port, socket, file) after the thread has ended."""

    def _run(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _should_stop(self) -> bool:
        return self._stop.is_set() or (self.stop_at is not None and self.clock() >= self.stop_at)

    def _run_guarded(self) -> None:
        try:
            self._run()
        except Exception as exc:  # a bug in a transport must not die silently
            self._set_state(LinkState.CLOSED, f"link thread failed: {type(exc).__name__}: {exc}")
            raise
        finally:
            if not self._stop.is_set():  # ended by itself: release the resource now
                self._close_transport()
        if not self._stop.is_set():
            reached = self.stop_at is not None and self.clock() >= self.stop_at
            self._set_state(LinkState.CLOSED, "end time reached" if reached else self._end_detail)

    def _emit_bytes(self, data: bytes, t: float | None = None) -> None:
        if data and self._sink is not None:
            self._sink.on_bytes(data, self.clock() if t is None else t)

    def _tick(self, t: float | None = None) -> None:
        if self._sink is not None:
            self._sink.on_tick(self.clock() if t is None else t)

    def _idle(self, seconds: float) -> None:
        """Wait up to `seconds` of wall time (e.g. between reconnect attempts), still ticking
        the sink every TICK_S so timers and "seconds since last frame" keep running.
        Returns early when the link should stop."""
        end = time.monotonic() + seconds
        while not self._should_stop():
            left = end - time.monotonic()
            if left <= 0:
                return
            self._stop.wait(min(TICK_S, left))
            self._tick()

    def _set_state(self, state: LinkState, detail: str = "") -> None:
        if state is self.state and state is LinkState.CLOSED:
            return
        self.state = state
        self.detail = detail
        if self._sink is not None:
            self._sink.on_link_state(state, detail)


class StreamLink(Link):
    """A link over a byte stream that can vanish and come back (serial port, TCP socket).

    Subclasses implement `_connect() -> handle` (raise LinkError, one line), `_read(handle)`
    (a few ms at most; b"" if nothing came), `_send(handle, data)`, `_disconnect(handle)`,
    and list the exceptions that mean "the stream is gone" in `stream_errors`.

    The thread reads, sends what `write()` queued, and ticks. On a stream error: LOST (with
    the reason), then RECONNECTING with back-off, then CONNECTED again. Bytes queued while the
    stream is down are dropped: a drive command must not arrive late.
    """

    stream_errors: tuple[type[BaseException], ...] = (OSError,)
    #: True: the handle has a fileno() that select() can wait on and `_read` returns at once
    #: when it is readable, so the thread sleeps until bytes, a write or the sink's next due
    #: time; False: `_read` itself waits a few ms and the sink is ticked after every read.
    waits_until_due = False

    def __init__(self, uri: str, backoff: Backoff = Backoff()):
        super().__init__(uri)
        self.backoff = backoff
        self._handle = None
        self._out = WriteQueue()
        self.reconnects = 0
        self._wake: tuple[socket.socket, socket.socket] | None = None  # write() wakes select()
        self._tick_requested = False

    # -- for subclasses ---------------------------------------------------------------
    def describe(self) -> str:
        return self.uri

    def _connect(self):  # pragma: no cover - abstract
        raise NotImplementedError

    def _read(self, handle) -> bytes:  # pragma: no cover - abstract
        raise NotImplementedError

    def _send(self, handle, data: bytes) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _disconnect(self, handle) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    # -- on a shared hub (backend/links/hub.py): non-blocking, on the hub's thread ---------
    # A hub-capable subclass sets `hub_capable = True` and implements `_hub_read` and
    # `_hub_send`; the others have defaults that suit a handle with a real file descriptor.
    def _hub_fileno(self, handle) -> int:
        return handle.fileno()

    def _hub_prepare(self, handle) -> None:
        """Make a freshly opened handle non-blocking (the hub must never wait on one link)."""

    def _hub_read(self, handle) -> bytes:  # pragma: no cover - abstract
        """What is ready now (b"" if nothing); a stream error if the stream is gone."""
        raise NotImplementedError

    def _hub_send(self, handle, data: bytes) -> int:  # pragma: no cover - abstract
        """Send what the OS takes now; returns the byte count (0 if it would block)."""
        raise NotImplementedError

    def _hub_connect(self):
        """Start a (re)connection without blocking: (handle, in_progress). If in_progress, the
        hub waits for the handle to be writable, then calls `_hub_connected` (LinkError = failed).
        Default: `_connect()`, which must then be quick (opening a serial port is)."""
        return self._connect(), False

    def _hub_connected(self, handle) -> None:
        """Finish a connection `_hub_connect` left in progress; LinkError (one line) if it
        failed."""

    @staticmethod
    def reason(exc: BaseException) -> str:
        """A one-line, human reason from an OS / pyserial / socket exception."""
        errno_ = getattr(exc, "errno", None)
        text = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        text = " ".join(str(text).split())
        return f"{text} (errno {errno_})" if errno_ and "rrno" not in text else text

    # -- Link ---------------------------------------------------------------------------
    def write(self, data: bytes) -> None:
        if self.state is LinkState.CONNECTED:
            self._out.put(data)
            hub = self._hub
            if hub is not None:
                hub.flush_soon(self)
            else:
                self._wake_up()

    def flush_now(self) -> None:
        """Called from a sink call on the link's own I/O thread: send what is queued now instead
        of after the sink returns (a reacting DRIVE must not wait for the rest of a perception
        update). Elsewhere — another thread, a hub, no stream — it does nothing: the I/O loop
        sends the queue on its next turn as always. A stream error here drops the bytes; the
        loop's next read meets the same error and reports the link lost."""
        if self._hub is not None or self._thread is not threading.current_thread():
            return
        handle = self._handle
        out = self._out.take()
        if out and handle is not None:
            try:
                self._send(handle, out)
            except self.stream_errors:
                self._out.dropped_bytes += len(out)

    @property
    def dropped_write_bytes(self) -> int:
        return self._out.dropped_bytes

    def _open(self) -> None:
        self._handle = self._connect()

    def _close_transport(self) -> None:
        handle, self._handle = self._handle, None
        if handle is not None:
            try:
                self._disconnect(handle)
            except Exception:  # closing a vanished stream may fail; it is gone either way
                pass

    def _run(self) -> None:
        self._set_state(LinkState.CONNECTED, self.describe())
        try:
            while not self._should_stop():
                try:
                    self._pump(self._handle)
                except self.stream_errors as exc:
                    self._close_transport()
                    self._out.discard()
                    self._set_state(LinkState.LOST, f"lost {self.describe()}: {self.reason(exc)}")
                    self._reconnect()
            self._send_last()
        finally:
            self._close_wake_pipe()

    def _send_last(self) -> None:
        """Send what was queued before the end: a terminal that closes queues a stop (ESTOP)
        just before close(), and it must reach the robot rather than die with the link."""
        out = self._out.take()
        if out and self._handle is not None:
            try:
                self._send(self._handle, out)
            except self.stream_errors:
                pass  # the stream is gone: nothing more to do

    def _pump(self, handle) -> None:
        if not self.waits_until_due:
            while not self._should_stop():
                out = self._out.take()
                if out:
                    self._send(handle, out)
                data = self._read(handle)
                if data:
                    self._emit_bytes(data)
                self._tick()
            return
        # Sleep in select() until bytes come, write() queues some, or the sink has something
        # due — not a wake-up every read timeout: a silent robot then costs ~20 wake-ups a
        # second instead of 200 (each costs ~80 µs of kernel time on a small VM).
        wake = self._wake_pipe()
        fd = handle.fileno()
        due = 0.0
        while not self._should_stop():
            out = self._out.take()
            if out:
                self._send(handle, out)
            now = self.clock()
            if self._tick_requested:
                due = now
            wait = min(max(due - now, 0.0), IDLE_WAIT_S)
            readable, _, _ = select.select((fd, wake[0]), (), (), wait)
            if wake[0] in readable:
                try:
                    wake[0].recv(4096)
                except BlockingIOError:
                    pass
            if fd in readable:
                data = self._read(handle)
                if data:
                    self._emit_bytes(data)
            now = self.clock()
            if now >= due or self._tick_requested:
                self._tick_requested = False
                due = self._tick_until(now)

    def _tick_until(self, t: float) -> float:
        """Tick the sink; the link time of its next tick (what its on_tick says, else TICK_S)."""
        if self._sink is None:
            return t + TICK_S
        due = self._sink.on_tick(t)
        return due if due is not None and due > t else t + TICK_S

    def _wake_pipe(self) -> tuple[socket.socket, socket.socket]:
        # a socket pair, not os.pipe(): a closed socket object refuses writes, where a closed
        # fd number could already belong to another file when write() races the thread's end
        if self._wake is None:
            r, w = socket.socketpair()
            r.setblocking(False)
            w.setblocking(False)
            self._wake = (r, w)
        return self._wake

    def _close_wake_pipe(self) -> None:
        wake, self._wake = self._wake, None
        if wake is not None:
            for sock in wake:
                sock.close()

    def _wake_up(self) -> None:
        wake = self._wake
        if wake is not None:
            try:
                wake[1].send(b"!")
            except OSError:   # full (so already awake) or closed with the thread
                pass

    def request_tick(self) -> None:
        """Something due changed from another thread (a mode change): tick the sink now."""
        self._tick_requested = True
        self._wake_up()

    def _reconnect(self) -> None:
        for delay in self.backoff.delays():
            self._idle(delay)
            if self._should_stop():
                return
            if self.state is not LinkState.RECONNECTING:
                self._set_state(LinkState.RECONNECTING, f"trying {self.describe()} again")
            try:
                self._handle = self._connect()
            except LinkError as exc:
                self.detail = str(exc)
                continue
            self.reconnects += 1
            self._set_state(LinkState.CONNECTED, f"{self.describe()} (reconnected)")
            return
