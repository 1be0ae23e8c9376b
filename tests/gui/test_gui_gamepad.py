"""Gamepad driving: a fake device reader (the joystick read interface only) behind the real
poller, QTimer, window, terminal and a sim:// robot; and the terminal without pygame."""

from __future__ import annotations

import math
import sys

import pytest
from guisupport import connect_sim, snapshot

from app.gamepad import NO_SUPPORT, POLL_HZ, SEARCH_HZ, GamepadPoller, GamepadState
from app.settings import Settings
from app.window import DEFAULT_SIZE, MainWindow
from backend.control import Mode

PAD = "Fake Pad (test)"


class FakePad:
    """Stands in for PygameReader: ``state`` is what the next poll reads (None: unplugged)."""

    def __init__(self, state: GamepadState | None = None):
        self.state = state
        self.reads = 0
        self.closed = False

    def read(self) -> GamepadState | None:
        self.reads += 1
        return self.state

    def close(self) -> None:
        self.closed = True

    def hold(self, x=0.0, y=0.0, *buttons: str) -> None:
        self.state = GamepadState(PAD, x, y, frozenset(buttons))


def _make_window(qtbot, tmp_path, reader_factory):
    w = MainWindow(settings=Settings(str(tmp_path / "terminal.ini")), gamepad_reader=reader_factory)
    qtbot.addWidget(w)
    w.resize(*DEFAULT_SIZE)
    w.show()
    qtbot.waitExposed(w)
    return w


@pytest.fixture
def pad():
    return FakePad()


@pytest.fixture
def pad_window(qtbot, tmp_path, pad):
    w = _make_window(qtbot, tmp_path, lambda: pad)
    yield w
    w.close()


def _polled(qtbot, pad, polls: int = 2) -> None:
    """Wait until the poller has read the pad's current state (a fixed sleep can miss a
    release entirely on a loaded machine, and then the next press is no new edge)."""
    seen = pad.reads
    qtbot.waitUntil(lambda: pad.reads >= seen + polls, timeout=5000)


def _moved(a, b) -> float:
    return math.hypot(b.pose[0] - a.pose[0], b.pose[1] - a.pose[1])


def test_stick_drives_the_robot_and_b_latches_the_estop(qtbot, pad_window, pad):
    window, drive = pad_window, pad_window.drive
    qtbot.waitUntil(lambda: drive.gamepad_label.text() == "Gamepad: none", timeout=3000)
    pad.hold()  # plugged in (hot-plug): the label names it
    qtbot.waitUntil(lambda: drive.gamepad_label.text() == f"Gamepad: {PAD}", timeout=2000)
    connect_sim(qtbot, window, speed=4)  # 25 Hz wall = 6 Hz simulated: inside the 500 ms timeout
    assert snapshot(window).mode is Mode.IDLE  # a stick at rest does not take over

    start = snapshot(window)
    pad.hold(0.0, -1.0)  # full forward
    qtbot.waitUntil(lambda: snapshot(window).mode is Mode.MANUAL, timeout=5000)
    qtbot.waitUntil(lambda: snapshot(window).drive.speed_mm_s > 50, timeout=5000)
    qtbot.waitUntil(lambda: _moved(start, snapshot(window)) > 0.10, timeout=10000)
    assert snapshot(window).pose[0] > start.pose[0] + 0.08  # forward is +x
    assert drive.override_button.isChecked()

    pad.hold()  # back to rest: a final zero, the robot stops but stays in MANUAL
    qtbot.waitUntil(lambda: snapshot(window).drive.speed_mm_s == 0, timeout=5000)
    assert snapshot(window).mode is Mode.MANUAL

    pad.hold(0.0, -1.0)
    qtbot.waitUntil(lambda: snapshot(window).drive.speed_mm_s > 50, timeout=5000)
    pad.hold(0.0, -1.0, "b")  # e-stop while driving, stick still held: the button wins
    qtbot.waitUntil(lambda: snapshot(window).mode is Mode.ESTOP, timeout=5000)
    assert snapshot(window).drive.speed_mm_s == 0
    pad.hold(0.0, -1.0)  # button released, stick still forward: latched, nothing moves
    qtbot.wait(300)
    assert snapshot(window).mode is Mode.ESTOP and snapshot(window).drive.speed_mm_s == 0

    pad.hold(0.0, -1.0, "start")  # reset → IDLE, and the held stick does not restart it
    qtbot.waitUntil(lambda: snapshot(window).mode is Mode.IDLE, timeout=5000)
    qtbot.wait(300)
    assert snapshot(window).mode is Mode.IDLE
    pad.hold()
    _polled(qtbot, pad)
    pad.hold(0.0, 1.0)  # from rest, backwards: takes over again
    qtbot.waitUntil(lambda: snapshot(window).drive.speed_mm_s < -50, timeout=5000)

    pad.state = None  # unplugged while driving: label says so, the robot is told zero
    qtbot.waitUntil(lambda: drive.gamepad_label.text() == "Gamepad: none", timeout=2000)
    qtbot.waitUntil(lambda: snapshot(window).drive.speed_mm_s == 0, timeout=5000)
    assert any(f"gamepad: {PAD}" in line for line in window.log.lines())


def test_a_toggles_manual_override(qtbot, pad_window, pad):
    window = pad_window
    pad.hold()
    connect_sim(qtbot, window, speed=4)
    pad.hold(0, 0, "a")
    qtbot.waitUntil(lambda: snapshot(window).mode is Mode.MANUAL, timeout=5000)
    qtbot.wait(200)  # held: one toggle per press, not one per poll
    assert snapshot(window).mode is Mode.MANUAL
    pad.hold()
    _polled(qtbot, pad)  # the release is seen, so the next press is a new edge
    pad.hold(0, 0, "a")
    qtbot.waitUntil(lambda: snapshot(window).mode is Mode.IDLE, timeout=5000)


def test_poller_edges_and_final_zero(qtbot, pad):
    """The poller alone (its real timer), signals recorded."""
    seen = []
    poller = GamepadPoller(lambda: (200, 480), reader_factory=lambda: pad)
    for name in ("setpoint", "estop_requested", "manual_toggle_requested", "estop_reset_requested",
                 "device_changed"):
        getattr(poller, name).connect(lambda *args, n=name: seen.append((n, *args)))
    pad.hold(0.05, 0.05)  # drift inside the dead zone
    poller.start()
    try:
        qtbot.waitUntil(lambda: pad.reads >= 3, timeout=2000)
        assert seen == [("device_changed", PAD)]  # named once, no setpoint for a drifting stick

        seen.clear()
        pad.hold(-1.0, 0.0)  # full left
        qtbot.waitUntil(lambda: len(seen) >= 3, timeout=2000)
        assert set(seen) == {("setpoint", 0, 480)}  # repeated every poll while deflected

        reads = pad.reads
        pad.hold(-1.0, 0.0, "b", "start", "a")  # e-stop wins: the stick and other buttons ignored
        qtbot.waitUntil(lambda: pad.reads >= reads + 4, timeout=2000)
        tail = seen[seen.index(("setpoint", 0, 0)):]
        # final zero, one e-stop per press
        assert tail == [("setpoint", 0, 0), ("estop_requested",)]

        seen.clear()
        pad.hold(0, 0, "start")  # still held since the e-stop: no new press, so no reset yet
        qtbot.waitUntil(lambda: pad.reads >= reads + 8, timeout=2000)
        assert seen == []
        pad.hold()
        qtbot.waitUntil(lambda: pad.reads >= reads + 10, timeout=2000)
        pad.hold(0, 0, "start")
        qtbot.waitUntil(lambda: ("estop_reset_requested",) in seen, timeout=2000)
        pad.state = None
        qtbot.waitUntil(lambda: ("device_changed", "none") in seen, timeout=2000)
        # no zero: not driving
        assert seen == [("estop_reset_requested",), ("device_changed", "none")]
        assert poller._timer.interval() == 1000 // SEARCH_HZ   # unplugged: only looks for a pad
        pad.hold()
        qtbot.waitUntil(lambda: ("device_changed", PAD) in seen, timeout=2000)
        assert poller._timer.interval() == 1000 // POLL_HZ
    finally:
        poller.stop()
    assert pad.closed
    poller.start()  # after stop (a window closed before its scheduled start): stays stopped
    assert poller.reader is None


def test_a_failing_reader_is_reported_once_and_stops(qtbot):
    class Broken(FakePad):
        def read(self):
            self.reads += 1
            raise OSError("device unplugged mid-read")

    broken = Broken()
    poller = GamepadPoller(lambda: (200, 480), reader_factory=lambda: broken)
    texts = []
    poller.device_changed.connect(texts.append)
    poller.start()  # never raises
    qtbot.wait(200)
    assert texts == ["gamepad stopped: OSError: device unplugged mid-read"]
    assert broken.reads == 1 and broken.closed


def test_without_pygame_the_label_says_so(qtbot, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)  # `import pygame` raises ImportError
    from app.gamepad import open_reader

    window = _make_window(qtbot, tmp_path, open_reader)
    try:
        qtbot.waitUntil(
            lambda: window.drive.gamepad_label.text() == f"Gamepad: {NO_SUPPORT}", timeout=3000
        )
        qtbot.wait(200)
        assert sum(NO_SUPPORT in line for line in window.log.lines()) == 1  # reported once
        assert window.gamepad.reader is None
    finally:
        window.close()
