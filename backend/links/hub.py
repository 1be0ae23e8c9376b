"""`LinkHub` — one I/O thread for many stream links (serial://, tcp://): a gateway for a fleet.

By default every link owns a thread that polls its port every 5 ms and ticks its session
every 10 ms; at a hundred robots that is a hundred threads waking 200 times a second, and
the interpreter lock, not the bytes, becomes the ceiling. A hub serves them all from one
thread with `selectors` (epoll on Linux):

* a port that has bytes is read at once (non-blocking) and the bytes go to its sink's
  `on_bytes`, on the hub thread — no queue between bytes and points, as before;
* bytes a link's `write()` queued are sent when the port takes them (non-blocking; the rest
  waits for the port to be writable);
* every sink is ticked from a timer heap: when its previous `on_tick` said it next has
  something due (a `RobotSession` returns its next DRIVE / HEARTBEAT / perception / retry /
  silence deadline: ≈ 25 ticks a second instead of 100), or every `tick_period_s` for a
  sink that returns None; never sooner than one period after its previous tick, so a
  deadline is met at most one period late. `request_tick(link)` brings a tick forward (a
  mode change on another thread). A fleet gateway may take a coarser period, e.g.
  0.02–0.05 s: that changes only how punctually HEARTBEAT (200 ms) and DRIVE (50 ms) go
  out and how soon the "1.5 s without a frame" check notices; the robot's 500 ms watchdog
  is far away from either;
* `when_idle(link, fn)` runs work that may take milliseconds (a session's perception
  update) once no port has bytes waiting, so it never sits in front of bytes already there.
* loss and reconnect are those of `StreamLink` on its own thread: LOST with a one-line
  detail, RECONNECTING with the link's back-off, CONNECTED again; bytes written while down
  are dropped. Nothing on the hub thread blocks: a reconnect attempt is a timer on the heap,
  opening a serial port is quick, and a TCP connect is non-blocking (the hub waits for the
  socket to become writable, for at most `CONNECT_TIMEOUT_S`).

    hub = LinkHub(tick_period_s=0.02)
    link = open_link("serial:///dev/ttyUSB0")
    link.start(session, hub=hub)        # opens on the caller's thread (LinkError), as ever
    ...
    link.close()                        # the hub lets go of it, then the port closes
    hub.close()                         # closes every link still on it and ends the thread

`Gateway(hub=LinkHub())` starts every hub-capable link on the hub; sim://, avr://, replay://
and rplidar:// keep their own threads. A sink that raises takes only its own link down
(CLOSED, "link thread failed: …", traceback on stderr), never the hub.
"""
from __future__ import annotations

import collections
import heapq
import itertools
import os
import selectors
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from typing import Any

from .base import TICK_S, LinkError, LinkSink, LinkState, StreamLink

#: A non-blocking TCP connect that has not completed after this long counts as failed.
CONNECT_TIMEOUT_S = 3.0
#: The hub thread wakes at least this often even with nothing due (bounded waits only).
MAX_WAIT_S = 0.5
#: Due timers run for at most this long before the ports are looked at again.
TIMER_SLICE_S = 0.0005
#: A `when_idle` job runs after this long even if the ports never all fall quiet.
IDLE_JOB_MAX_WAIT_S = 0.25
_READ = selectors.EVENT_READ


class _Slot:
    """What the hub keeps for one link."""

    __slots__ = (
        "link",
        "fd",
        "events",
        "pending",
        "connecting",
        "connect_deadline",
        "delays",
        "alive",
        "next_tick",
        "read",
        "sink",
    )

    def __init__(self, link: StreamLink):
        self.link = link
        self.fd: int | None = None        # registered with the selector while not None
        self.events = 0
        self.pending = b""                # taken from the write queue, not yet taken by the OS
        self.connecting: Any = None       # a handle whose non-blocking connect is in progress
        self.connect_deadline = 0.0       # … which counts as failed at this time
        self.delays: Iterator[float] | None = None  # back-off iterator while the link is down
        self.alive = True                 # False once detached: its timers are ignored
        # when the live tick timer is due (older entries are stale)
        self.next_tick = 0.0
        self.read: Callable[[], bytes] | None = None  # link._hub_read bound to the open handle
        self.sink: LinkSink | None = link._sink


class LinkHub:
    """One thread serving many `StreamLink`s; see the module docstring."""

    def __init__(self, tick_period_s: float = TICK_S, name: str = "link hub"):
        if not tick_period_s > 0:
            raise ValueError("tick_period_s must be positive")
        self.tick_period_s = float(tick_period_s)
        self._selector = selectors.DefaultSelector()
        self._wake_r, wake_w = os.pipe()
        self._wake_w: int | None = wake_w
        os.set_blocking(self._wake_r, False)
        os.set_blocking(wake_w, False)
        self._selector.register(self._wake_r, selectors.EVENT_READ, None)
        self._lock = threading.Lock()
        self._requests: list[tuple[str, StreamLink, threading.Event | None]] = []
        self._dirty: set[StreamLink] = set()
        self._tick_requests: set[StreamLink] = set()
        self._idle_jobs: collections.deque = collections.deque()   # (link, fn, queued at)
        self._slots: dict[StreamLink, _Slot] = {}     # hub thread only
        self._timers: list[tuple[float, int, object, _Slot]] = []
        self._seq = itertools.count()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    @property
    def thread(self) -> threading.Thread:
        """The hub's I/O thread (e.g. to give it real-time priority: backend/realtime.py)."""
        return self._thread

    # -- from any thread ---------------------------------------------------------------
    def attach(self, link: StreamLink) -> None:
        """Serve `link` (already opened by `Link.start`) from now on; LinkError if closed."""
        with self._lock:
            if self._closed:
                raise LinkError("the link hub is closed")
            self._requests.append(("attach", link, None))
        self._wake()

    def detach(self, link: StreamLink, timeout: float = 2.0) -> None:
        """Stop serving `link`; returns once the hub thread has let go of it (or timeout)."""
        if threading.current_thread() is self._thread:
            self._drop(self._slots.get(link))
            return
        done = threading.Event()
        with self._lock:
            if self._closed:
                return
            self._requests.append(("detach", link, done))
        self._wake()
        done.wait(timeout)

    def flush_soon(self, link: StreamLink) -> None:
        """`link` has bytes queued: send them on the hub thread's next turn."""
        with self._lock:
            self._dirty.add(link)
        if threading.current_thread() is not self._thread:
            self._wake()

    def request_tick(self, link: StreamLink) -> None:
        """Tick `link`'s sink on the hub thread's next turn (e.g. a mode change from the GUI that
        should go out now rather than at the time the sink's last on_tick asked for)."""
        with self._lock:
            self._tick_requests.add(link)
        if threading.current_thread() is not self._thread:
            self._wake()

    def when_idle(self, link: StreamLink, fn) -> None:
        """Run `fn()` on the hub thread once no port has bytes waiting — the I/O is caught up —
        (or after `IDLE_JOB_MAX_WAIT_S` at the latest, so a saturated hub still runs it): work
        that may take milliseconds (a perception update) never sits in front of another
        link's bytes. Jobs run one per turn, oldest first; a job raising closes `link` only."""
        with self._lock:
            self._idle_jobs.append((link, fn, time.monotonic()))
        if threading.current_thread() is not self._thread:
            self._wake()

    @property
    def links(self) -> list[StreamLink]:
        """The links the hub serves now (a copy)."""
        return list(self._slots)

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def close(self, timeout: float = 5.0) -> None:
        """Close every link still on the hub (CLOSED, "closed") and end the thread."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._wake()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _wake(self) -> None:
        with self._lock:  # never write to the pipe's fd number once it is closed (and reused)
            if self._wake_w is None:
                return
            try:
                os.write(self._wake_w, b"\0")
            except BlockingIOError:
                pass  # the pipe is full: a wake-up is pending anyway

    # -- the hub thread ------------------------------------------------------------------
    def _run(self) -> None:
        try:
            while True:
                self._handle_requests()
                if self._closed:
                    break
                wait = MAX_WAIT_S
                if self._idle_jobs:
                    wait = 0.0  # only look whether bytes wait; if none, run a job below
                elif self._timers:
                    wait = min(wait, max(0.0, self._timers[0][0] - time.monotonic()))
                events = self._selector.select(wait)
                for key, mask in events:
                    slot = key.data
                    if slot is None:
                        self._drain_wake()
                    elif mask == _READ and slot.read is not None:
                        self._read_ready(slot)  # the common case, kept short
                    else:
                        self._on_ready(slot, mask)
                self._run_timers()
                self._flush_dirty()
                if self._idle_jobs and (not events or self._idle_jobs[0][2] + IDLE_JOB_MAX_WAIT_S
                                        <= time.monotonic()):
                    self._run_idle_job()
        finally:
            for slot in list(self._slots.values()):
                self._drop(slot)
                slot.link._close_transport()
                slot.link._set_state(LinkState.CLOSED, "closed")
            self._selector.close()
            with self._lock:
                os.close(self._wake_r)
                if self._wake_w is not None:
                    os.close(self._wake_w)
                self._wake_w = None

    def _read_ready(self, slot: _Slot) -> None:
        """A connected port has bytes: read them and hand them to the sink, now."""
        read = slot.read
        if read is None:  # the select loop calls this only while connected
            return
        try:
            data = read()
        except slot.link.stream_errors as exc:
            self._guard(slot, self._lost, slot, exc)
            return
        except Exception as exc:  # not a stream error: a bug, reported as a sink's would be
            self._fail(slot, exc)
            return
        if data and slot.sink is not None:
            try:
                slot.sink.on_bytes(data, slot.link.clock())
            except Exception as exc:
                self._fail(slot, exc)

    def _run_idle_job(self) -> None:
        with self._lock:
            link, fn, _ = self._idle_jobs.popleft()
        slot = self._slots.get(link)
        if slot is not None and slot.alive:
            self._guard(slot, fn)

    def _drain_wake(self) -> None:
        try:
            while os.read(self._wake_r, 4096):
                pass
        except BlockingIOError:
            pass

    def _handle_requests(self) -> None:
        with self._lock:
            requests, self._requests = self._requests, []
        for what, link, done in requests:
            if what == "attach":
                self._add(link)
            else:
                self._drop(self._slots.get(link))
                if done is not None:  # a detach always carries its event
                    done.set()

    def _add(self, link: StreamLink) -> None:
        slot = _Slot(link)
        self._slots[link] = slot
        now = time.monotonic()
        slot.next_tick = now
        self._at(now, self._tick, slot)
        self._guard(slot, self._connected, slot, link._handle, False)

    def _drop(self, slot: _Slot | None, done: bool = True) -> None:
        """Forget a link (it stays open; its owner closes the transport). `done=False`: the
        caller sets `link._hub_done` itself, once it has closed the link (wait() returns then)."""
        if slot is None or not slot.alive:
            return
        slot.alive = False
        slot.read = None
        self._unwatch(slot)
        if slot.connecting is not None:
            try:
                slot.link._disconnect(slot.connecting)
            except Exception:
                pass
            slot.connecting = None
        self._slots.pop(slot.link, None)
        with self._lock:
            self._dirty.discard(slot.link)
        if done:
            slot.link._hub_done.set()

    def _guard(self, slot: _Slot, fn, *args) -> bool:
        """Run one link's step; a bug (a sink raising) closes that link only. False if it did."""
        try:
            fn(*args)
            return True
        except Exception as exc:
            self._fail(slot, exc)
            return False

    def _fail(self, slot: _Slot, exc: Exception) -> None:
        link = slot.link
        print(f"link hub: {link.uri} failed:", file=sys.stderr)
        traceback.print_exc()
        self._drop(slot, done=False)
        link._close_transport()
        link._set_state(LinkState.CLOSED, f"link thread failed: {type(exc).__name__}: {exc}")
        link._hub_done.set()

    # timers: (due, seq, callback, slot); a dropped slot's timers are skipped when they fire
    def _at(self, due: float, callback, slot: _Slot) -> None:
        heapq.heappush(self._timers, (due, next(self._seq), callback, slot))

    def _run_timers(self) -> None:
        """Run the timers that are due — for at most TIMER_SLICE_S, then the loop looks at the
        ports again (select without waiting, since timers are due) before it runs the rest: a
        fleet's ticks falling due together must not hold back bytes that are waiting."""
        now = time.monotonic()
        stop = now + TIMER_SLICE_S
        timers = self._timers
        while timers and timers[0][0] <= now:
            due, _, callback, slot = heapq.heappop(timers)
            # a stale tick: skip
            if slot.alive and (callback != self._tick or due == slot.next_tick):
                self._guard(slot, callback, slot)
                if time.monotonic() > stop:
                    return

    # selector interest: READ while connected, WRITE too while output waits or a connect runs
    def _watch(self, slot: _Slot, fd: int, events: int) -> None:
        if slot.fd == fd and slot.events == events:
            return
        if slot.fd is None:
            self._selector.register(fd, events, slot)
        elif slot.fd == fd:
            self._selector.modify(fd, events, slot)
        else:
            self._unwatch(slot)
            self._selector.register(fd, events, slot)
        slot.fd, slot.events = fd, events

    def _unwatch(self, slot: _Slot) -> None:
        if slot.fd is not None:
            try:
                self._selector.unregister(slot.fd)
            except (KeyError, ValueError, OSError):
                pass
            slot.fd, slot.events = None, 0

    # -- per-link steps (on the hub thread, under _guard) -----------------------------------
    def _on_ready(self, slot: _Slot, mask: int) -> None:
        if not slot.alive:
            return
        if slot.connecting is not None:
            if mask & selectors.EVENT_WRITE:
                self._guard(slot, self._finish_connect, slot)
            return
        if mask & selectors.EVENT_READ:
            if not self._guard(slot, self._read, slot):
                return
        if slot.alive and mask & selectors.EVENT_WRITE:
            self._guard(slot, self._flush, slot)

    def _read(self, slot: _Slot) -> None:
        link = slot.link
        try:
            data = link._hub_read(link._handle)
        except link.stream_errors as exc:
            self._lost(slot, exc)
            return
        if data:
            link._emit_bytes(data)

    def _flush_dirty(self) -> None:
        with self._lock:
            if not self._dirty and not self._tick_requests:
                return
            dirty, self._dirty = self._dirty, set()
            ticks, self._tick_requests = self._tick_requests, set()
        for link in ticks:
            slot = self._slots.get(link)
            if slot is not None:
                self._tick_now(slot)
        for link in dirty:
            slot = self._slots.get(link)
            if slot is not None and slot.connecting is None and slot.delays is None:
                self._guard(slot, self._flush, slot)

    def _flush(self, slot: _Slot) -> None:
        link = slot.link
        if link._handle is None:
            return
        data = slot.pending + link._out.take()
        if data:
            try:
                sent = link._hub_send(link._handle, data)
            except link.stream_errors as exc:
                self._lost(slot, exc)
                return
            slot.pending = data[sent:]
        events = selectors.EVENT_READ | (selectors.EVENT_WRITE if slot.pending else 0)
        self._watch(slot, link._hub_fileno(link._handle), events)

    def _tick(self, slot: _Slot) -> None:
        """Tick the sink; the next tick is when the sink says it next has something due (the
        time its on_tick returned, on the link clock = monotonic), else one period on."""
        link = slot.link
        t = link.clock()
        if link.stop_at is not None and t >= link.stop_at:
            self._drop(slot, done=False)  # ended by itself, as a link thread does at stop_at
            link._close_transport()
            link._set_state(LinkState.CLOSED, "end time reached")
            link._hub_done.set()
            return
        due = slot.sink.on_tick(t) if slot.sink is not None else None
        now = time.monotonic()
        period = self.tick_period_s
        if due is None:
            due = slot.next_tick + period
        else:  # never sooner than one period (a sink asking for "now" must not spin the hub)
            due = min(max(due, slot.next_tick + period), now + MAX_WAIT_S)
            if link.stop_at is not None:
                due = min(due, max(link.stop_at, now))
        slot.next_tick = max(due, now)
        self._at(slot.next_tick, self._tick, slot)

    def _tick_now(self, slot: _Slot) -> None:
        """Bring the slot's next tick forward to now (request_tick)."""
        now = time.monotonic()
        if slot.next_tick > now:
            slot.next_tick = now
            self._at(now, self._tick, slot)

    def _connected(self, slot: _Slot, handle, reconnected: bool) -> None:
        link = slot.link
        link._handle = handle
        link._hub_prepare(handle)
        slot.delays = None
        slot.pending = b""
        if reconnected:
            link.reconnects += 1
            link._set_state(LinkState.CONNECTED, f"{link.describe()} (reconnected)")
        else:
            link._set_state(LinkState.CONNECTED, link.describe())
        self._watch(slot, link._hub_fileno(handle), selectors.EVENT_READ)
        read, h = link._hub_read, handle
        slot.read = lambda: read(h)
        self._flush(slot)

    def _lost(self, slot: _Slot, exc: BaseException) -> None:
        link = slot.link
        slot.read = None
        self._unwatch(slot)
        link._close_transport()
        link._out.discard()
        slot.pending = b""
        link._set_state(LinkState.LOST, f"lost {link.describe()}: {link.reason(exc)}")
        slot.delays = delays = link.backoff.delays()
        self._at(time.monotonic() + next(delays), self._try_connect, slot)

    def _retry_later(self, slot: _Slot, detail: str) -> None:
        slot.link.detail = detail
        assert slot.delays is not None  # retries happen only while the link is down
        self._at(time.monotonic() + next(slot.delays), self._try_connect, slot)

    def _try_connect(self, slot: _Slot) -> None:
        link = slot.link
        if link.state is not LinkState.RECONNECTING:
            link._set_state(LinkState.RECONNECTING, f"trying {link.describe()} again")
        try:
            handle, in_progress = link._hub_connect()
        except LinkError as exc:
            self._retry_later(slot, str(exc))
            return
        if not in_progress:
            self._connected(slot, handle, True)
            return
        slot.connecting = handle
        slot.connect_deadline = time.monotonic() + CONNECT_TIMEOUT_S
        self._watch(slot, link._hub_fileno(handle), selectors.EVENT_WRITE)
        self._at(slot.connect_deadline, self._connect_timed_out, slot)

    def _finish_connect(self, slot: _Slot) -> None:
        handle, slot.connecting = slot.connecting, None
        self._unwatch(slot)
        try:
            slot.link._hub_connected(handle)
        except LinkError as exc:
            self._retry_later(slot, str(exc))
            return
        self._connected(slot, handle, True)

    def _connect_timed_out(self, slot: _Slot) -> None:
        handle = slot.connecting
        if handle is None or time.monotonic() < slot.connect_deadline:
            return  # the attempt this timer was for has finished (a later one may be running)
        slot.connecting = None
        self._unwatch(slot)
        try:
            slot.link._disconnect(handle)
        except Exception:
            pass
        self._retry_later(slot, f"cannot connect to {slot.link.describe()}: timed out")
