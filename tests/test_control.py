"""Arbiter (modes, takeover, limits, events) and the AUTO policy, on synthetic clocks."""
from __future__ import annotations

import math

import numpy as np
import pytest

from backend.control import WIRE_MODE, Arbiter, AutoParams, DriveCommand, Limits, Mode
from backend.geometry import odom_to_robot
from backend.perception import Perception, PerceptionParams

PERIOD = 0.05  # the session's 20 Hz command period


class Recorder:
    """Collects the arbiter's events."""

    def __init__(self):
        self.events: list[tuple[float, str, str, dict]] = []

    def __call__(self, t, kind, text, data):
        self.events.append((t, kind, text, data))

    def modes(self):
        return [(d["from"], d["to"]) for _, kind, _, d in self.events if kind == "mode"]

    def texts(self, kind):
        return [text for _, k, text, _ in self.events if k == kind]


def run(arbiter, t0, seconds, perception=None):
    """Commands every period from t0 for `seconds`; returns (times, commands)."""
    times = t0 + PERIOD * np.arange(1, int(round(seconds / PERIOD)) + 1)
    return times, [arbiter.command(float(t), perception) for t in times]


def free_space(t, pose=(0.0, 0.0, 0.0)):
    """A fresh update that sees only a wall far behind the robot."""
    far_behind = np.array(
        [[pose[0] - 3.0, pose[1] + y, 0.15] for y in (-0.5, 0.0, 0.5)], np.float32
    )
    return Perception().update(far_behind, pose, now=t)


@pytest.fixture
def rec():
    return Recorder()


@pytest.fixture
def arbiter(rec):
    return Arbiter(listener=rec)


# -- modes and takeover ---------------------------------------------------------------------------

def test_starts_idle_and_holds_still(arbiter):
    assert arbiter.mode is Mode.IDLE and Mode.IDLE.value == "IDLE"
    _, cmds = run(arbiter, 0.0, 0.5, free_space(0.0))
    assert all(c == DriveCommand(0, 0, Mode.IDLE, "idle") for c in cmds)


def test_operator_takeover_overrides_auto_within_one_period(arbiter, rec):
    arbiter.engage_auto(0.0)
    t = 0.0
    for _ in range(20):  # cruising in AUTO
        t += PERIOD
        arbiter.command(t, free_space(t))
    assert arbiter.last_command.speed_mm_s > 100 and arbiter.mode is Mode.AUTO
    arbiter.take_manual(t + 0.005)  # the operator presses a drive key
    arbiter.manual_setpoint(-100, 300, t + 0.01)
    assert arbiter.mode is Mode.MANUAL  # at once, not at the next command
    cmd = arbiter.command(t + PERIOD, free_space(t))
    assert cmd.mode is Mode.MANUAL and cmd.note == "manual"
    # The very next command already moves toward the operator's setpoint (braking limit).
    assert cmd.speed_mm_s < arbiter.limits.max_speed_mm_s
    assert cmd.speed_mm_s == pytest.approx(250 - 1200 * PERIOD, abs=2)
    assert cmd.turn_mrad_s == pytest.approx(300, abs=1)
    assert rec.modes() == [("IDLE", "AUTO"), ("AUTO", "MANUAL")]
    assert "operator took over from AUTO" in rec.texts("mode")[-1]


def test_manual_setpoint_is_reached_within_the_limits(arbiter):
    arbiter.take_manual(0.0)
    arbiter.manual_setpoint(200, 0, 0.0)
    times, cmds = run(arbiter, 0.0, 0.45)
    for t in times:
        arbiter.manual_setpoint(200, 0, float(t))
    speeds = [c.speed_mm_s for c in cmds]
    assert speeds[0] == pytest.approx(600 * PERIOD, abs=1)  # accel limit: 30 mm/s per 50 ms
    assert np.all(np.diff(speeds) <= 600 * PERIOD + 1)
    assert speeds[-1] == 200


def test_stale_manual_input_stops_and_stays_manual(arbiter, rec):
    t = 0.0
    arbiter.take_manual(t)
    for _ in range(12):  # 0.6 s of fresh setpoints: up to 300 mm/s
        arbiter.manual_setpoint(300, 0, t)
        t += PERIOD
        arbiter.command(t)
    assert arbiter.last_command.speed_mm_s == 300
    last_setpoint = t - PERIOD
    times, cmds = run(arbiter, t, 3.0)
    fresh = [c for tt, c in zip(times, cmds, strict=False) if tt - last_setpoint <= 0.5]
    stale = [c for tt, c in zip(times, cmds, strict=False) if tt - last_setpoint > 0.5]
    assert all(c.speed_mm_s == 300 for c in fresh)
    assert stale[0].note.startswith("manual input stale")
    # Braking at 1200 mm/s² from 300 mm/s: stopped 0.25 s later, and stays stopped.
    assert all(c.speed_mm_s == 0 for c in stale[5:])
    assert all(c.mode is Mode.MANUAL for c in cmds)  # never AUTO (or anything) by surprise
    assert len([x for x in rec.texts("control") if "stale" in x]) == 1
    # A new setpoint resumes.
    arbiter.manual_setpoint(100, 0, times[-1])
    assert arbiter.command(times[-1] + PERIOD).speed_mm_s > 0


def test_leaving_manual_needs_an_explicit_action(arbiter, rec):
    arbiter.take_manual(0.0)
    run(arbiter, 0.0, 5.0, free_space(0.0))
    assert arbiter.mode is Mode.MANUAL
    arbiter.engage_auto(5.0)
    assert arbiter.mode is Mode.AUTO
    arbiter.stop(5.1)
    assert arbiter.mode is Mode.IDLE
    assert rec.modes() == [("IDLE", "MANUAL"), ("MANUAL", "AUTO"), ("AUTO", "IDLE")]


def test_estop_wins_and_stays_latched(arbiter, rec):
    t = 0.0
    arbiter.take_manual(t)
    for _ in range(10):
        arbiter.manual_setpoint(300, 500, t)
        t += PERIOD
        arbiter.command(t)
    assert arbiter.last_command.speed_mm_s > 0
    arbiter.estop(t, reason="test")
    cmd = arbiter.command(t + PERIOD)
    assert cmd == DriveCommand(0, 0, Mode.ESTOP, "e-stop latched")  # at once, no ramp
    assert not arbiter.manual_setpoint(300, 0, t + 0.1)
    assert not arbiter.take_manual(t + 0.1)
    assert not arbiter.engage_auto(t + 0.1)
    assert not arbiter.stop(t + 0.1)
    _, cmds = run(arbiter, t + 0.1, 5.0, free_space(t))
    assert all(c.is_stop and c.mode is Mode.ESTOP for c in cmds)
    # each refused request is reported (a setpoint is no request)
    assert len(rec.texts("control")) == 3
    assert arbiter.reset_estop(t + 6.0)
    assert arbiter.mode is Mode.IDLE  # released into IDLE, not back into motion
    assert arbiter.command(t + 6.05).is_stop
    assert not arbiter.reset_estop(t + 6.1)
    assert rec.modes()[-2:] == [("MANUAL", "ESTOP"), ("ESTOP", "IDLE")]
    assert "e-stop: test" in rec.texts("mode")[-2]


def test_estop_from_every_mode(rec):
    for start in (Mode.IDLE, Mode.AUTO, Mode.MANUAL):
        arbiter = Arbiter(listener=rec)
        {Mode.IDLE: lambda: None, Mode.AUTO: lambda arbiter=arbiter: arbiter.engage_auto(0.0),
         Mode.MANUAL: lambda arbiter=arbiter: arbiter.take_manual(0.0)}[start]()
        arbiter.estop(0.1)
        assert arbiter.mode is Mode.ESTOP


def test_every_transition_is_recorded_with_a_reason(arbiter):
    arbiter.engage_auto(1.0)
    arbiter.take_manual(2.0)
    arbiter.estop(3.0, "bumper")
    arbiter.reset_estop(4.0)
    reasons = [d["reason"] for d in arbiter.transitions]
    assert [d["to"] for d in arbiter.transitions] == ["AUTO", "MANUAL", "ESTOP", "IDLE"]
    assert all(reasons) and reasons[2] == "e-stop: bumper"
    assert [d["t"] for d in arbiter.transitions] == [1.0, 2.0, 3.0, 4.0]


def test_limits_apply_in_every_mode(arbiter):
    arbiter.set_limits(max_speed_mm_s=100, max_accel_mm_s2=200)
    arbiter.take_manual(0.0)
    arbiter.manual_setpoint(500, 5000, 0.0)
    t = 0.0
    speeds = []
    for _ in range(40):
        t += PERIOD
        arbiter.manual_setpoint(500, 5000, t)
        speeds.append(arbiter.command(t).speed_mm_s)
    assert max(speeds) == 100 and speeds[0] == pytest.approx(200 * PERIOD, abs=1)
    assert abs(arbiter.last_command.turn_mrad_s) <= arbiter.limits.max_turn_mrad_s
    arbiter.engage_auto(t)
    for _ in range(40):
        t += PERIOD
        assert arbiter.command(t, free_space(t)).speed_mm_s <= 100
    with pytest.raises(ValueError):
        Limits(max_speed_mm_s=0)


def test_wire_mode_bytes():
    assert WIRE_MODE[Mode.IDLE] == 0 and WIRE_MODE[Mode.AUTO] == 1 and WIRE_MODE[Mode.MANUAL] == 2


# -- the AUTO policy --------------------------------------------------------------------------

def test_auto_cruises_on_free_floor_and_holds_without_perception(arbiter, rec):
    arbiter.set_auto(stall_window_s=60.0)  # the synthetic robot never moves: no stall check here
    arbiter.engage_auto(0.0)
    _, cmds = run(arbiter, 0.0, 2.0, free_space(1.9))
    assert cmds[-1].speed_mm_s == 250 and cmds[-1].turn_mrad_s == 0
    # Perception 0.6 s old or missing: stop.
    _, cmds = run(arbiter, 2.0, 0.6, free_space(1.9))
    assert cmds[-1].speed_mm_s < 250 and cmds[-1].note == "waiting for perception"
    _, cmds = run(arbiter, 2.6, 1.0, None)
    assert cmds[-1].is_stop and cmds[-1].mode is Mode.AUTO
    assert any("no fresh perception" in x for x in rec.texts("control"))


def wall(x, y0, y1, z=(0.0, 0.5), step=0.025):
    ys = np.arange(y0, y1, step)
    zs = np.arange(z[0], z[1], step)
    yy, zz = np.meshgrid(ys, zs)
    return np.stack((np.full(yy.size, x), yy.ravel(), zz.ravel()), axis=1).astype(np.float32)


def test_blocked_ahead_stops_and_turns_toward_the_freer_side():
    # A wall 0.19 m ahead of the front, extending far to the left: the freer side is the right.
    points = wall(0.36, -0.3, 2.0)
    arbiter = Arbiter()
    arbiter.engage_auto(0.0)
    r = Perception().update(points, (0, 0, 0), now=0.0)
    cmd = arbiter.command(0.05, r)
    assert cmd.speed_mm_s == 0 and cmd.turn_mrad_s < 0
    assert cmd.note == "blocked: turning right"


def test_obstacle_front_left_is_passed_on_the_right():
    points = wall(1.0, -0.05, 0.6)
    arbiter = Arbiter()
    arbiter.engage_auto(0.0)
    t = 0.0
    for _ in range(10):
        t += PERIOD
        cmd = arbiter.command(t, Perception().update(points, (0, 0, 0), now=t))
    assert cmd.speed_mm_s > 0 and cmd.turn_mrad_s < 0


def test_goal_reached_goes_idle(rec):
    arbiter = Arbiter(auto=AutoParams(goal_xy=(1.0, 0.0)), listener=rec)
    arbiter.engage_auto(0.0)
    arbiter.command(0.05, free_space(0.0, pose=(0.9, 0.05, 0.0)))
    assert arbiter.mode is Mode.IDLE
    assert rec.modes()[-1] == ("AUTO", "IDLE") and "goal reached" in rec.texts("mode")[-1]


def closed_loop(world: np.ndarray, goal_x: float, seconds: float, params=PerceptionParams()):
    """Kinematic robot + perfect sensing of `world` (odometry frame points) at 20 Hz.

    Returns the poses and the closest any world point in the robot's height band came to the
    body (negative = inside it).
    """
    perception, arbiter = Perception(params), Arbiter(auto=AutoParams(goal_xy=(goal_x, 0.0)))
    arbiter.engage_auto(0.0)
    x = y = heading = 0.0
    poses, closest = [], math.inf
    relevant = world[(world[:, 2] >= params.floor_z_m) & (world[:, 2] <= params.robot_height_m)]
    for step in range(int(seconds / PERIOD)):
        t = step * PERIOD
        cmd = arbiter.command(
            t,
            perception.update(
                world,
                (x, y, heading),
                t,
                motion=(
                    arbiter.last_command.speed_mm_s / 1000,
                    arbiter.last_command.turn_mrad_s / 1000,
                ),
            ),
        )
        v, w = cmd.speed_mm_s / 1000, cmd.turn_mrad_s / 1000
        heading += w * PERIOD
        x += v * math.cos(heading) * PERIOD
        y += v * math.sin(heading) * PERIOD
        poses.append((x, y, heading))
        local = odom_to_robot(relevant, x, y, heading)
        gap = np.maximum(np.abs(local[:, 0]) - params.robot_length_m / 2,
                         np.abs(local[:, 1]) - params.robot_width_m / 2)
        closest = min(closest, float(gap.min()))
        if arbiter.mode is Mode.IDLE:
            break
    return np.array(poses), closest, arbiter


def test_closed_loop_passes_under_nothing_and_around_the_table():
    rng = np.random.default_rng(5)
    top = (np.array([1.5, -0.45, 0.40]) + rng.random((3000, 3)) * [0.6, 0.9, 0.05]).astype(
        np.float32
    )
    legs = np.vstack([(np.array([lx, ly, 0.0]) + rng.random((200, 3)) * [0.04, 0.04, 0.40])
                      for lx in (1.5, 2.06) for ly in (-0.45, 0.41)]).astype(np.float32)
    walls = np.vstack((wall(4.0, -2.0, 2.0).copy(), ))
    side = np.vstack(
        [w[:, [1, 0, 2]] * [1, 1, 1] for w in (wall(2.0, -0.5, 4.0), wall(-2.0, -0.5, 4.0))]
    )
    world = np.vstack((top, legs, walls, side)).astype(np.float32)
    poses, closest, arbiter = closed_loop(world, goal_x=3.3, seconds=40.0)
    assert arbiter.mode is Mode.IDLE  # reached the goal behind the table
    assert poses[-1][0] > 3.0
    assert closest > 0.02  # never touched anything in its height band, table top included


def test_auto_holds_when_the_sensor_data_behind_perception_is_stale(rec):
    from backend.points import PointBuffer

    buf = PointBuffer(100)
    buf.append(np.array([[-3.0, 0.0, 0.15]] * 3, np.float32), t=0.0)
    arbiter = Arbiter(listener=rec)
    arbiter.engage_auto(0.0)
    perception = Perception(PerceptionParams(max_age_s=100.0))
    for step in range(1, 40):  # perception is fresh (t = now) but its newest point is from t = 0
        t = step * PERIOD
        cmd = arbiter.command(t, perception.update(buf.snapshot(), (0, 0, 0), now=t))
    assert cmd.is_stop and cmd.note == "waiting for perception"
    assert any("sensor data" in x for x in rec.texts("control"))


def test_link_loss_falls_back_to_idle_but_keeps_an_estop(rec):
    for start in ("auto", "manual"):
        arbiter = Arbiter(listener=rec)
        arbiter.engage_auto(0.0) if start == "auto" else arbiter.take_manual(0.0)
        arbiter.link_lost(1.0, "link lost")
        assert arbiter.mode is Mode.IDLE and arbiter.transitions[-1]["reason"] == "link lost"
    arbiter = Arbiter()
    arbiter.estop(0.0)
    arbiter.link_lost(1.0)
    assert arbiter.mode is Mode.ESTOP


def test_a_setpoint_that_is_not_a_number_is_ignored(arbiter, rec):
    assert not arbiter.manual_setpoint(float("nan"), 0, 0.0)
    assert not arbiter.manual_setpoint(100, float("inf"), 0.0)
    assert arbiter.mode is Mode.IDLE and arbiter.command(0.05).is_stop
    assert len([x for x in rec.texts("control") if "not a number" in x]) == 2


def test_too_close_to_turn_it_backs_out_straight():
    # Walls hugging the front and both sides of the body; nothing behind.
    # Sides 0.26 m off the axis: inside the 0.33 m turning disc, outside the 0.225 m corridor.
    sides = np.vstack(
        [
            np.c_[np.arange(-0.2, 0.3, 0.025), np.full(20, y), np.full(20, 0.2)]
            for y in (-0.26, 0.26)
        ]
    )
    points = np.vstack((wall(0.30, -0.4, 0.4), sides)).astype(np.float32)
    arbiter = Arbiter()
    arbiter.engage_auto(0.0)
    t, cmd = 0.0, None
    for _ in range(10):
        t += PERIOD
        cmd = arbiter.command(t, Perception().update(points, (0, 0, 0), now=t))
    assert cmd.speed_mm_s < 0 and cmd.turn_mrad_s == 0 and cmd.note == "blocked: backing out"
    # A wall right behind too: hold still.
    boxed = np.vstack((points, wall(-0.30, -0.4, 0.4)))
    for _ in range(10):
        t += PERIOD
        cmd = arbiter.command(t, Perception().update(boxed, (0, 0, 0), now=t))
    assert cmd.is_stop and cmd.note == "blocked: no path keeps 0.10 m clearance"
