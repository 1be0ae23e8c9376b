"""Sweep orders, config clamping and the servo model."""
import numpy as np
import pytest

from backend.board import Board
from backend.protocol import ScanConfig
from backend.sim.firmware_model import clamp_config, round_to_degree
from backend.sim.servo import Servo
from backend.sim.sweep import (
    BACK_AND_FORTH,
    INTERLACED,
    LINEAR,
    Sweep,
    bit_reverse,
    position_count,
    sweep_sequence,
)


def indices(n, order):
    return [i for i, _ in sweep_sequence(n, order)]


def test_linear_and_back_and_forth():
    assert indices(4, LINEAR) == [0, 1, 2, 3]
    assert [s for _, s in sweep_sequence(4, LINEAR)] == [True, False, False, False]
    seq = sweep_sequence(4, BACK_AND_FORTH)
    assert [i for i, _ in seq] == [0, 1, 2, 3, 2, 1]
    assert [i for i, s in seq if s] == [0, 3]  # a new sweep starts at each end
    assert indices(1, BACK_AND_FORTH) == [0] and indices(2, BACK_AND_FORTH) == [0, 1]


def test_interlaced_is_bit_reversed():
    assert bit_reverse(1, 3) == 4 and bit_reverse(3, 3) == 6 and bit_reverse(6, 5) == 12
    assert indices(5, INTERLACED) == [0, 4, 2, 1, 3]
    assert indices(8, INTERLACED) == [0, 4, 2, 6, 1, 5, 3, 7]
    assert indices(1, INTERLACED) == [0]
    assert [s for _, s in sweep_sequence(5, INTERLACED)] == [True, False, False, False, False]


@pytest.mark.parametrize("n", [2, 3, 5, 7, 16, 21, 31])
def test_interlaced_visits_every_position_once(n):
    assert sorted(indices(n, INTERLACED)) == list(range(n))


@pytest.mark.parametrize("n", [5, 16, 21, 31])
def test_partial_interlaced_sweep_covers_the_window_coarsely(n):
    seq = indices(n, INTERLACED)
    half = seq[: (n + 1) // 2]
    # After half a sweep no gap between visited positions (or to the ends) exceeds ~n/4 + 1.
    visited = sorted(half)
    gaps = np.diff([0] + visited + [n - 1])
    assert gaps.max() <= n // 4 + 1
    # Whereas a linear half sweep leaves the upper half of the window unseen.
    assert max(indices(n, LINEAR)[: (n + 1) // 2]) < n - n // 3


def test_sweep_walks_cyclically():
    s = Sweep(3, BACK_AND_FORTH)
    seen = [s.index] + [s.advance() for _ in range(7)]
    assert seen == [0, 1, 2, 1, 0, 1, 2, 1]


def test_position_count():
    assert position_count(0, 2000, 100) == 21
    assert position_count(0, 2050, 100) == 21
    assert position_count(500, 500, 100) == 1
    assert position_count(0, 2000, 3000) == 1


def cfg(**kw):
    d = dict(beta_min_cdeg=-2000, beta_max_cdeg=2000, alpha_min_cdeg=0, alpha_max_cdeg=2000,
             alpha_step_cdeg=100, settle_ms=20, order=2, planar_every=1)
    d.update(kw)
    return ScanConfig(**d)


def bits(*names):
    return sum(1 << ScanConfig.FIELD_NAMES.index(n) for n in names)


def test_clamp_defaults_unchanged():
    applied, clamped = clamp_config(ScanConfig.DEFAULT)
    assert applied == ScanConfig.DEFAULT and clamped == 0


@pytest.mark.parametrize("requested, expected, changed", [
    (cfg(beta_min_cdeg=-4000, beta_max_cdeg=3000), cfg(beta_min_cdeg=-2500, beta_max_cdeg=2500),
     ("beta_min_cdeg", "beta_max_cdeg")),
    (cfg(beta_min_cdeg=1000, beta_max_cdeg=-500), cfg(beta_min_cdeg=-500, beta_max_cdeg=1000),
     ("beta_min_cdeg", "beta_max_cdeg")),
    (cfg(alpha_min_cdeg=-300, alpha_max_cdeg=3550), cfg(alpha_min_cdeg=0, alpha_max_cdeg=3000),
     ("alpha_min_cdeg", "alpha_max_cdeg")),
    (cfg(alpha_min_cdeg=149, alpha_max_cdeg=1250), cfg(alpha_min_cdeg=100, alpha_max_cdeg=1300),
     ("alpha_min_cdeg", "alpha_max_cdeg")),
    (cfg(alpha_min_cdeg=1500, alpha_max_cdeg=500), cfg(alpha_min_cdeg=500, alpha_max_cdeg=1500),
     ("alpha_min_cdeg", "alpha_max_cdeg")),
    (cfg(alpha_step_cdeg=30), cfg(alpha_step_cdeg=100), ("alpha_step_cdeg",)),
    (cfg(alpha_step_cdeg=260), cfg(alpha_step_cdeg=300), ("alpha_step_cdeg",)),
    (cfg(settle_ms=5000), cfg(settle_ms=1000), ("settle_ms",)),
    (cfg(order=7), cfg(order=0), ("order",)),
    (cfg(planar_every=255), cfg(planar_every=255), ()),
])
def test_clamping_rules_and_bits(requested, expected, changed):
    applied, clamped = clamp_config(requested)
    assert applied == expected
    assert clamped == bits(*changed)


def test_round_to_degree_is_c_like():
    assert [round_to_degree(v) for v in (0, 49, 50, 149, 150, -49, -50, -150)] == [
        0,
        0,
        100,
        100,
        200,
        0,
        -100,
        -200,
    ]


def test_fixed_mirror_board_pins_alpha():
    applied, clamped = clamp_config(
        cfg(alpha_min_cdeg=0, alpha_max_cdeg=2000), Board.fixed_mirror(1000)
    )
    assert (applied.alpha_min_cdeg, applied.alpha_max_cdeg) == (1000, 1000)
    assert clamped == bits("alpha_min_cdeg", "alpha_max_cdeg")


def test_servo_slews_settles_and_holds_whole_degrees():
    servo = Servo(0.0, slew_deg_s=600.0)
    assert servo.command(10.4, t=1.0) == 10.0
    t = np.array([0.5, 1.0, 1.005, 1.0166, 1.03, 1.2])
    a = servo.angle_at(t)
    assert a[0] == 0 and a[1] == 0
    assert a[2] == pytest.approx(3.0)  # 600°/s × 5 ms
    assert 9.5 < a[4] < 10.6  # arrived, ringing
    assert a[5] == pytest.approx(10.0, abs=1e-3)  # settled
    # Overshoot is in the direction of the move and bounded.
    ring = servo.angle_at(np.linspace(1.017, 1.1, 200))
    assert ring.max() > 10.0 and ring.max() <= 10.0 + 0.6 + 1e-9
    # A new command mid-move starts from where the horn is.
    servo.command(0.0, t=1.008)
    assert servo.angle_at(np.array([1.008]))[0] == pytest.approx(4.8)
    assert servo.angle_at(np.array([1.009]))[0] == pytest.approx(4.2)
