"""Test helpers for links: a sink that records what a link delivers, a pty you can close, and
a virtual robot behind a pty (a serial robot in another thread, on its own clock), and
`LinkScript`, a scripted gateway on a link (tests/test_conformance*.py)."""
from __future__ import annotations

import heapq
import itertools
import math
import os
import select
import threading
import time

from backend import protocol as wire
from backend.links import LinkState, open_link


class CollectingSink:
    """A LinkSink that keeps everything (bytes, ticks, states) for assertions."""

    def __init__(self):
        self._lock = threading.Lock()
        self.data = bytearray()
        self.chunks: list[tuple[float, bytes]] = []
        self.ticks: list[float] = []
        self.states: list[tuple[LinkState, str]] = []

    def on_bytes(self, data, t):
        with self._lock:
            self.data += data
            self.chunks.append((t, bytes(data)))

    def on_tick(self, t):
        with self._lock:
            if len(self.ticks) < 100_000:
                self.ticks.append(t)

    def on_link_state(self, state, detail):
        with self._lock:
            self.states.append((state, detail))

    def state_names(self) -> list[str]:
        with self._lock:
            return [s.value for s, _ in self.states]


def wait_for(predicate, timeout=5.0, what="condition"):
    """Poll `predicate` (wall clock, bounded) — for real I/O that has no simulated clock.
    Returns the predicate's first true value."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.005)
    raise AssertionError(f"timed out waiting for {what}")


def read_available(fd, timeout=2.0, want=1) -> bytes:
    """Read from a pty master / socket fd until `want` bytes came or `timeout` passed."""
    out = bytearray()
    end = time.monotonic() + timeout
    while len(out) < want and time.monotonic() < end:
        ready, _, _ = select.select([fd], [], [], 0.02)
        if ready:
            out += os.read(fd, 4096)
    return bytes(out)


def repoint_symlink(path, target):
    """Make ``path`` a symlink to ``target`` atomically (a port that moves to a new pty)."""
    tmp = str(path) + ".tmp"
    if os.path.lexists(tmp):
        os.unlink(tmp)
    os.symlink(target, tmp)
    os.replace(tmp, path)


class Pty:
    """A pseudo-terminal whose slave is reached through a symlink the test controls, so the
    'port' can vanish (master closed) and come back (symlink repointed at a new pty)."""

    def __init__(self, link_path):
        self.link_path = str(link_path)
        self.master = None
        self.open_new()

    def open_new(self):
        master, slave = os.openpty()
        name = os.ttyname(slave)
        os.close(slave)  # the link opens it by name; the pty lives while the master is open
        self.master = master
        self._point(name)

    def _point(self, target):
        repoint_symlink(self.link_path, target)

    def vanish(self):
        """The port disappears: point the path nowhere first (so a recycled /dev/pts number
        of another process is never opened), then close the master."""
        self._point(self.link_path + ".gone")
        os.close(self.master)
        self.master = None

    def write(self, data: bytes):
        os.write(self.master, data)

    def close(self):
        if self.master is not None:
            os.close(self.master)
            self.master = None


class PtyRobot:
    """A virtual robot behind a pseudo-terminal, reached by the terminal as serial://PATH.

    The path is a symlink the test controls, so the "port" can vanish (master closed) and
    come back (a new pty behind the same path), like an HC-05 that drops out of range.
    The robot runs on a thread at ``speed`` × real time in 10 ms steps.
    """

    def __init__(self, path, speed=2.0, seed=0):
        from backend.sim import VirtualRobot, load_scene

        self.path = str(path)
        self.robot = VirtualRobot(load_scene("demo"), seed=seed)
        self.speed = speed
        self._lock = threading.Lock()
        self._master = None
        self._silent = False
        self._stop = threading.Event()
        self.open()
        self._thread = threading.Thread(target=self._run, name="pty robot", daemon=True)
        self._thread.start()

    def open(self):
        master, slave = os.openpty()
        name = os.ttyname(slave)
        os.close(slave)  # the link opens it by name; the pty lives while the master is open
        os.set_blocking(master, False)
        self._point(name)
        with self._lock:
            self._master = master

    def go_silent(self, silent: bool = True):
        """Stop (or resume) the robot's output while the port stays open: radio silence."""
        self._silent = silent

    def vanish(self):
        self._point(self.path + ".gone")  # never leave the path on a recycled /dev/pts number
        with self._lock:
            master, self._master = self._master, None
        if master is not None:
            os.close(master)

    def _point(self, target):
        repoint_symlink(self.path, target)

    def _run(self):
        step = 0.010
        next_t = time.monotonic()
        deadline = next_t + 120.0  # bound the thread whatever happens to the test
        while not self._stop.is_set() and time.monotonic() < deadline:
            with self._lock:
                master = None if self._silent else self._master
                if master is not None:
                    try:
                        data = os.read(master, 4096)
                    except (BlockingIOError, OSError):
                        data = b""
                    if data:
                        self.robot.receive(data)
                    out = self.robot.step(step)
                    try:
                        if out:
                            os.write(master, out)
                    except (BlockingIOError, OSError):
                        pass  # nobody reading (port closed): the bytes are lost, as on a radio
            next_t += step / self.speed
            delay = next_t - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_t = time.monotonic()

    def close(self):
        self._stop.set()
        self._thread.join(5)
        self.vanish()
        for p in (self.path, self.path + ".tmp"):
            if os.path.lexists(p):
                os.unlink(p)


class LinkScript:
    """A test-side script on a link, in the gateway's place: sends at link-clock times (from the
    link's own tick, so simulated time and the script agree) and logs (t, message) received."""

    def __init__(self, uri: str):
        self.link = open_link(uri, speed="max")
        self.encoder = wire.Encoder()
        self.decoder = wire.Decoder()
        self.log: list[tuple[float, object]] = []
        self.states: list[LinkState] = []
        self._script: list = []
        self._order = itertools.count()

    # -- script
    def at(self, t: float, *messages) -> None:
        """Send `messages` when the link clock reaches t (encoded then, so `seq` runs in order)."""
        heapq.heappush(self._script, (t, next(self._order), messages))

    def at_call(self, t: float, make) -> None:
        """At t, send what make(self) returns (a message, a list of them, raw bytes, or None)."""
        heapq.heappush(self._script, (t, next(self._order), make))

    def at_raw(self, t: float, data: bytes) -> None:
        """Send raw bytes (garbage, hand-made frames) when the link clock reaches t."""
        heapq.heappush(self._script, (t, next(self._order), data))

    def every(self, start: float, stop: float, period: float, make) -> float | None:
        """Send make(t) every `period` from `start` to before `stop`; returns the last time."""
        times = [start + i * period for i in range(math.ceil((stop - start) / period - 1e-9))]
        for t in times:
            self.at(t, make(t))
        return times[-1] if times else None

    def heartbeats(self, start: float, stop: float) -> None:
        self.every(start, stop, 0.2, lambda t: wire.Heartbeat(int(t * 1000), 0))

    def run(self, duration: float, timeout: float = 180) -> LinkScript:
        self.link.stop_at = self.link.clock() + duration
        self.link.start(self)
        try:
            assert self.link.wait(timeout=timeout), "link did not reach its end time"
        finally:
            self.link.close()
        return self

    # -- sink (link thread)
    def on_bytes(self, data: bytes, t: float) -> None:
        self.log += [(t, m) for m in self.decoder.feed(data)]

    def on_tick(self, t: float) -> None:
        while self._script and self._script[0][0] <= t:
            _, _, what = heapq.heappop(self._script)
            if callable(what):
                what = what(self)
                if what is None:
                    what = ()
                elif not isinstance(what, (bytes, list, tuple)):  # one message
                    what = (what,)
            raw = (
                what if isinstance(what, bytes) else b"".join(self.encoder.encode(m) for m in what)
            )
            if raw:
                self.link.write(raw)

    def on_link_state(self, state: LinkState, detail: str) -> None:
        self.states.append(state)

    # -- queries
    def of(self, cls, t0: float = 0.0, t1: float = float("inf")) -> list:
        return [m for t, m in self.log if isinstance(m, cls) and t0 <= t < t1]

    def timed(self, cls) -> list[tuple[float, object]]:
        return [(t, m) for t, m in self.log if isinstance(m, cls)]

    def errors(self, code: int) -> list[tuple[float, wire.Error]]:
        return [(t, m) for t, m in self.timed(wire.Error) if m.code == code]
