"""Rig calibration (backend/calibration.py): recovers injected errors, meets the accuracy goal,
refuses what the data cannot determine. Rigs and wall distances are drawn from seeds."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from backend.calibration import (
    CalibrationRefused,
    Observations,
    calibrate,
    lidar_points,
    wall_residuals_m,
)
from backend.geometry import Mount
from backend.sim.accuracy import accuracy_map, target_scene
from backend.sim.rig_errors import RigErrors
from backend.sim.sweep import LINEAR
from backend.sim.window_scan import scan_window

# What each estimate must come within (Mount units). |OH| is the weakest: at the window's
# tilts it moves a point by only (1 − cos 2α)·δ|OH| (docs/geometry.md §8).
TOLERANCE = {
    "tilt_bias": math.radians(0.1),
    "servo_scale": 0.006,
    "servo_hysteresis": math.radians(0.05),
    "mirror_offset": 0.008,
    "mirror_yaw": math.radians(0.3),
    "mirror_roll": math.radians(0.15),
}


def random_rig(rng: np.random.Generator) -> RigErrors:
    """A rig nobody designed: each error drawn around the 'typical' size, either sign."""
    return RigErrors(
        tilt_offset_deg=rng.uniform(-2, 2),
        servo_scale=rng.uniform(0.96, 1.04),
        servo_deadband_deg=rng.uniform(0.4, 1.4),
        servo_jitter_deg=0.02,
        mirror_offset_error_m=rng.uniform(-0.003, 0.003),
        mirror_yaw_deg=rng.uniform(-1, 1),
        mirror_roll_deg=rng.uniform(-1, 1),
        mirror_bow_m=rng.uniform(-5e-5, 5e-5),
    )


def truth(errors: RigErrors, nominal: Mount = Mount()) -> dict:
    return {
        "tilt_bias": math.radians(errors.tilt_offset_deg),
        "servo_scale": errors.servo_scale,
        "servo_hysteresis": math.radians(errors.servo_deadband_deg / 2),
        "mirror_offset": nominal.mirror_offset + errors.mirror_offset_error_m,
        "mirror_yaw": math.radians(errors.mirror_yaw_deg),
        "mirror_roll": math.radians(errors.mirror_roll_deg),
    }


def stations(errors, seed, distances, **kw):
    return [
        scan_window(
            target_scene(d, rig_errors=errors)[0],
            seed=seed * 10 + k,
            rig_seed=seed,
            sweeps=2,
            alpha_max_deg=30,
            **kw,
        )
        for k, d in enumerate(distances)
    ]


def _as_dict(errors: RigErrors) -> dict:
    return {f: getattr(errors, f) for f in errors.field_names()}


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_calibration_recovers_injected_parameters(seed):
    rng = np.random.default_rng(seed)
    errors = random_rig(rng)
    near, far = rng.uniform(0.6, 1.2), rng.uniform(2.0, 3.0)
    cal = calibrate(stations(_as_dict(errors), seed, (near, far)))
    expected = truth(errors)
    for name, value in expected.items():
        assert abs(cal.estimates[name] - value) <= TOLERANCE[name], (
            name,
            cal.estimates[name],
            value,
        )
    assert cal.rms_after_mm < cal.rms_before_mm / 2
    for name in cal.std:  # the stated uncertainty is no wider than what the tolerance allows
        assert cal.std[name] < TOLERANCE[name]


@pytest.mark.parametrize("seed", [21, 22])
def test_after_calibration_every_cell_is_at_least_the_papers_best(seed):
    """The goal: with the 'typical' errors, ≥ 99.5 % in every cell of the window after
    calibration, at wall distances drawn from the seed; before it the errors clearly show."""
    rng = np.random.default_rng(seed)
    walls = tuple(sorted(rng.uniform(1.0, 3.2, 2)))
    cal = calibrate(stations("typical", seed, (rng.uniform(0.6, 1.0), rng.uniform(2.2, 3.0))))
    before = accuracy_map(Mount(), wall_distances=walls, seed=seed, sweeps=8)
    after = accuracy_map(cal.mount, wall_distances=walls, seed=seed, sweeps=8)
    assert before.worst < 0.98
    assert after.worst >= 0.995, after.per_distance
    assert after.error_mm(50) < before.error_mm(50) / 4


def test_a_perfect_rig_calibrates_to_nominal():
    cal = calibrate(stations(None, 5, (0.9, 2.4)))
    nominal = truth(RigErrors())
    for name, value in nominal.items():
        assert abs(cal.estimates[name] - value) <= TOLERANCE[name] / 2, name


def test_one_station_cannot_tell_the_mirror_offset_from_the_servo_gain():
    data = stations("typical", 3, (2.0,))
    with pytest.raises(CalibrationRefused, match="mirror_offset.*station"):
        calibrate(data)
    # |OH| held at the drawing's value (and the yaw, weak from 2 m alone): the rest is found
    cal = calibrate(data, fixed=("mirror_offset", "mirror_yaw"))
    assert cal.mount.mirror_offset == Mount().mirror_offset and "mirror_offset" not in cal.estimates
    assert (
        abs(cal.estimates["servo_hysteresis"] - math.radians(0.5)) < TOLERANCE["servo_hysteresis"]
    )


def test_moves_in_one_direction_only_leave_the_dead_band_undetermined():
    data = stations("typical", 4, (0.8, 2.5), order=LINEAR)
    one_way = [replace(o, direction=np.ones_like(o.direction)) for o in data]
    with pytest.raises(CalibrationRefused, match="servo_hysteresis"):
        calibrate(one_way)


@pytest.mark.parametrize(
    "change, message",
    [
        (
            lambda o: o.select(np.arange(len(o)) % 20 == 0),
            r"only \d+ mirrored samples \(need 300\)",
        ),
        (
            lambda o: replace(
                o, planar_beta=o.planar_beta[:5], planar_distance=o.planar_distance[:5]
            ),
            "planar samples",
        ),
        (lambda o: o.select(np.round(np.degrees(o.alpha)) < 3), "fewer than 5 mirror positions"),
    ],
)
def test_data_that_cannot_calibrate_are_refused_with_the_reason(change, message):
    data = stations("typical", 6, (0.8,))
    with pytest.raises(CalibrationRefused, match=message):
        calibrate([change(data[0])])


def test_the_fit_uses_the_same_model_as_the_calibrated_mount():
    rng = np.random.default_rng(0)
    n = 300
    obs = Observations(
        alpha=np.repeat(np.radians([4.0, 17.0]), n // 2),
        direction=np.repeat([1, -1], n // 2).astype(np.int8),
        beta=rng.uniform(-0.35, 0.35, n),
        distance=rng.uniform(0.8, 4, n),
    )
    mount = Mount(
        tilt_bias=0.02,
        servo_scale=1.03,
        servo_hysteresis=0.008,
        mirror_offset=0.053,
        mirror_yaw=0.01,
        mirror_roll=-0.012,
    )
    values = {k: getattr(mount, k) for k in truth(RigErrors())}
    ours = lidar_points(values, obs)
    for alpha, direction in ((math.radians(4.0), 1), (math.radians(17.0), -1)):
        sel = (obs.alpha == alpha) & (obs.direction == direction)
        robot = mount.points_from_samples(
            alpha, obs.beta[sel], obs.distance[sel], direction=direction
        )
        np.testing.assert_allclose(robot, mount.to_robot(ours[sel]), atol=2e-5)
    wall = (1.7, 0.03)
    w = np.array([-math.cos(wall[1]), math.sin(wall[1]), 0.0])
    np.testing.assert_allclose(wall_residuals_m(values, wall, obs), ours @ w - wall[0], atol=1e-12)


def test_accuracy_is_the_papers_definition_on_a_known_bias():
    """Reconstructing with |OH| 10 mm short (and nothing else wrong) puts every mirrored point
    (1 − cos 2α)·10 mm too near: the measured − true distance of the experiment shows exactly
    that (noise off, so only the wire's 1 mm steps remain)."""
    from backend.sim.accuracy import assign, robot_points
    from backend.sim.accuracy import target_scene as targets

    scene, tgts = targets(2.0, rig_errors=None)
    obs = scan_window(
        replace(scene, lidar=replace(scene.lidar, range_noise=0.0, angle_jitter_deg=0.0)),
        seed=1,
        sweeps=1,
    )
    short = replace(Mount(), mirror_offset=0.04)
    rel = {}
    for mount in (Mount(), short):
        points = robot_points(mount, obs)
        index, true_d = assign(points, tgts)
        assert (index == 0).mean() > 0.99
        for alpha_deg in (5, 12, 20):
            sel = (np.rint(np.degrees(obs.alpha)) == alpha_deg) & (index == 0)
            rel[mount.mirror_offset, alpha_deg] = np.mean(
                (points[sel, 0] - true_d[sel]) / true_d[sel]
            )
    for alpha_deg in (5, 12, 20):
        expected = -(1 - math.cos(math.radians(2 * alpha_deg))) * 0.010 / 2.0
        assert rel[0.04, alpha_deg] - rel[0.05, alpha_deg] == pytest.approx(expected, rel=0.02)
        assert abs(rel[0.05, alpha_deg]) < 1e-4  # the nominal rig: only the wire's 1 mm steps
