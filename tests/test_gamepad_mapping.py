"""The gamepad's stick → setpoint mapping (pure arithmetic: no pygame, no window)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from app.gamepad import stick_to_setpoint

DZ = 0.15
LIMIT = 200  # mm/s
TURN = 480  # mrad/s


def sp(x, y, deadzone=DZ, limit=LIMIT, turn=TURN):
    return stick_to_setpoint(x, y, deadzone, limit, turn)


@pytest.mark.parametrize(
    "x, y", [(0, 0), (0.1, 0), (0, -0.14), (0.1, 0.1), (-0.106, 0.106), (0.15, 0)]
)
def test_inside_the_dead_zone_is_idle(x, y):
    assert sp(x, y) is None  # a resting, drifting stick never takes over


def test_the_dead_zone_is_radial_not_per_axis():
    assert sp(0.12, 0.12) is not None  # each axis inside 0.15, the deflection (0.17) is not


def test_signs_forward_is_plus_speed_left_is_plus_turn():
    assert sp(0, -1) == (LIMIT, 0)  # SDL: y grows towards the player, so forward is y < 0
    assert sp(0, 1) == (-LIMIT, 0)
    assert sp(-1, 0) == (0, TURN)  # left: counter-clockwise, +turn
    assert sp(1, 0) == (0, -TURN)
    speed, turn = sp(-0.6, -0.6)  # forward-left
    assert speed > 0 and turn > 0


def test_linear_from_the_dead_zone_edge():
    just_out = sp(0, -(DZ + 0.01))
    assert just_out is not None and 0 < just_out[0] <= 0.02 * LIMIT  # no jump at the edge
    half = sp(0, -(DZ + (1 - DZ) / 2))
    assert half == (LIMIT // 2, 0)
    speeds = [sp(0, -d)[0] for d in (0.3, 0.5, 0.7, 0.9, 1.0)]
    assert speeds == sorted(speeds) and len(set(speeds)) == len(speeds)  # grows with deflection


def test_corners_and_out_of_range_input_are_clamped():
    speed, turn = sp(-1, -1)  # a square gate's corner: deflection √2
    assert 0 < speed <= LIMIT and 0 < turn <= TURN
    # direction kept, not per-axis clipped
    assert math.isclose(speed / LIMIT, turn / TURN, rel_tol=0.01)
    assert sp(0, -5) == (LIMIT, 0)
    assert sp(7, 0) == (0, -TURN)


@pytest.mark.parametrize("limit", [50, 120, 500])
def test_speed_limit_is_respected(limit):
    assert sp(0, -1, limit=limit) == (limit, 0)
    assert sp(0, 1, limit=limit) == (-limit, 0)


@pytest.mark.parametrize("x, y", [(math.nan, 0), (0, math.inf), (-math.inf, math.nan)])
def test_non_finite_input_is_idle(x, y):
    assert sp(x, y) is None


def test_degenerate_dead_zones_do_not_fail():
    assert sp(0, 0, deadzone=0) is None
    assert sp(0, -1, deadzone=-0.5) == (LIMIT, 0)  # treated as no dead zone
    assert sp(1, 1, deadzone=1.0) is not None  # capped below the full range: no division by zero


finite = st.floats(min_value=-3, max_value=3, allow_nan=False)


@given(finite, finite, st.floats(0, 0.5), st.integers(50, 500), st.integers(300, 1200))
def test_always_within_limits_and_signs_follow_the_stick(x, y, deadzone, limit, turn):
    result = stick_to_setpoint(x, y, deadzone, limit, turn)
    if math.hypot(min(1, max(-1, x)), min(1, max(-1, y))) <= deadzone:
        assert result is None
        return
    assert result is not None
    speed, rate = result
    assert isinstance(speed, int) and isinstance(rate, int)
    assert -limit <= speed <= limit and -turn <= rate <= turn
    # forward (y < 0) never backs up; left never turns right
    assert speed * y <= 0 and rate * x <= 0
