"""The RPLIDAR A1 model: rates, noise statistics, dropouts, and the mirror path."""
import math

import numpy as np
import pytest

from backend.geometry import Mount
from backend.sim.lidar import A1Model
from backend.sim.scene import Box, LidarSpec, Scene


def square_room(half: float, height: float = 3.0) -> Scene:
    t = 0.1
    return Scene(name="room", walls=[
        Box("e", (half + t / 2, 0.0), (t, 2 * half + 2 * t), (0.0, height)),
        Box("w", (-half - t / 2, 0.0), (t, 2 * half + 2 * t), (0.0, height)),
        Box("n", (0.0, half + t / 2), (2 * half + 2 * t, t), (0.0, height)),
        Box("s", (0.0, -half - t / 2), (2 * half + 2 * t, t), (0.0, height)),
    ])


def run(
    spec: LidarSpec,
    scene: Scene,
    seconds: float,
    mount=Mount(x=0.0),
    alpha_deg=0.0,
    seed=0,
    dt=0.05,
):
    model = A1Model(spec, np.random.default_rng(seed))
    parts = []
    steps = int(round(seconds / dt))
    from backend.sim.lidar import A1Samples
    for k in range(1, steps + 1):
        parts.append(
            model.advance(
                k * dt, scene, mount, (0.0, 0.0, 0.0), lambda t: np.full(np.shape(t), alpha_deg)
            )
        )
    return model, A1Samples.concatenate(parts)


def planar_truth(s, half: float) -> np.ndarray:
    """Distance to a square room's wall from its centre along each sample's A1 angle.

    Upright rig, yaw 0: A1 angle θ (clockwise from the mirror, which looks along +x) points
    along world (cos θ, −sin θ)."""
    theta = np.radians(s.angle_q6 / 64.0)
    return half / np.maximum(np.abs(np.cos(theta)), np.abs(np.sin(theta)))


def test_sample_and_rotation_rates():
    model, s = run(LidarSpec(), square_room(2.0), 10.0)
    assert len(s) == pytest.approx(20000, abs=2)  # 2000 samples/s
    rotations = int(s.start_flag.sum())
    assert 73 <= rotations <= 77  # 7.5 Hz
    per_rotation = np.diff(np.flatnonzero(s.start_flag))
    assert 255 <= per_rotation.mean() <= 280  # ≈ 267 per rotation
    assert per_rotation.std() > 0  # the period jitters
    # Angles rise within a rotation and wrap at the start flag.
    angle = s.angle_q6.astype(int)
    inside = ~s.start_flag[1:]
    assert (np.diff(angle)[inside] > -64).all()
    assert angle.max() < 360 * 64


@pytest.mark.parametrize("hz", [5.5, 10.0])
def test_rotation_rate_is_configurable(hz):
    _, s = run(LidarSpec(rotation_hz=hz, rotation_jitter=0.0), square_room(2.0), 4.0)
    assert int(s.start_flag.sum()) == pytest.approx(4.0 * hz, abs=1.01)


def test_noise_under_1_5_m_is_sub_millimetre():
    spec = LidarSpec(angle_jitter_deg=0.0, dropout_rate=0.0)
    _, s = run(spec, square_room(1.0), 3.0)
    ok = s.distance_q2 > 0
    beta = np.remainder(s.angle_q6 / 64.0 + 180, 360) - 180
    planar = ok & (np.abs(beta) > 26)
    err = s.distance_q2[planar] / 4000.0 - planar_truth(s[planar], 1.0)
    assert planar.sum() > 4000
    assert abs(err.mean()) < 1e-4
    assert 0.3e-3 < err.std() < 0.7e-3  # σ = 0.5 mm (+ 0.25 mm quantisation)


def test_noise_beyond_1_5_m_is_about_one_percent():
    spec = LidarSpec(angle_jitter_deg=0.0, dropout_rate=0.0)
    _, s = run(spec, square_room(4.0), 3.0)
    ok = s.distance_q2 > 0
    beta = np.remainder(s.angle_q6 / 64.0 + 180, 360) - 180
    planar = ok & (np.abs(beta) > 26)
    truth = planar_truth(s[planar], 4.0)
    rel = (s.distance_q2[planar] / 4000.0 - truth) / truth
    assert 0.004 < rel.std() < 0.006  # σ = 0.5 % of range
    assert np.mean(np.abs(rel) < 0.01) > 0.9  # "< 1 % of range"


def test_dropouts_random_and_out_of_range():
    _, s = run(LidarSpec(dropout_rate=0.015), square_room(2.0), 5.0)
    theta = np.radians(s.angle_q6 / 64.0)
    head_on = np.maximum(np.abs(np.cos(theta)), np.abs(np.sin(theta))) > 0.9  # no grazing
    zero = s.distance_q2 == 0
    assert 0.008 < zero[head_on].mean() < 0.025
    assert (s.quality[zero] == 0).all() and (s.quality[~zero] > 0).all()
    # Beyond 12 m: nothing comes back; under 0.15 m neither.
    _, far = run(LidarSpec(), square_room(13.0), 1.0)
    assert (far.distance_q2 == 0).all()
    _, near = run(LidarSpec(), square_room(0.1), 1.0)
    assert (near.distance_q2 == 0).all()


def test_grazing_incidence_drops_more():
    # A long corridor along x: rays nearly parallel to its walls meet them at grazing angles.
    scene = Scene(
        name="c",
        walls=[Box("n", (0, 0.6), (40, 0.1), (0, 3)), Box("s", (0, -0.6), (40, 0.1), (0, 3))],
    )
    _, s = run(LidarSpec(dropout_rate=0.0), scene, 5.0)
    theta = np.radians(s.angle_q6 / 64.0)
    incidence = np.degrees(np.arccos(np.abs(np.sin(theta))))  # from the walls' normal (±y)
    d = s.distance_q2 / 4000.0
    reachable = np.abs(0.55 / np.maximum(np.abs(np.sin(theta)), 1e-9)) < 11.0
    steep = reachable & (incidence < 60)
    grazing = reachable & (incidence > 82)
    assert (d[steep] == 0).mean() == 0.0
    assert (d[grazing] == 0).mean() > 0.5


def test_mirrored_samples_reconstruct_the_wall_with_the_shared_geometry():
    """The sim's mirror physics and backend.geometry's reconstruction agree."""
    spec = LidarSpec(angle_jitter_deg=0.0, dropout_rate=0.0, range_noise=0.0)
    mount = Mount(x=0.0, height=0.15, mirror_offset=0.05)
    scene = Scene(
        name="wall", floor=False, walls=[Box("wall", (2.05, 0.0), (0.1, 8.0), (0.0, 5.0))]
    )
    alpha = 10.0
    _, s = run(spec, scene, 1.0, mount=mount, alpha_deg=alpha)
    beta = np.radians(np.remainder(s.angle_q6 / 64.0 + 180, 360) - 180)
    on = mount.reflects(beta) & (s.distance_q2 > 0)
    assert on.sum() > 50
    p = mount.points_from_samples(math.radians(alpha), beta[on], s.distance_q2[on] / 4000.0)
    assert np.allclose(p[:, 0], 2.0, atol=1e-3)  # on the wall's face
    # The fan rises 2α: at β = 0 the point is (2 − |OH| … ) high by tan 20° over the run.
    centre = np.argmin(np.abs(beta[on]))
    run_ = 2.0 - 0.05
    assert p[centre, 2] == pytest.approx(0.15 + run_ * math.tan(math.radians(2 * alpha)), abs=5e-3)
    # Planar samples stay in the scan plane.
    planar = ~mount.reflects(beta) & (s.distance_q2 > 0)
    q = mount.planar_from_samples(beta[planar], s.distance_q2[planar] / 4000.0)
    assert np.allclose(q[:, 2], 0.15) and np.allclose(q[q[:, 0] > 0, 0], 2.0, atol=1e-3)


def test_upside_down_rig_looks_down():
    spec = LidarSpec(angle_jitter_deg=0.0, dropout_rate=0.0, range_noise=0.0)
    mount = Mount(x=0.0, height=0.4, upside_down=True)
    scene = Scene(name="floor only", floor=True)
    _, s = run(spec, scene, 0.5, mount=mount, alpha_deg=15.0)
    beta = np.radians(np.remainder(s.angle_q6 / 64.0 + 180, 360) - 180)
    on = mount.reflects(beta) & (s.distance_q2 > 0)
    assert on.sum() > 20 and not (s.distance_q2[~mount.reflects(beta)] > 0).any()
    p = mount.points_from_samples(math.radians(15.0), beta[on], s.distance_q2[on] / 4000.0)
    assert np.allclose(p[:, 2], 0.0, atol=1e-3)  # the floor, seen through the mirror
    assert (p[:, 0] > 0).all()  # ahead of the robot


def test_same_seed_same_samples():
    _, a = run(LidarSpec(), square_room(2.0), 1.0, seed=5)
    _, b = run(LidarSpec(), square_room(2.0), 1.0, seed=5)
    _, c = run(LidarSpec(), square_room(2.0), 1.0, seed=6)
    assert np.array_equal(a.distance_q2, b.distance_q2) and np.array_equal(a.angle_q6, b.angle_q6)
    assert not np.array_equal(a.distance_q2, c.distance_q2)
