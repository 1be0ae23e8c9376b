"""A verdict that makes the command react (slower, a stop, a new block) sends its DRIVE at once.

The session is driven by hand on a link whose clock the test sets (no sleeps): a synthetic
robot — a wall at 3.5 m all round, slices of the ±20° window, odometry that follows the DRIVE
commands it was sent — cruises in AUTO until one slice shows an obstacle ahead. The bytes the
session wrote are decoded after every call, so "before the next tick" is exact.
"""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from backend import protocol as p
from backend.control import COMMAND_GAP_S, Mode
from backend.links import Link, LinkState
from backend.links.base import StreamLink
from backend.session import DRIVE_PERIOD_S, DRIVE_REACT_GAP_S, DRIVE_REACT_TURN_MRAD_S, RobotSession

ROTATION_S = 0.133  # one slice a rotation, the A1 at 7.5 Hz
WALL_MM = 3500


class HandLink(Link):
    def __init__(self, uri="hand://robot", baud=None):
        super().__init__(uri)
        self.t = 0.0
        self.sent = bytearray()
        if baud is not None:
            self.baud = baud

    def clock(self):
        return self.t

    def write(self, data):
        self.sent += data

    def drives(self) -> list[p.Drive]:
        msgs = p.decode(bytes(self.sent))
        self.sent.clear()
        return [m for m in msgs if isinstance(m, p.Drive)]


class Robot:
    """A virtual robot by hand: frames for one rotation at a time; it moves as last told."""

    def __init__(self, seed: int = 0, baud=None):
        self.rng = random.Random(seed)
        self.link = HandLink(baud=baud)
        self.session = RobotSession(self.link)
        self.session.on_link_state(LinkState.CONNECTED, "by hand")
        self.encoder = p.Encoder()
        self.rotation = 0
        self.x_mm = self.y_mm = self.heading = 0.0
        self.speed = self.turn = 0  # what the last DRIVE on the wire said
        self.next_tick = 0.0
        self.log: list[
            tuple[float, str, p.Drive]
        ] = []  # (t, "keepalive" | "tick" | "bytes", DRIVE)
        self.link.drives()

    def _take(self, t: float, source: str) -> list[p.Drive]:
        drives = self.link.drives()
        for d in drives:
            self.log.append((t, source, d))
            self.speed, self.turn = d.speed_mm_s, d.turn_mrad_s
        return drives

    def ticks_until(self, t: float) -> None:
        """Tick the session every 10 ms up to (not including) t, as a link thread does."""
        while self.next_tick < t - 1e-9:
            self.link.t = self.next_tick
            keepalive = (
                self.next_tick + 1e-6 >= self.session._next_drive_t
            )  # the 20 Hz stream's turn
            self.session.on_tick(self.next_tick)
            self._take(self.next_tick, "keepalive" if keepalive else "tick")
            self.next_tick = round(self.next_tick + 0.010, 6)

    def frames(self, near_mm: int | None) -> bytes:
        k = self.rotation
        self.rotation += 1
        msgs: list[p.Message] = [
            p.Odometry(
                int(self.link.t * 1000),
                int(self.x_mm),
                int(self.y_mm),
                int(round(math.remainder(self.heading, math.tau) * 1000)),
            )
        ]
        betas = np.arange(26 * 64, 334 * 64, 128)
        for i, chunk in enumerate(np.array_split(betas, 3)):
            flags = int(p.PlanarFlag.LAST_CHUNK) if i == 2 else 0
            msgs.append(
                p.PlanarScan.from_samples(k & 0xFFFF, i, flags, chunk, np.full(len(chunk), WALL_MM))
            )
        beta = np.round(np.linspace(-20, 20, 30) * 64).astype(int)
        distance = np.full(30, WALL_MM)
        alpha = 100 * (k % 21)
        if near_mm is not None:  # an obstacle straight ahead, at the lidar's height
            distance[12:18] = near_mm
            alpha = 0
        first = int(p.SliceFlag.FIRST_OF_SWEEP) if k % 21 == 0 else 0
        msgs.append(
            p.ScanSlice.from_samples(k & 0xFFFF, k % 21, first, alpha, alpha, beta, distance)
        )
        return b"".join(self.encoder.encode(m) for m in msgs)

    def rotate(self, t: float, near_mm: int | None = None) -> list[p.Drive]:
        """Ticks up to t, then one rotation's frames at t; the DRIVEs they sent at once."""
        self.ticks_until(t)
        self.heading += self.turn / 1000 * ROTATION_S
        self.x_mm += self.speed * ROTATION_S * math.cos(self.heading)
        self.y_mm += self.speed * ROTATION_S * math.sin(self.heading)
        self.link.t = t
        self.session.on_bytes(self.frames(near_mm), t)
        return self._take(t, "bytes")

    @property
    def last_drive_t(self) -> float:
        return self.log[-1][0]

    def between_keepalives(self, t: float) -> float:
        """A time after t, 11–39 ms after the last DRIVE (so inside neither limit nor tick)."""
        self.ticks_until(t)
        return round(self.last_drive_t + self.rng.uniform(0.011, 0.039), 6)

    def cruise(self, rotations: int = 12, t0: float = 0.0) -> float:
        """AUTO engaged, clear rotations until the robot cruises; returns the next slice time."""
        t = t0
        for k in range(rotations):
            self.rotate(t)
            if k == 2:
                self.session.arbiter.engage_auto(t)
            t = round(t + ROTATION_S, 6)
        snap = self.session.snapshot(points=False)
        assert snap.mode is Mode.AUTO and snap.drive.note == "cruising" and self.speed > 100, (
            snap.drive
        )
        return t


@pytest.mark.parametrize("seed", range(6))
def test_an_obstacle_slice_sends_a_slower_drive_before_the_next_tick(seed):
    robot = Robot(seed)
    t = robot.cruise()
    cruising = robot.speed
    t = robot.between_keepalives(t)  # the slice lands between two keep-alives
    near = robot.rng.randrange(450, 900)
    drives = robot.rotate(t, near_mm=near)
    assert len(drives) == 1, "the reacting DRIVE went out inside on_bytes"
    assert drives[0].speed_mm_s < cruising and drives[0].mode == p.DriveMode.AUTO
    drive = robot.session.snapshot(points=False).drive  # slowing, blocked or steering round it
    assert drive.note != "cruising" or drive.turn_mrad_s != 0


def test_without_reactions_the_same_slice_waits_for_the_tick():
    robot = Robot(1)
    robot.session.drive_reactions = False
    t = robot.between_keepalives(robot.cruise())
    cruising = robot.speed
    assert robot.rotate(t, near_mm=600) == []
    robot.ticks_until(t + DRIVE_PERIOD_S + 0.001)
    after = [(source, d) for t_, source, d in robot.log if t_ > t]
    assert after[0][0] == "keepalive" and after[0][1].speed_mm_s < cruising  # up to 50 ms later


def test_a_reaction_inside_the_rate_limit_goes_out_when_the_gap_has_passed():
    robot = Robot(2)
    t = robot.cruise()
    robot.ticks_until(t)
    robot.ticks_until(robot.session._next_drive_t + 0.001)  # up to just after a keep-alive
    last_drive_t = robot.last_drive_t
    early = round(last_drive_t + 0.004, 6)  # 4 ms after a keep-alive
    cruising = robot.speed
    assert robot.rotate(early, near_mm=600) == []  # held back by the rate limit …
    robot.ticks_until(last_drive_t + DRIVE_REACT_GAP_S + 0.0005)
    robot.ticks_until(last_drive_t + DRIVE_REACT_GAP_S + 0.0105)
    after = [(t_, d) for t_, _, d in robot.log if t_ > last_drive_t]
    assert (
        after and abs(after[0][0] - (last_drive_t + DRIVE_REACT_GAP_S)) < 1e-6
    )  # … then sent at once
    assert after[0][1].speed_mm_s < cruising
    assert robot.session.on_tick(robot.next_tick) <= robot.next_tick + DRIVE_PERIOD_S


def test_the_rate_limit_follows_a_slow_links_baud():
    robot = Robot(3, baud=9600)  # a 13-byte DRIVE takes 13.5 ms on the wire at 9600 baud
    assert robot.session._drive_gap_s == pytest.approx(2 * 13 * 10 / 9600)
    assert Robot(3, baud=115200).session._drive_gap_s == DRIVE_REACT_GAP_S


@pytest.mark.parametrize("seed", range(4))
def test_keepalive_cadence_and_spacing_hold_through_reactions(seed):
    """Random obstacle slices: the 20 Hz keep-alive stays on its grid (a reaction less than the
    rate limit before a keep-alive stands in for it), no two DRIVEs closer than the rate limit,
    and a reaction is slower, a stop or a new arc — never only faster."""
    robot = Robot(seed)
    t = robot.cruise()
    start = len(robot.log)
    for _ in range(30):
        near = robot.rng.choice([None, None, robot.rng.randrange(450, 1500)])
        robot.rotate(t, near_mm=near)
        t = round(t + ROTATION_S + robot.rng.uniform(-0.005, 0.005), 6)
    assert robot.session.arbiter.mode is Mode.AUTO  # no mode change restarted the stream
    del robot.log[:start]
    keepalives = [t_ for t_, source, _ in robot.log if source == "keepalive"]
    slots = (np.array(keepalives) - keepalives[0]) / DRIVE_PERIOD_S
    assert len(keepalives) > 50 and np.allclose(slots, np.round(slots)), (
        "a keep-alive moved off its grid"
    )
    sent_at = [t_ for t_, _, _ in robot.log]
    for slot in sorted(set(range(int(round(slots[-1])))) - set(np.round(slots).astype(int))):
        due = keepalives[0] + slot * DRIVE_PERIOD_S  # skipped only where a reaction just went out
        assert any(0 <= due - t_ < DRIVE_REACT_GAP_S for t_ in sent_at), (
            f"keep-alive at {due:.3f} s missing"
        )
    assert min(np.diff(sent_at)) >= DRIVE_REACT_GAP_S - 1e-6
    reactions = [(i, d) for i, (t_, source, d) in enumerate(robot.log) if source != "keepalive"]
    assert reactions, "no reaction in 30 rotations with obstacles"
    for i, d in reactions:
        before = robot.log[i - 1][2]
        assert (
            abs(d.speed_mm_s) < abs(before.speed_mm_s)
            or (d.speed_mm_s == 0 == d.turn_mrad_s)
            or abs(d.turn_mrad_s - before.turn_mrad_s) >= DRIVE_REACT_TURN_MRAD_S - 1
        )


def test_no_reaction_outside_auto():
    robot = Robot(4)
    t = robot.cruise()
    robot.session.drive(200, 0)  # the operator takes over: MANUAL
    t = robot.between_keepalives(t)
    assert robot.session.arbiter.mode is Mode.MANUAL
    assert robot.rotate(t, near_mm=500) == []


def test_a_verdict_after_a_stall_never_sends_the_stale_command():
    """The link thread stalled (no tick, no bytes) longer than the robot's watchdog: the first
    verdict after it must not resume the old speed — the arbiter's gap rule ends AUTO."""
    robot = Robot(5)
    t = robot.cruise()
    robot.ticks_until(t)
    stalled_from = robot.next_tick
    woke = round(stalled_from + 0.7, 6)
    robot.next_tick = woke  # the ticks of the stall never ran
    robot.rotate(woke, near_mm=700)
    robot.ticks_until(woke + 0.5)
    after = [d for t_, _, d in robot.log if t_ >= woke]
    assert all(d.speed_mm_s == 0 and d.turn_mrad_s == 0 for d in after)  # a stop, or nothing
    assert robot.session.snapshot(points=False).mode is Mode.IDLE
    assert woke - stalled_from > COMMAND_GAP_S


class _Stream(StreamLink):
    """A stream link over a list, to see when its I/O thread sends."""

    def __init__(self):
        super().__init__("list://robot")
        self.wire: list[bytes] = []
        self.inside_sink = False
        self.sent_inside: list[bool] = []

    def _connect(self):
        return self.wire

    def _read(self, handle):
        return b""

    def _send(self, handle, data):
        handle.append(data)
        self.sent_inside.append(self.inside_sink)

    def _disconnect(self, handle):
        pass


def test_flush_now_sends_inside_the_sink_call_on_the_io_thread_only():
    link = _Stream()
    link.state = LinkState.CONNECTED
    link._handle = link.wire
    link.write(b"from another thread")
    link.flush_now()  # not the I/O thread: stays queued
    assert link.wire == [] and len(link._out) == len(b"from another thread")
    import threading

    link._thread = threading.current_thread()  # as if this were the link's I/O thread
    link.inside_sink = True
    link.write(b"drive")
    link.flush_now()
    assert link.wire == [b"from another threaddrive"] and link.sent_inside == [True]
