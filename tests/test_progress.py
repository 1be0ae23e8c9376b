"""Stuck detection and the restart after a command gap, on synthetic clocks."""
from __future__ import annotations

import math

import pytest

from backend.control import Arbiter, Mode
from backend.progress import ProgressWatch

DT = 0.05


def feed(watch, t0, seconds, pose_at, speed=200.0, turn=0.0, goal=lambda pose: 5.0 - pose[0]):
    t = t0
    while t < t0 + seconds:
        t += DT
        pose = pose_at(t)
        reason = watch.update(t, pose, speed, turn, goal(pose))
        if reason:
            return t, reason
    return t, None


def test_commanded_forward_but_not_moving_is_stalled():
    watch = ProgressWatch(stuck_after_s=10, stall_window_s=1.5)
    t, reason = feed(watch, 0.0, 5.0, lambda t: (0.0, 0.0, 0.0))
    assert reason.startswith("stalled") and t == pytest.approx(1.5, abs=0.11)


def test_turning_on_the_spot_against_something_is_stalled():
    watch = ProgressWatch(stuck_after_s=10, stall_window_s=1.5)
    _, reason = feed(watch, 0.0, 5.0, lambda t: (0.0, 0.0, 0.0), speed=0.0, turn=900.0)
    assert reason and "turning" in reason


def test_driving_is_not_stuck_and_shuttling_is_no_stall():
    watch = ProgressWatch(stuck_after_s=10, stall_window_s=1.5)
    assert feed(watch, 0.0, 8.0, lambda t: (0.2 * t, 0.0, 0.0))[1] is None
    # forward and back every second: net displacement ~0, path driven as commanded
    watch = ProgressWatch(stuck_after_s=100, stall_window_s=1.5)
    def shuttle(t):
        return (0.2 * (t % 1.0) if int(t) % 2 == 0 else 0.2 * (1 - t % 1.0), 0.0, 0.0)

    assert feed(watch, 0.0, 8.0, shuttle)[1] is None


def test_turning_in_a_corner_without_progress_is_stuck_after_the_timeout():
    watch = ProgressWatch(stuck_after_s=10, stall_window_s=1.5)
    t, reason = feed(watch, 0.0, 30.0, lambda t: (0.0, 0.0, math.remainder(0.9 * t, math.tau)),
                     speed=0.0, turn=900.0)
    assert reason.startswith("no progress") and t == pytest.approx(10.0, abs=0.2)


def test_a_detour_buys_time_but_not_for_ever():
    watch = ProgressWatch(stuck_after_s=10, stall_window_s=1.5)
    # moving along y (a detour: no nearer to a goal along x), 0.2 m/s
    t, reason = feed(watch, 0.0, 60.0, lambda t: (0.0, 0.2 * t, 0.0))
    assert reason.startswith("no progress") and t == pytest.approx(20.0, abs=0.2)


def test_a_short_gap_restarts_from_the_robots_reported_motion():
    arbiter = Arbiter()
    arbiter.take_manual(0.0)
    t = 0.0
    for _ in range(30):   # up to 300 mm/s
        t += DT
        arbiter.manual_setpoint(300, 0, t)
        arbiter.command(t)
    assert arbiter.last_command.speed_mm_s == 300
    arbiter.robot_motion(t + 0.2, 120.0, 0.0)   # the robot reports it slowed (say, a slope)
    arbiter.manual_setpoint(300, 0, t + 0.3)
    cmd = arbiter.command(t + 0.3)               # a 0.3 s gap: from 120, not from 300
    assert cmd.speed_mm_s == pytest.approx(120 + 600 * DT, abs=1) and arbiter.mode is Mode.MANUAL


def test_a_gap_the_robots_watchdog_saw_restarts_from_standstill_and_ends_manual():
    events = []
    arbiter = Arbiter(listener=lambda *e: events.append(e))
    arbiter.take_manual(0.0)
    t = 0.0
    for _ in range(30):
        t += DT
        arbiter.manual_setpoint(300, 0, t)
        arbiter.command(t)
    cmd = arbiter.command(t + 3.0)   # the gateway was suspended for 3 s
    assert cmd.is_stop and arbiter.mode is Mode.IDLE
    assert any(kind == "error" and "no command for 3.0 s" in text for _, kind, text, _ in events)
    arbiter.take_manual(t + 3.01)
    arbiter.manual_setpoint(300, 0, t + 3.01)
    # from 0 again
    assert arbiter.command(t + 3.0 + DT).speed_mm_s == pytest.approx(600 * DT, abs=1)


def test_the_operators_speed_limit_lowers_the_profiles_never_raises_it():
    from backend.control import Limits
    arbiter = Arbiter(limits=Limits(max_speed_mm_s=150))
    arbiter.set_speed_cap(400)           # the slider above the profile: the profile holds
    arbiter.take_manual(0.0)
    t = 0.0
    for _ in range(40):
        t += DT
        arbiter.manual_setpoint(500, 0, t)
        arbiter.command(t)
    assert arbiter.last_command.speed_mm_s == 150
    arbiter.set_speed_cap(100)           # below it: the slider holds
    for _ in range(20):
        t += DT
        arbiter.manual_setpoint(500, 0, t)
        arbiter.command(t)
    assert arbiter.last_command.speed_mm_s == 100
    with pytest.raises(ValueError):
        arbiter.set_speed_cap(float("nan"))
