"""Test helpers for links: a sink that records what a link delivers, a pty you can close, and
a virtual robot behind a pty (a serial robot in another thread, on its own clock)."""
from __future__ import annotations

import os
import select
import threading
import time

from backend.links import LinkState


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
