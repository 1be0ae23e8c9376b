"""The compiled reconstruction kernels (backend/reconstruct_kernel.py) against the NumPy form.

Tolerance: docs/geometry.md's float32 bound, 1 µm per metre of range + 0.1 µm, against the
float64 formula; the two float32 forms may each be off by that, so they agree within twice it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from backend import geometry
from backend import reconstruct_kernel as rk
from backend.geometry import Mount, mount_arrays, odom_points_batch, reconstruct

DEG = math.pi / 180


@pytest.fixture(scope="module")
def compiled():
    kernels = rk.load(timeout=300)
    if kernels is None:
        pytest.skip(f"no compiled kernels here: {rk.unavailable_reason()}")
    return kernels


def numpy_form(monkeypatch_fn):
    """Run ``monkeypatch_fn`` with the compiled kernels hidden from geometry."""
    real = geometry.kernels
    geometry.kernels = lambda: None
    try:
        return monkeypatch_fn()
    finally:
        geometry.kernels = real


def f64_formula(alpha, beta, length, offset):
    a, b, L = (np.asarray(v, np.float64) for v in (alpha, beta, length))
    m = L * np.cos(b) - offset
    return np.stack(
        np.broadcast_arrays(-offset - m * np.cos(2 * a), L * np.sin(b), m * np.sin(2 * a)), axis=-1
    )


def bound(length):
    return 1e-6 * np.asarray(length, np.float64) + 1e-7


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    slices=st.integers(1, 40),
    per_slice=st.integers(1, 64),
    wide=st.booleans(),
    offset=st.floats(0.02, 0.2),
)
def test_sweep_layout_matches_the_float64_formula_and_the_numpy_form(
    compiled, seed, slices, per_slice, wide, offset
):
    rng = np.random.default_rng(seed)
    alpha = np.radians(rng.uniform(0, 45, (slices, 1))).astype(np.float32)
    limit = 170.0 if wide else 25.0  # wide: β beyond 1 rad takes the libm path
    beta = np.radians(rng.uniform(-limit, limit, (slices, per_slice))).astype(np.float32)
    length = rng.uniform(0.05, 12.0, (slices, per_slice)).astype(np.float32)
    fast = reconstruct(alpha, beta, length, offset)
    slow = numpy_form(lambda: reconstruct(alpha, beta, length, offset))
    ref = f64_formula(alpha, beta, length, offset)
    assert fast.dtype == np.float32 and fast.shape == (slices, per_slice, 3)
    assert np.all(np.linalg.norm(fast - ref, axis=-1) <= bound(length))
    assert np.all(np.linalg.norm(fast - slow, axis=-1) <= 2 * bound(length))


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 9000),
    upside_down=st.booleans(),
    yaw=st.floats(-math.pi, math.pi),
    x=st.floats(-0.5, 0.5),
    y=st.floats(-0.5, 0.5),
    height=st.floats(0.0, 1.0),
    offset=st.floats(0.02, 0.2),
    pose=st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-math.pi, math.pi)),
)
def test_random_rigs_robot_and_odometry_frames_match_the_numpy_form(
    compiled, seed, n, upside_down, yaw, x, y, height, offset, pose
):
    rng = np.random.default_rng(seed)
    mount = Mount(mirror_offset=offset, upside_down=upside_down, yaw=yaw, x=x, y=y, height=height)
    alpha = float(np.radians(rng.uniform(0, 30)))
    beta = np.radians(rng.uniform(-25, 25, n)).astype(np.float32)
    length = rng.uniform(0.1, 12.0, n).astype(np.float32)
    robot = mount.points_from_samples(alpha, beta, length)
    odom = mount.odom_points_from_samples(alpha, beta, length, pose)
    robot_np = numpy_form(lambda: mount.points_from_samples(alpha, beta, length))
    odom_np = numpy_form(lambda: mount.odom_points_from_samples(alpha, beta, length, pose))
    assert np.all(np.linalg.norm(robot - robot_np, axis=-1) <= 2 * bound(length))
    # odometry coordinates are up to ~60 m: their float32 rounding (4 µm) adds to the bound
    assert np.all(np.linalg.norm(odom - odom_np, axis=-1) <= 2 * bound(length) + 2e-5)
    np.testing.assert_allclose(odom, geometry.to_odom(robot, *pose), atol=2e-5 + 2e-6 * 12)


def test_scalar_and_per_sample_tilts_and_broadcasts(compiled):
    rng = np.random.default_rng(3)
    beta = np.radians(rng.uniform(-25, 25, 500))
    length = rng.uniform(0.2, 8, 500)
    per_sample = np.radians(rng.uniform(0, 40, 500))
    for alpha in (0.3, per_sample):
        fast = reconstruct(alpha, beta, length)
        assert np.all(
            np.linalg.norm(fast - f64_formula(alpha, beta, length, 0.05), axis=-1) <= bound(length)
        )
    grid = reconstruct(np.array([0.1, 0.3])[:, None], np.array([-0.2, 0.0, 0.2]), 2.0)
    np.testing.assert_allclose(
        grid,
        f64_formula(np.array([0.1, 0.3])[:, None], np.array([-0.2, 0.0, 0.2]), 2.0, 0.05),
        atol=3e-6,
    )


def test_out_buffer_and_nan_beta(compiled):
    beta = np.array([0.1, np.nan, -0.2], np.float32)
    out = np.full((3, 3), 7.0, np.float32)
    result = reconstruct(0.2, beta, np.float32(2.0), out=out)
    assert result is out
    assert np.isnan(out[1]).any() and np.isfinite(out[[0, 2]]).all()
    np.testing.assert_allclose(out[[0, 2]], f64_formula(0.2, beta[[0, 2]], 2.0, 0.05), atol=3e-6)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), robots=st.integers(1, 6), slices=st.integers(0, 30))
def test_batch_of_many_robots_equals_slice_by_slice(compiled, seed, robots, slices):
    rng = np.random.default_rng(seed)
    mounts = [
        Mount(
            mirror_offset=float(rng.uniform(0.03, 0.1)),
            yaw=float(rng.uniform(-3, 3)),
            upside_down=bool(rng.integers(2)),
            x=float(rng.uniform(-0.2, 0.2)),
        )
        for _ in range(robots)
    ]
    rot, trans, offs = mount_arrays(mounts)
    owner = rng.integers(0, robots, slices)
    counts = rng.integers(0, 40, slices)  # empty slices too
    starts = np.concatenate(([0], np.cumsum(counts)))
    beta = np.radians(rng.uniform(-25, 25, starts[-1])).astype(np.float32)
    length = rng.uniform(0.2, 8, starts[-1]).astype(np.float32)
    alpha = np.radians(rng.uniform(0, 20, slices))
    poses = np.column_stack(
        (rng.uniform(-9, 9, slices), rng.uniform(-9, 9, slices), rng.uniform(-3, 3, slices))
    )
    batch = odom_points_batch(
        alpha, starts, beta, length, poses, rot[owner], trans[owner], offs[owner]
    )
    batch_np = numpy_form(
        lambda: odom_points_batch(
            alpha, starts, beta, length, poses, rot[owner], trans[owner], offs[owner]
        )
    )
    assert batch.shape == (starts[-1], 3)
    np.testing.assert_allclose(batch, batch_np, atol=5e-5)
    for s in range(slices):
        lo, hi = starts[s], starts[s + 1]
        one = mounts[owner[s]].odom_points_from_samples(
            alpha[s], beta[lo:hi], length[lo:hi], tuple(poses[s])
        )
        np.testing.assert_allclose(batch[lo:hi], one, atol=5e-5)


def test_batch_rejects_inconsistent_arrays_with_one_line(compiled):
    rot, trans, offs = mount_arrays([Mount()])
    beta = np.zeros(4, np.float32)
    with pytest.raises(ValueError, match="starts"):
        odom_points_batch([0.1], [0, 5], beta, beta, [[0, 0, 0]], rot, trans, offs)
    with pytest.raises(ValueError, match="2 slices"):
        odom_points_batch([0.1, 0.2], [0, 4], beta, beta, [[0, 0, 0]], rot, trans, offs)
    with pytest.raises(ValueError, match="nominal"):
        mount_arrays([Mount(mirror_yaw=0.01)])
