"""Geometry: the fast path against the general ray–plane model, hand-worked cases, the erratum,
precision, mounts and odometry transforms."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from backend.geometry import (
    DEFAULT_MIRROR_OFFSET,
    MirrorModel,
    Mount,
    odom_to_robot,
    planar_points,
    reconstruct,
    reconstruct_as_printed,
    to_odom,
)

OH = DEFAULT_MIRROR_OFFSET
DEG = math.pi / 180
WIDE_MIRROR = MirrorModel(offset=OH, half_width=10.0)  # hits every β with cos β > 0


def corrected_formula_f64(alpha, beta, length, offset=OH):
    """The corrected formula written out literally, P = (|OH|/cos β)·I + (L − |OH|/cos β)·R, in
    float64 — independent of the simplified form the fast path evaluates."""
    a, b, L = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (alpha, beta, length)))
    k = offset / np.cos(b)
    incident = np.stack((-np.cos(b), np.sin(b), np.zeros_like(b)), axis=-1)
    reflected = np.stack(
        (-np.cos(2 * a) * np.cos(b), np.sin(b), np.sin(2 * a) * np.cos(b)), axis=-1
    )
    return k[..., None] * incident + (L - k)[..., None] * reflected


def random_samples(n, seed=0, max_beta_deg=25.0):
    rng = np.random.default_rng(seed)
    return (
        rng.uniform(0.0, 40 * DEG, n),
        rng.uniform(-max_beta_deg * DEG, max_beta_deg * DEG, n),
        rng.uniform(0.15, 12.0, n),
    )


# --- hand-worked cases ----------------------------------------------------------------------

def test_flat_mirror_at_beta_zero_gives_the_planar_point():
    """α = 0: the mirror lies in the scan plane, the ray grazes it, the point is L straight
    ahead."""
    np.testing.assert_allclose(reconstruct(0.0, 0.0, 2.0), [-2.0, 0.0, 0.0], atol=1e-6)
    points, hit = WIDE_MIRROR.trace(0.0, 0.0, 2.0)
    np.testing.assert_allclose(points, [-2.0, 0.0, 0.0], atol=1e-12)


def test_mirror_at_45_degrees_sends_beta_zero_straight_up():
    """α = 45°, β = 0: |OH| to the hinge, then the remaining L − |OH| straight up."""
    expected = [-OH, 0.0, 2.0 - OH]
    np.testing.assert_allclose(reconstruct(45 * DEG, 0.0, 2.0), expected, atol=1e-6)
    np.testing.assert_allclose(WIDE_MIRROR.trace(45 * DEG, 0.0, 2.0)[0], expected, atol=1e-12)


def test_worked_case_with_nonzero_beta():
    """α = 30°, β = 60°, |OH| = 0.05 m, L = 1.1 m, worked on paper:

    cos β = 1/2, so the path to the mirror is |OH|/cos β = 0.1 m and M = 0.1·I =
    (−0.05, 0.05·√3, 0).  R = (−cos 60°·cos 60°, sin 60°, sin 60°·cos 60°) = (−1/4, √3/2, √3/4)
    (|R|² = 1/16 + 3/4 + 3/16 = 1).  The remaining path is 1.1 − 0.1 = 1.0 m, so
    P = M + R = (−0.05 − 0.25, 0.05·√3 + √3/2, √3/4) = (−0.3, 0.55·√3, √3/4).
    """
    s3 = math.sqrt(3.0)
    expected = [-0.3, 0.55 * s3, s3 / 4]
    np.testing.assert_allclose(reconstruct(30 * DEG, 60 * DEG, 1.1), expected, atol=1e-6)
    np.testing.assert_allclose(WIDE_MIRROR.trace(30 * DEG, 60 * DEG, 1.1)[0], expected, atol=1e-12)


def test_planar_points_lie_in_the_scan_plane_along_the_incident_ray():
    beta = np.array([0.0, 90 * DEG, 180 * DEG, -30 * DEG])
    points = planar_points(beta, 2.0)
    np.testing.assert_allclose(
        points, [[-2, 0, 0], [0, 2, 0], [2, 0, 0], [-math.sqrt(3), -1, 0]], atol=1e-6
    )
    assert points.dtype == np.float32


# --- fast path against the general model -------------------------------------------------------

def test_corrected_formula_agrees_with_ray_plane_model_in_float64():
    alpha, beta, length = random_samples(20_000, seed=1)
    traced, hit = MirrorModel().trace(alpha, beta, length)
    assert hit.all()
    np.testing.assert_allclose(corrected_formula_f64(alpha, beta, length), traced, atol=1e-12)


def test_fast_path_agrees_with_ray_plane_model_on_a_dense_grid():
    alpha, beta = np.meshgrid(np.arange(0.0, 45.5, 0.5) * DEG, np.arange(-25.0, 25.25, 0.25) * DEG)
    length = np.linspace(0.15, 12.0, alpha.size).reshape(alpha.shape)
    traced, hit = MirrorModel().trace(alpha, beta, length)
    assert hit.all()
    fast = reconstruct(alpha, beta, length)
    assert fast.shape == alpha.shape + (3,)
    err = np.linalg.norm(fast - traced, axis=-1)
    assert np.all(err <= 1e-6 * length + 1e-7)


@settings(max_examples=300, deadline=None)
@given(
    alpha=st.floats(0.0, 45.0),
    beta=st.floats(-25.0, 25.0),
    length=st.floats(0.15, 12.0),
    offset=st.floats(0.02, 0.2),
)
def test_fast_path_agrees_with_ray_plane_model_property(alpha, beta, length, offset):
    if length < offset / math.cos(beta * DEG):
        length = offset / math.cos(beta * DEG)  # a return from before the mirror never reached it
    model = MirrorModel.from_half_width_angle(offset, 25.0)
    traced, hit = model.trace(alpha * DEG, beta * DEG, length)
    assert hit
    fast = reconstruct(alpha * DEG, beta * DEG, length, offset)
    assert np.linalg.norm(fast - traced) <= 1e-6 * length + 1e-7


def test_float32_error_bound():
    """Float32 throughout costs at most 1 µm per metre of range (measured ≈ 0.25 µm/m) — far
    below the A1's 0.5 mm resolution."""
    alpha, beta, length = random_samples(200_000, seed=2)
    fast = reconstruct(alpha, beta, length)
    assert fast.dtype == np.float32
    err = np.linalg.norm(
        fast.astype(np.float64) - corrected_formula_f64(alpha, beta, length), axis=1
    )
    assert err.max() <= 1e-6 * length.max()
    assert np.all(err <= 1e-6 * length + 1e-7)


def test_reflected_ray_is_a_unit_vector_and_obeys_the_law_of_reflection():
    alpha, beta, length = random_samples(1000, seed=3)
    traced, _ = MirrorModel().trace(alpha, beta, length)
    hit_point = (OH / np.cos(beta))[:, None] * np.stack(
        (-np.cos(beta), np.sin(beta), 0 * beta), axis=1
    )
    outgoing = traced - hit_point
    outgoing /= np.linalg.norm(outgoing, axis=1, keepdims=True)
    incident = hit_point / np.linalg.norm(hit_point, axis=1, keepdims=True)
    n = MirrorModel.normal(alpha)
    # angle of incidence = angle of reflection; n, I and R coplanar
    np.testing.assert_allclose(
        np.einsum("ij,ij->i", incident, n), -np.einsum("ij,ij->i", outgoing, n), atol=1e-9
    )
    np.testing.assert_allclose(
        np.einsum("ij,ij->i", np.cross(incident, outgoing), n), 0.0, atol=1e-9
    )


# --- the mirror's width -------------------------------------------------------------------

def test_width_alone_decides_which_beta_are_reflected():
    model = MirrorModel.from_half_width_angle(OH, 25.0)
    assert model.max_beta == pytest.approx(25 * DEG)
    beta = np.arange(-40.0, 40.5, 0.5) * DEG
    for alpha in (1 * DEG, 10 * DEG, 30 * DEG, 60 * DEG):
        points, hit = model.trace(alpha, beta, 3.0)
        np.testing.assert_array_equal(hit, np.abs(beta) <= 25 * DEG + 1e-12)
        np.testing.assert_array_equal(hit, Mount().reflects(beta))
        # misses are ordinary planar points, hits left the scan plane
        np.testing.assert_allclose(points[~hit], planar_points(beta[~hit], 3.0), atol=1e-6)
        assert np.all(points[hit, 2] > 0)


def test_rays_behind_the_lidar_and_returns_before_the_mirror_miss():
    model = MirrorModel()
    _, hit = model.trace(20 * DEG, np.array([0.0, 0.0, math.pi]), np.array([0.04, 0.06, 3.0]))
    np.testing.assert_array_equal(hit, [False, True, False])


def test_hinge_above_the_scan_plane_with_a_short_mirror():
    """With the hinge 2 cm up and the mirror at 45°, the β = 0 ray hits 2 cm before the hinge
    line's foot (x = −|OH| + 0.02), 2·√2 cm from the hinge; a mirror reaching ±2 cm across
    misses."""
    high = MirrorModel(offset=OH, half_width=1.0, hinge_height=0.02)
    points, hit = high.trace(45 * DEG, 0.0, 1.0)
    assert hit
    np.testing.assert_allclose(points, [-(OH - 0.02), 0.0, 1.0 - (OH - 0.02)], atol=1e-12)
    _, hit = MirrorModel(offset=OH, half_width=1.0, hinge_height=0.02, half_height=0.02).trace(
        45 * DEG, 0.0, 1.0
    )
    assert not hit


# --- the erratum ----------------------------------------------------------------------------

def test_printed_formula_reflects_into_a_non_unit_vector():
    """The printed top-left 1 + 2 sin²α makes |R| > 1; at α = 10° |R| ≈ 1.114."""
    alpha = 10 * DEG
    printed_r = reconstruct_as_printed(alpha, 0.0, 1.0 + OH, OH) - reconstruct_as_printed(
        alpha, 0.0, OH, OH
    )
    assert np.linalg.norm(printed_r) == pytest.approx(1.1141, abs=1e-3)
    correct_r = reconstruct(alpha, 0.0, 1.0 + OH) - reconstruct(alpha, 0.0, OH)
    assert np.linalg.norm(correct_r) == pytest.approx(1.0, abs=1e-6)


def test_printed_formula_is_off_by_centimetres_at_typical_values():
    alpha, beta, length = np.meshgrid(
        np.arange(5, 21, 5) * DEG, np.arange(-20, 21, 5) * DEG, [1.0, 2.0, 4.0]
    )
    correct, _ = MirrorModel().trace(alpha, beta, length)
    printed = reconstruct_as_printed(alpha, beta, length)
    err = np.linalg.norm(printed - correct, axis=-1)
    assert err.min() > 0.01  # every one is off by more than 1 cm
    # α = 10°, β = 10°, L = 2 m: ≈ 23 cm
    one = np.linalg.norm(
        reconstruct_as_printed(10 * DEG, 10 * DEG, 2.0) - reconstruct(10 * DEG, 10 * DEG, 2.0)
    )
    assert one == pytest.approx(0.2345, abs=0.002)


def test_printed_path_to_mirror_alone_is_wrong():
    """Even with the matrix fixed, |OH|·tan β puts the reflection point off the mirror: at β = 0 it
    says the ray reflects at the LIDAR itself."""
    at_beta_zero = reconstruct_as_printed(45 * DEG, 0.0, 1.0)
    # printed: the whole path runs along its R from O; correct: x = −|OH| exactly.
    assert abs(at_beta_zero[0] - (-OH)) > 0.5


# --- shapes, dtypes, out= -----------------------------------------------------------------

def test_broadcasting_shapes():
    assert reconstruct(0.1, 0.2, 1.0).shape == (3,)
    assert reconstruct(0.1, np.zeros(7), np.ones(7)).shape == (7, 3)
    assert reconstruct(np.zeros((4, 1)), np.zeros(5), 1.0).shape == (4, 5, 3)
    assert reconstruct(np.linspace(0, 0.5, 6), 0.1, 2.0).shape == (6, 3)
    grid = reconstruct(np.array([0.1, 0.3])[:, None], np.array([-0.2, 0.0, 0.2])[None, :], 2.0)
    for i, a in enumerate((0.1, 0.3)):
        for j, b in enumerate((-0.2, 0.0, 0.2)):
            np.testing.assert_allclose(grid[i, j], reconstruct(a, b, 2.0), atol=1e-6)
    assert planar_points(np.zeros(3), 1.0).shape == (3, 3)


def test_out_buffer_is_filled_and_returned():
    alpha, beta, length = random_samples(100, seed=4)
    out = np.full((100, 3), np.nan, np.float32)
    result = reconstruct(alpha, beta, length, out=out)
    assert result is out
    np.testing.assert_allclose(out, corrected_formula_f64(alpha, beta, length), atol=2e-5)
    with pytest.raises(ValueError):
        reconstruct(alpha, beta, length, out=np.empty((100, 3), np.float64))


def test_inputs_are_not_modified():
    beta = np.linspace(-0.3, 0.3, 50).astype(np.float32)
    length = np.linspace(1, 2, 50).astype(np.float32)
    b0, l0 = beta.copy(), length.copy()
    Mount(yaw=0.4).points_from_samples(0.2, beta, length)
    reconstruct(0.2, beta, length)
    np.testing.assert_array_equal(beta, b0)
    np.testing.assert_array_equal(length, l0)


# --- mount ----------------------------------------------------------------------------------

def test_upright_mount_reflects_forward_and_up():
    """Yaw 0: the β = 0 ray goes along robot +x; reflected it rises 2α; the LIDAR is 0.15 m up."""
    mount = Mount()
    p = mount.points_from_samples(20 * DEG, 0.0, 1.0 + OH)
    np.testing.assert_allclose(
        p, [OH + math.cos(40 * DEG), 0.0, 0.15 + math.sin(40 * DEG)], atol=1e-6
    )
    np.testing.assert_allclose(mount.planar_from_samples(0.0, 2.0), [2.0, 0.0, 0.15], atol=1e-6)


def test_mount_fused_paths_equal_to_robot_of_lidar_points():
    alpha, beta, length = random_samples(5000, seed=5)
    for mount in (
        Mount(),
        Mount(yaw=0.7, x=0.1, y=-0.05, height=0.3),
        Mount(upside_down=True, yaw=-2.0),
    ):
        np.testing.assert_allclose(
            mount.points_from_samples(alpha, beta, length),
            mount.to_robot(reconstruct(alpha, beta, length)),
            atol=1e-5,
        )
        np.testing.assert_allclose(
            mount.planar_from_samples(beta, length),
            mount.to_robot(planar_points(beta, length)),
            atol=1e-5,
        )


def test_upside_down_flips_z_about_the_lidar_height():
    alpha, beta, length = random_samples(1000, seed=6)
    up = Mount(height=0.2).points_from_samples(alpha, beta, length)
    down = Mount(height=0.2, upside_down=True).points_from_samples(alpha, beta, length)
    np.testing.assert_allclose(down[:, 2] - 0.2, -(up[:, 2] - 0.2), atol=1e-6)
    np.testing.assert_allclose(down[:, 0], up[:, 0], atol=1e-6)
    # a proper rotation (turned over about the look axis), not a mirror image: y flips too
    np.testing.assert_allclose(down[:, 1], -up[:, 1], atol=1e-6)
    assert np.all(down[:, 2] < 0.2)
    assert np.linalg.det(Mount(upside_down=True).rotation) == pytest.approx(1.0)


def test_yaw_rotates_and_offset_and_height_add():
    alpha, beta, length = random_samples(1000, seed=7)
    base = Mount(height=0.0).points_from_samples(alpha, beta, length)
    moved = Mount(yaw=90 * DEG, x=0.3, y=-0.1, height=0.25).points_from_samples(alpha, beta, length)
    np.testing.assert_allclose(moved[:, 0], -base[:, 1] + 0.3, atol=1e-5)
    np.testing.assert_allclose(moved[:, 1], base[:, 0] - 0.1, atol=1e-5)
    np.testing.assert_allclose(moved[:, 2], base[:, 2] + 0.25, atol=1e-5)
    # yaw 90°: the mirror looks left, the β = 0 planar ray goes along robot +y
    np.testing.assert_allclose(
        Mount(yaw=90 * DEG, height=0).planar_from_samples(0.0, 1.0), [0, 1, 0], atol=1e-6
    )


def test_samples_to_robot_splits_mirrored_and_planar():
    beta = np.radians(np.arange(-180.0, 180.0, 1.0))
    mount = Mount()
    points, kind = mount.samples_to_robot(15 * DEG, beta, 2.0)
    on = np.abs(beta) <= 25 * DEG + 1e-12
    np.testing.assert_array_equal(kind, np.where(on, 0, 1))
    np.testing.assert_allclose(
        points[on], mount.points_from_samples(15 * DEG, beta[on], 2.0), atol=1e-6
    )
    np.testing.assert_allclose(points[~on], mount.planar_from_samples(beta[~on], 2.0), atol=1e-6)
    # agrees with the general model mapped to the robot frame
    traced, hit = mount.mirror.trace(15 * DEG, beta, 2.0)
    np.testing.assert_array_equal(hit, on)
    np.testing.assert_allclose(points, mount.to_robot(traced), atol=1e-5)


# --- odometry -------------------------------------------------------------------------------

def test_to_odom_rotates_then_translates_and_inverts():
    p = np.array([[1.0, 0.0, 0.3], [0.0, 2.0, 0.1]], np.float32)
    odom = to_odom(p, 5.0, -1.0, 90 * DEG)
    np.testing.assert_allclose(odom, [[5.0, 0.0, 0.3], [3.0, -1.0, 0.1]], atol=1e-6)
    rng = np.random.default_rng(8)
    pts = rng.uniform(-5, 5, (1000, 3)).astype(np.float32)
    back = odom_to_robot(to_odom(pts, 2.5, 1.5, 2.2), 2.5, 1.5, 2.2)
    np.testing.assert_allclose(back, pts, atol=1e-5)
    assert back.dtype == np.float32


def test_meet_gives_the_contact_path_and_a_unit_reflection_for_ray_casters():
    model = MirrorModel()
    beta = np.array([0.0, 20 * DEG, 30 * DEG, 180 * DEG])
    hit, path, reflected = model.meet(30 * DEG, beta)
    np.testing.assert_array_equal(hit, [True, True, False, False])
    np.testing.assert_allclose(path[:2], OH / np.cos(beta[:2]), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(reflected, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(
        reflected[0], [-math.cos(60 * DEG), 0.0, math.sin(60 * DEG)], atol=1e-12
    )


@pytest.mark.parametrize("kwargs", [
    {"mirror_offset": 0.0}, {"mirror_offset": -0.1}, {"mirror_half_width_deg": 90.0},
    {"mirror_half_width_deg": -1.0}, {"height": math.nan}, {"yaw": math.inf},
])
def test_mount_rejects_impossible_values_with_a_clear_message(kwargs):
    with pytest.raises(ValueError, match="must be"):
        Mount(**kwargs)


def _f32_ulps_apart(a, b, scale):
    """|a − b| in units of float32's spacing at ``scale`` (the coordinates' magnitude)."""
    return np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64)) / np.spacing(
        np.float32(scale)
    )


def _odom_points_float64(mount, alpha, beta, distance, pose):
    """The closed form in float64: LIDAR frame, then the mount, then the pose."""
    beta, distance = np.asarray(beta, np.float64), np.asarray(distance, np.float64)
    m = distance * np.cos(beta) - mount.mirror_offset
    lidar = np.stack([-mount.mirror_offset - m * math.cos(2 * alpha), distance * np.sin(beta),
                      m * math.sin(2 * alpha)], axis=1)
    robot = lidar @ mount.rotation.T + mount.translation
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.stack(
        [
            c * robot[:, 0] - s * robot[:, 1] + pose[0],
            s * robot[:, 0] + c * robot[:, 1] + pose[1],
            robot[:, 2],
        ],
        axis=1,
    )


def test_odom_points_from_samples_equal_the_two_step_path_within_float32_rounding():
    # The session's one-kernel path (pose folded into the mount's map) against
    # to_odom(points_from_samples(...)) and against a float64 reference: both float32 paths
    # stay within a few float32 steps of the exact value, the fused one no worse than the old.
    rng = np.random.default_rng(11)
    mounts = (
        Mount(),
        Mount(yaw=0.7, x=0.1, y=-0.05, height=0.3),
        Mount(upside_down=True, yaw=-2.0),
        Mount(mirror_offset=0.06, height=0.2, yaw=0.1, x=0.05),
    )
    for mount in mounts:
        for _ in range(40):
            alpha = float(rng.uniform(0.0, math.radians(30)))
            beta = rng.uniform(-0.44, 0.44, 30).astype(np.float32)
            distance = rng.uniform(0.08, 12.0, 30).astype(np.float32)
            pose = (
                float(rng.uniform(-50, 50)),
                float(rng.uniform(-50, 50)),
                float(rng.uniform(-7, 7)),
            )
            fused = mount.odom_points_from_samples(alpha, beta, distance, pose)
            two_step = to_odom(mount.points_from_samples(alpha, beta, distance), *pose)
            exact = _odom_points_float64(mount, alpha, beta, distance, pose)
            assert fused.dtype == np.float32 and fused.shape == (30, 3)
            scale = max(float(np.abs(two_step).max()), 1.0)
            assert _f32_ulps_apart(fused, two_step, scale).max() <= 4
            assert _f32_ulps_apart(fused, exact, scale).max() <= 3


def test_odom_points_from_samples_at_the_origin_pose_are_the_robot_points():
    alpha, beta, length = random_samples(3000, seed=9)
    mount = Mount(yaw=0.3, x=0.02, y=0.01, height=0.25)
    for a in (0.0, 0.2, 0.5):
        fused = mount.odom_points_from_samples(
            a, beta.astype(np.float32), length.astype(np.float32), (0.0, 0.0, 0.0)
        )
        robot = mount.points_from_samples(a, beta.astype(np.float32), length.astype(np.float32))
        assert _f32_ulps_apart(fused, robot, max(float(np.abs(robot).max()), 1.0)).max() <= 4
