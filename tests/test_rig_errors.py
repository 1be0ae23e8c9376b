"""The rig error model (backend/sim/rig_errors.py) and the calibrated Mount that undoes it."""
from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from backend.geometry import Mount, MoveDirection
from backend.links import LinkError, open_link
from backend.profile import RobotProfile
from backend.sim.lidar import mirror_rays
from backend.sim.rig_errors import PRESETS, PerturbedRig, RigErrors
from backend.sim.scene import SceneError, mount_from_fields, scene_from_dict
from backend.sim.servo import Servo


def _scene(**extra):
    return scene_from_dict(
        {
            "name": "t",
            "walls": [{"name": "w", "center": [2, 0], "size": [0.1, 6], "z": [0, 3]}],
            **extra,
        }
    )


def test_scene_turns_a_preset_on_or_builds_errors_field_by_field():
    assert _scene().rig_errors is None
    assert _scene(rig_errors="typical").rig_errors == PRESETS["typical"]
    custom = _scene(rig_errors={"preset": "typical", "mirror_yaw_deg": -2.0}).rig_errors
    assert (
        custom.mirror_yaw_deg == -2.0
        and custom.tilt_offset_deg == PRESETS["typical"].tilt_offset_deg
    )
    assert _scene(rig_errors={"servo_scale": 1.1}).rig_errors == RigErrors(servo_scale=1.1)


@pytest.mark.parametrize("value, message", [
    ("wobbly", "scene: rig_errors: unknown preset 'wobbly'"),
    ({"tilt": 1}, "scene: rig_errors.tilt: unknown field"),
    ({"servo_scale": 2.0}, "scene: rig_errors.servo_scale: 2.0 out of range"),
    ({"mirror_bow_m": "x"}, "scene: rig_errors.mirror_bow_m: expected a number"),
    (3, "scene: rig_errors: expected a preset name or an object"),
])
def test_bad_rig_errors_are_one_line_naming_the_field(value, message):
    with pytest.raises(SceneError) as err:
        _scene(rig_errors=value)
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_no_errors_is_the_nominal_mirror():
    rng = np.random.default_rng(3)
    alpha, beta = rng.uniform(0, 0.5, 500), rng.uniform(-0.45, 0.45, 500)
    mirror = Mount().mirror
    ours = PerturbedRig(RigErrors(), rng).mirror_rays(mirror, alpha, beta)
    nominal = mirror_rays(mirror, alpha, beta)
    np.testing.assert_array_equal(ours[0], nominal[0])
    np.testing.assert_allclose(ours[1], nominal[1], rtol=1e-12)
    np.testing.assert_allclose(ours[2], nominal[2], atol=1e-12)


def test_servo_model_adds_offset_gain_and_dead_band():
    rig = PerturbedRig(
        RigErrors(tilt_offset_deg=1.0, servo_scale=1.05, servo_deadband_deg=0.8),
        np.random.default_rng(0),
    )
    assert rig.true_alpha_deg(10.0, 10.0, +1) == pytest.approx(1.0 + 10.5 - 0.4)
    assert rig.true_alpha_deg(10.0, 10.0, -1) == pytest.approx(1.0 + 10.5 + 0.4)
    jittered = PerturbedRig(RigErrors(servo_jitter_deg=0.1), np.random.default_rng(0))
    errors = np.array([jittered.true_alpha_deg(a, a, 1) - a for a in range(31)])
    assert 0.03 < errors.std() < 0.3 and jittered.true_alpha_deg(
        7.0, 7.0, 1
    ) == jittered.true_alpha_deg(7.0, 7.0, 1)


def test_servo_reports_the_direction_of_its_last_move():
    servo = Servo(0.0)
    servo.command(10, 1.0)
    servo.command(4, 2.0)
    assert list(servo.direction_at([0.5, 1.5, 2.5])) == [0.0, 1.0, -1.0]
    assert list(servo.target_at([0.5, 1.5, 2.5])) == [0.0, 10.0, 4.0]
    moves = MoveDirection()
    assert [moves.update(a) for a in (0, 1600, 1600, 800, 1200)] == [0, 1, 1, -1, 1]


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_calibrated_mount_undoes_the_errors_it_models(seed):
    """Rays through a perturbed rig (no bow, no jitter: what the Mount models), then
    reconstruction: the calibrated Mount puts every point where the ray went; the nominal one
    does not."""
    rng = np.random.default_rng(seed)
    errors = RigErrors(
        tilt_offset_deg=rng.uniform(-2, 2),
        servo_scale=rng.uniform(0.95, 1.05),
        servo_deadband_deg=rng.uniform(0, 1.5),
        mirror_offset_error_m=rng.uniform(-0.003, 0.003),
        mirror_yaw_deg=rng.uniform(-2, 2),
        mirror_roll_deg=rng.uniform(-2, 2),
    )
    rig = PerturbedRig(errors, rng)
    nominal = Mount()
    calibrated = replace(
        nominal,
        tilt_bias=math.radians(errors.tilt_offset_deg),
        servo_scale=errors.servo_scale,
        servo_hysteresis=math.radians(errors.servo_deadband_deg / 2),
        mirror_offset=nominal.mirror_offset + errors.mirror_offset_error_m,
        mirror_yaw=math.radians(errors.mirror_yaw_deg),
        mirror_roll=math.radians(errors.mirror_roll_deg),
    )
    for direction in (-1, 1):
        alpha_deg = float(rng.integers(3, 30))
        beta = rng.uniform(-0.35, 0.35, 200)
        length = rng.uniform(0.5, 6.0, 200)
        true_alpha = math.radians(float(rig.true_alpha_deg(alpha_deg, alpha_deg, direction)))
        hit, path, reflected = rig.mirror_rays(nominal.mirror, np.full(200, true_alpha), beta)
        # a yawed or rolled finite mirror can miss the rays at the window's very edge (a real
        # rig then sees no mirrored sample there): keep the rays that hit (enough of them to test)
        assert hit.sum() >= 40
        beta, length, path, reflected = beta[hit], length[hit], path[hit], reflected[hit]
        incident = np.stack((-np.cos(beta), np.sin(beta), np.zeros(len(beta))), axis=-1)
        truth = nominal.to_robot(path[:, None] * incident + (length - path)[:, None] * reflected)
        ours = calibrated.points_from_samples(
            math.radians(alpha_deg), beta, length, direction=direction
        )
        pose = (0.3, -0.2, 0.4)
        odom = calibrated.odom_points_from_samples(math.radians(alpha_deg), beta.astype(np.float32),
                                                   length.astype(np.float32), pose, direction)
        np.testing.assert_allclose(ours, truth, atol=2e-5)
        from backend.geometry import to_odom
        np.testing.assert_allclose(odom, to_odom(truth, *pose), atol=5e-5)
        off = np.linalg.norm(
            nominal.points_from_samples(math.radians(alpha_deg), beta, length) - truth, axis=1
        )
        assert off.max() > 0.002


def test_the_default_mount_keeps_its_fast_closed_form():
    m = Mount()
    assert m.mirror_is_nominal and m.servo_is_nominal and m.true_alpha(0.2, direction=1) == 0.2
    beta = np.linspace(-0.3, 0.3, 50, dtype=np.float32)
    length = np.linspace(1, 3, 50, dtype=np.float32)
    np.testing.assert_array_equal(m.points_from_samples(0.2, beta, length, direction=-1),
                                  m.points_from_samples(0.2, beta, length))
    general = replace(m, mirror_yaw=1e-12)  # the general path, with (almost) nothing turned
    np.testing.assert_allclose(
        general.points_from_samples(0.2, beta, length),
        m.points_from_samples(0.2, beta, length),
        atol=2e-6,
    )


def test_the_profile_and_a_capture_header_carry_the_calibrated_rig():
    mount = Mount(tilt_bias=math.radians(1.1), servo_scale=1.02, servo_hysteresis=math.radians(0.4),
                  mirror_yaw=math.radians(0.5), mirror_roll=math.radians(-0.3), mirror_offset=0.052)
    profile = RobotProfile(mount=mount)
    again = RobotProfile.from_dict(profile.as_dict())
    for f in (
        "tilt_bias",
        "servo_scale",
        "servo_hysteresis",
        "mirror_yaw",
        "mirror_roll",
        "mirror_offset",
    ):
        assert getattr(again.mount, f) == pytest.approx(getattr(mount, f), rel=1e-12)
    header = {f.name: getattr(mount, f.name) for f in fields(mount) if f.init}
    assert mount_from_fields(header, "cap") == mount
    with pytest.raises(Exception, match="servo_scale"):
        RobotProfile.from_dict({"rig": {"servo_scale": 3}})


def test_a_sim_link_turns_the_preset_on_from_its_uri():
    link = open_link("sim://demo?rig_errors=typical")
    try:
        assert link.robot.rig.errors == PRESETS["typical"]
    finally:
        link.close()
    with pytest.raises(LinkError, match="bad rig_errors 'bogus'"):
        open_link("sim://demo?rig_errors=bogus")


def test_low_quality_returns_become_no_returns():
    from backend.rplidar import QUALITY_MIN
    from backend.sim.lidar import A1Samples

    q = np.array([0, 5, QUALITY_MIN - 1, QUALITY_MIN, 47], np.uint8)
    s = A1Samples(
        np.arange(5.0),
        np.zeros(5, bool),
        q,
        np.arange(5, dtype=np.uint16),
        np.array([0, 400, 800, 1200, 1600], np.uint16),
    )
    kept = s.without_low_quality(QUALITY_MIN)
    assert list(kept.distance_q2) == [0, 0, 0, 1200, 1600] and list(kept.quality) == [
        0,
        0,
        0,
        QUALITY_MIN,
        47,
    ]
    assert s.without_low_quality(0) is s


def test_the_rplidar_link_takes_a_quality_threshold():
    link = open_link("rplidar:///dev/null?alpha=10&min_quality=30")
    assert link.min_quality == 30
    assert open_link("rplidar:///dev/null").min_quality == 16
    with pytest.raises(LinkError, match="bad min_quality '99'"):
        open_link("rplidar:///dev/null?min_quality=99")


def test_calibration_leaves_out_low_quality_samples():
    from backend.calibration import calibrate
    from backend.sim.accuracy import calibration_data

    data = calibration_data("typical", seed=4)
    weak = [
        replace(o, quality=np.where(np.arange(len(o)) % 10 == 0, 3, o.quality).astype(np.uint8))
        for o in data
    ]
    cal = calibrate(weak)
    assert cal.samples_dropped_quality == sum(
        int(np.sum(np.arange(len(o)) % 10 == 0)) for o in data
    )
