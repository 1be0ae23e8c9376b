"""The robot's side of the latency benchmark, in a process of its own: writes, reads, stamps.

    python -m bench.latency_robot MASTER_FD --slices 150 --trials 30

Writes the virtual robot's uplink (the demo room, bench/streams.py) into the master side of
the pty the session reads, and reads what the session sends back. Being a separate process,
its stamps do not wait for the interpreter lock of the process being timed (the session, and
in the GUI variants the window), so they are the robot's view of the wire:

* a slice is stamped ``time.perf_counter()`` *right before* the `os.write` of its frame — a
  lower bound of the moment its last byte is in the pty. (The stamp after the write returns
  is kept too: with the session's link thread at real-time priority the kernel may run the
  session before the writer returns, so "after" can be later than the session's own stamps —
  the negative p50 of the runs before 2026-12-16. ``write_us`` says how long writes took.)
* a DRIVE is stamped right after the `os.read` that brought its last byte — an upper bound of
  its arrival. A figure from these two stamps is never shorter than the true latency.

`time.perf_counter` is CLOCK_MONOTONIC, system-wide on Linux, so these stamps compare with the
session's in the other process.

Two phases. **Verdict**: the robot stands in the demo room, the terminal idle; after an untimed
prefill (two sweeps in the store), `--slices` slices at the A1's cadence (one a rotation,
133 ± 5 ms), every other frame written 3 ms ahead so that each timed write is one slice frame.
Then the robot prints ``phase drive`` and waits for AUTO (a DRIVE with mode 1). **Drive**:
`--trials` trials, each on fresh ground — the odometry jumps 20 m ahead, beyond the 4 m square
perception processes, so no obstacle of an earlier trial is in range — then clear rotations
until the robot is told ≥ 100 mm/s, then one slice showing an obstacle 0.5–0.9 m straight
ahead. The odometry follows the DRIVEs read (closed loop: no stall). Prints one JSON line.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import random
import select
import sys
import threading
import time

import numpy as np

from backend import protocol as p
from bench.streams import capture

PREFILL_S = 6.0  # robot stream fed untimed first, so the store holds two sweeps
STREAM_S = 30.0  # then this much more of it, repeated as needed
TELEPORT_MM = 20_000  # each drive trial starts this far on (perception's square is ±4 m)
MOVING_MM_S = 100  # a trial's obstacle comes once the robot is told at least this
DRIVE = int(p.MsgType.DRIVE)


class Wire:
    """Reads the session's downlink; stamps each DRIVE (seq, speed, turn, mode, t read)."""

    def __init__(self, master: int):
        self.master = master
        self.drives: list[tuple[float, int, int, int, int]] = []
        self.stop = threading.Event()
        self._buf = bytearray()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            ready, _, _ = select.select([self.master], [], [], 0.05)
            if not ready:
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            t = time.perf_counter()
            self._buf += data
            self._frames(t)

    def _frames(self, t: float) -> None:
        buf = self._buf
        while len(buf) >= p.HEADER_LEN:
            start = buf.find(p.MAGIC)
            if start < 0:
                del buf[:-1]
                return
            del buf[:start]
            if len(buf) < p.HEADER_LEN:
                return
            end = p.PLAIN_OVERHEAD + buf[5]
            if len(buf) < end:
                return
            frame = bytes(buf[:end])
            del buf[:end]
            if frame[3] == DRIVE:
                msgs = p.decode(frame)
                if msgs and isinstance(msgs[0], p.Drive):
                    d = msgs[0]
                    self.drives.append((t, frame[4], d.speed_mm_s, d.turn_mrad_s, d.mode))

    @property
    def last(self) -> tuple[float, int, int, int, int] | None:
        return self.drives[-1] if self.drives else None


class Robot:
    """The uplink: the demo capture's frames re-encoded in order, its odometry replaced."""

    def __init__(self, master: int, wire: Wire, seed: int = 5):
        self.master = master
        self.wire = wire
        stream, self.source = capture(PREFILL_S + STREAM_S)
        # The capture's robot had no gateway: its state says "gateway link lost" after 1 s and
        # its ERRORs report that. This robot has one (the session), so neither goes out.
        self.messages = [_linked(m) for m in p.decode(stream) if not isinstance(m, p.Error)]
        self.parent = os.getppid()
        self.pos = 0
        self.encoder = p.Encoder()
        self.rng = random.Random(seed)
        self.x = self.y = self.heading = 0.0
        self.pose_t = time.monotonic()
        self.slices = 0
        self.timed: list[tuple[int, float, float, str]] = []  # (slice number, before, after, phase)

    def _write(self, data: bytes) -> tuple[float, float]:
        before = time.perf_counter()
        view = memoryview(data)
        while view:
            n = os.write(self.master, view)
            view = view[n:]
        return before, time.perf_counter()

    def _odometry(self) -> p.Odometry:
        now = time.monotonic()
        last = self.wire.last
        if last is not None:  # the robot does what it was last told (closed loop)
            dt = now - self.pose_t
            self.heading += last[3] / 1000.0 * dt
            self.x += last[2] * dt * np.cos(self.heading)
            self.y += last[2] * dt * np.sin(self.heading)
        self.pose_t = now
        wrapped = (self.heading + np.pi) % (2 * np.pi) - np.pi
        return p.Odometry(
            int(now * 1000) & 0xFFFFFFFF, int(self.x), int(self.y), int(round(wrapped * 1000))
        )

    def _next(self):
        if os.getppid() != self.parent:  # the worker is gone (a timeout killed it): stop too
            raise SystemExit("latency robot: the worker is gone")
        if self.pos >= len(self.messages):
            self.pos = 0  # the stream repeats (its rotation numbers jump once: harmless)
        m = self.messages[self.pos]
        self.pos += 1
        return m

    def rotation(self, phase: str | None, near_mm: int | None = None, paced: bool = True) -> None:
        """Everything up to the next slice (3 ms ahead), then the slice; timed if `phase`."""
        ahead = []
        while True:
            m = self._next()
            if isinstance(m, p.ScanSlice):
                break
            ahead.append(self._odometry() if isinstance(m, p.Odometry) else m)
        if near_mm is not None:
            m = obstacle_slice(m, near_mm)
        if ahead:
            self._write(b"".join(self.encoder.encode(a) for a in ahead))
        time.sleep(0.003 if paced else 0.0005)
        before, after = self._write(self.encoder.encode(m))
        self.slices += 1
        if phase is not None:
            self.timed.append((self.slices, before, after, phase))
        if paced:
            time.sleep(self.rng.uniform(0.125, 0.135))  # + the 3 ms above: one slice a rotation

    def teleport(self) -> None:
        self.x += TELEPORT_MM * np.cos(self.heading)
        self.y += TELEPORT_MM * np.sin(self.heading)


def _linked(m):
    """`m` with the "gateway link lost" state bit cleared (HEARTBEAT, TELEMETRY)."""
    if isinstance(m, (p.Heartbeat, p.Telemetry)) and m.state & p.State.LINK_LOST:
        return dataclasses.replace(m, state=m.state & ~int(p.State.LINK_LOST))
    return m


def obstacle_slice(m: p.ScanSlice, near_mm: int) -> p.ScanSlice:
    """`m` with the samples within ±5° of straight ahead at `near_mm`, at the lidar's height."""
    distance, offset = p.unpack_samples(m.samples)
    beta_q6 = m.beta_start_q6 + p.Q6_PER_Q3 * offset.astype(np.int64)
    distance = distance.astype(np.int64)
    distance[np.abs(beta_q6) <= 5 * 64] = near_mm
    return p.ScanSlice.from_samples(m.rotation, m.step, m.flags, 0, 0, beta_q6, distance)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("master", type=int)
    ap.add_argument("--slices", type=int, default=150)
    ap.add_argument("--trials", type=int, default=30)
    args = ap.parse_args(argv)
    wire = Wire(args.master)
    robot = Robot(args.master, wire)
    prefill = int(PREFILL_S * 7.5)
    for _ in range(prefill):
        robot.rotation(None, paced=False)
    time.sleep(0.2)
    for _ in range(args.slices):
        robot.rotation("verdict")
    print("phase drive", flush=True)
    deadline = time.monotonic() + 10
    while not any(d[4] == 1 for d in wire.drives[-5:]):  # AUTO engaged (the DRIVE's mode byte)
        if time.monotonic() > deadline:
            print(json.dumps({"error": "no DRIVE in AUTO within 10 s of asking for it"}))
            return 1
        robot.rotation(None)
    trials = []
    for _ in range(args.trials):
        robot.teleport()
        for _ in range(12):
            robot.rotation(None)
            last = wire.last
            if last is not None and last[2] >= MOVING_MM_S:
                break
        last = wire.last
        robot.rotation("drive", near_mm=robot.rng.randrange(500, 900))
        trials.append((robot.slices, last[2] if last else 0))
    time.sleep(0.3)
    wire.stop.set()
    print(
        json.dumps(
            {
                "source": robot.source,
                "slices": robot.slices,
                "timed": robot.timed,
                "trials": trials,
                "drives": wire.drives,
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
