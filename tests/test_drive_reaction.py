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
                self.next_tick + 1e-6 >= self.session.drive_cadence.next_drive_t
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


def _just_after_a_keepalive(robot: Robot, t: float) -> float:
    robot.ticks_until(t)
    # up to just after a keep-alive
    robot.ticks_until(robot.session.drive_cadence.next_drive_t + 0.001)
    return robot.last_drive_t


def test_a_reaction_right_after_a_keepalive_goes_out_at_once():
    robot = Robot(2)  # a link without a baud rate (simulator, TCP): nothing to wait for
    last = _just_after_a_keepalive(robot, robot.cruise())
    cruising = robot.speed
    drives = robot.rotate(round(last + 0.002, 6), near_mm=600)
    assert len(drives) == 1 and drives[0].speed_mm_s < cruising


@pytest.mark.parametrize("baud", [9600, 115200])
def test_on_a_serial_link_a_reaction_waits_for_the_keepalive_to_be_on_the_wire(baud):
    robot = Robot(2, baud=baud)
    airtime = (p.PLAIN_OVERHEAD + 5) * 10 / baud  # 13.5 ms at 9600 baud, 1.1 ms at 115200
    last = _just_after_a_keepalive(robot, robot.cruise())
    cruising = robot.speed
    early = round(last + 0.0009, 6)
    assert robot.rotate(early, near_mm=600) == []  # held back …
    assert robot.session.on_tick(early) <= last + airtime + 1e-6  # … a hub would tick it then
    robot.ticks_until(last + DRIVE_PERIOD_S - 0.001)
    after = [(t_, d) for t_, _, d in robot.log if t_ > last]
    assert len(after) == 1 and last + airtime <= after[0][0] < last + airtime + 0.0101  # next tick
    assert after[0][1].speed_mm_s < cruising


def test_reactions_are_the_gap_apart_and_the_next_keepalive_is_left_out():
    robot = Robot(6)
    last = _just_after_a_keepalive(robot, robot.cruise())
    t1 = round(last + 0.015, 6)
    first = robot.rotate(t1, near_mm=900)
    assert len(first) == 1  # the first reaction
    t2 = round(t1 + 0.004, 6)  # a second verdict 4 ms later, with the obstacle nearer
    robot.link.t = t2
    robot.session.on_bytes(robot.frames(near_mm=500), t2)
    robot.session.update_perception(t2)
    assert robot._take(t2, "bytes") == []  # held back by DRIVE_REACT_GAP_S …
    robot.ticks_until(last + 2 * DRIVE_PERIOD_S + 0.001)
    after = [(t_, source, d) for t_, source, d in robot.log if t_ > t1]
    assert after[0][0] == pytest.approx(t1 + DRIVE_REACT_GAP_S, abs=0.0101)  # … then the next tick
    assert after[0][2].speed_mm_s < first[0].speed_mm_s
    # the keep-alive due at last + 50 ms is more than the gap after both: it goes out as usual
    assert [t_ for t_, source, _ in after if source == "keepalive"][0] == pytest.approx(
        last + DRIVE_PERIOD_S
    )


@pytest.mark.parametrize("seed", range(4))
def test_keepalive_cadence_and_spacing_hold_through_reactions(seed):
    """Random obstacle slices: the 20 Hz keep-alive stays on its grid (a reaction less than
    DRIVE_REACT_GAP_S before a keep-alive stands in for it), reactions are that far apart, and
    a reaction is slower, a stop or a new arc — never only faster."""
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
    reacted_at = [t_ for t_, source, _ in robot.log if source != "keepalive"]
    for slot in sorted(set(range(int(round(slots[-1])))) - set(np.round(slots).astype(int))):
        due = keepalives[0] + slot * DRIVE_PERIOD_S  # left out only where a reaction just went out
        assert any(0 <= due - t_ < DRIVE_REACT_GAP_S for t_ in reacted_at), (
            f"keep-alive at {due:.3f} s missing"
        )
    assert min(np.diff(reacted_at)) >= DRIVE_REACT_GAP_S - 1e-6
    assert not any(0 < k - r < DRIVE_REACT_GAP_S - 1e-6 for k in keepalives for r in reacted_at)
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
