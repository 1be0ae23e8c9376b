"""Reconstruction throughput: `backend.geometry.reconstruct` vs the paper's formula per point.

Baselines, both pure Python with one loop iteration per sample (`math` only):

* **paper** — the paper's method as it writes it, errata corrected: the mirror normal n(α),
  the full 3 × 3 reflection matrix (I₃ − 2nnᵀ) times the incident ray I(β), then
  P = (|OH|/cos β)·I + (L − |OH|/cos β)·R (Eq. 2/4 and 5), in plain scalars.  *The* baseline.
* **closed form** — the same with R simplified by hand, R = (−cos 2α·cos β, sin β,
  sin 2α·cos β): the fastest per-point Python there is, the strictest comparison.

The input is a synthetic sweep laid out as the robot sends it: slices of 30 samples (the
default 40° window at 7.5 Hz), one α per slice over 0…20°, β over ±20°, L over 0.3…6 m;
`reconstruct` gets α of shape (S, 1) and β, L of shape (S, 30), float32, with `out=`.  One
core (NumPy's element-wise kernels are single-threaded); fast and slow are timed interleaved
and the speed-up is taken per repeat.

Also reported: α per *sample* (shape (N,)) and the session's real call pattern.

Against NumPy itself (issue 18): at 30 k, 1 M and 10 M points the kernel is timed interleaved
with **numpy_out_columns**, the same formula as plain NumPy writing the output columns with
`out=` — the best a careful NumPy programmer writes without a compiler — and against the
machine's memory bandwidth (a large `np.copyto`, bytes read + written per second); the kernel
moves 20 bytes a point (β and L in, x y z out).  Goal: ≥ 2× that NumPy, or ≥ 50 % of the
bandwidth where that is less.  The session's pattern: one 30-sample slice per call
(`Mount.odom_points_from_samples`, compiled vs the NumPy form), and slices of 100 robots
batched into one `geometry.odom_points_batch` call (µs per slice).
"""
from __future__ import annotations

import math
import time
from functools import partial

import numpy as np

from .measure import Context, NotAvailable, paired, repeat

SLICE_SAMPLES = 30


def sweep_samples(n_slices: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """α (S, 1), β (S, 30) in radians and L (S, 30) in metres, float32: a default sweep."""
    rng = np.random.default_rng(seed)
    alpha = np.radians(rng.integers(0, 21, (n_slices, 1))).astype(np.float32)
    beta = np.radians(rng.uniform(-20.0, 20.0, (n_slices, SLICE_SAMPLES))).astype(np.float32)
    distance = rng.uniform(0.3, 6.0, (n_slices, SLICE_SAMPLES)).astype(np.float32)
    return alpha, beta, distance


def paper_per_point(alpha, beta, distance, offset):
    """The baseline: the paper's method per sample, as it writes it (Eq. 2/4 and 5).

    The normal n(α), the full reflection matrix I₃ − 2nnᵀ, the full matrix-vector product
    R = (I₃ − 2nnᵀ)·I(β), then P = (|OH|/cos β)·I + (L − |OH|/cos β)·R — with the errata
    corrected, and with plain scalars (no lists, no comprehensions) so the loop is as fast as
    a literal transcription gets.
    """
    out = []
    for a, b, length in zip(alpha, beta, distance, strict=False):
        nx, ny, nz = -math.sin(a), 0.0, -math.cos(a)
        m00, m01, m02 = 1.0 - 2.0 * nx * nx, -2.0 * nx * ny, -2.0 * nx * nz
        m10, m11, m12 = -2.0 * ny * nx, 1.0 - 2.0 * ny * ny, -2.0 * ny * nz
        m20, m21, m22 = -2.0 * nz * nx, -2.0 * nz * ny, 1.0 - 2.0 * nz * nz
        ix, iy, iz = -math.cos(b), math.sin(b), 0.0
        rx = m00 * ix + m01 * iy + m02 * iz
        ry = m10 * ix + m11 * iy + m12 * iz
        rz = m20 * ix + m21 * iy + m22 * iz
        to_mirror = offset / math.cos(b)
        rest = length - to_mirror
        out.append(
            (to_mirror * ix + rest * rx, to_mirror * iy + rest * ry, to_mirror * iz + rest * rz)
        )
    return out


def closed_form_per_point(alpha, beta, distance, offset):
    """The stricter baseline: the corrected formula with R written out, per sample."""
    out = []
    for a, b, length in zip(alpha, beta, distance, strict=False):
        cos_b, sin_b = math.cos(b), math.sin(b)
        to_mirror = offset / cos_b
        ix, iy = -cos_b, sin_b                                   # incident ray I(β)
        rx, ry, rz = -math.cos(2 * a) * cos_b, sin_b, math.sin(2 * a) * cos_b  # reflected R
        rest = length - to_mirror
        out.append((to_mirror * ix + rest * rx, to_mirror * iy + rest * ry, rest * rz))
    return out


def numpy_out_columns(alpha, beta, distance, offset, out):
    """The baseline of issue 18: the closed form in plain NumPy, float32, output columns
    written with ``out=`` (no (N, 3) temporaries), α of shape (S, 1) against β, L (S, 30)."""
    two_alpha = 2.0 * alpha.astype(np.float64)
    cos_2a, sin_2a = np.cos(two_alpha).astype(np.float32), np.sin(two_alpha).astype(np.float32)
    off = np.float32(offset)
    m = np.cos(beta)
    m *= distance
    m -= off                                             # m = L·cos β − |OH|
    np.multiply(m, -cos_2a, out=out[..., 0])
    out[..., 0] -= off                                   # x = −|OH| − m·cos 2α
    np.sin(beta, out=out[..., 1])
    out[..., 1] *= distance                              # y = L·sin β
    np.multiply(m, sin_2a, out=out[..., 2])              # z = m·sin 2α
    return out


def memory_bandwidth(ctx: Context, n_bytes: int = 160_000_000) -> list[float]:
    """Bytes read + written per second by np.copyto of a large float32 array, per repeat."""
    src = np.ones(n_bytes // 8, np.float32)
    dst = np.empty_like(src)
    seconds = repeat(
        lambda: np.copyto(dst, src), ctx.pick(3, 5), min_time=0.2, clock=time.thread_time
    )
    return [2 * src.nbytes / s for s in seconds]


def against_numpy(ctx: Context, reconstruct, offset) -> None:
    """The kernel vs numpy_out_columns at 30 k / 1 M / 10 M points, and vs the bandwidth."""
    from backend import reconstruct_kernel

    r = ctx.result
    compiled = reconstruct_kernel.load(timeout=600)
    r.note(
        "kernel: "
        + (
            "compiled (numba), backend/_numba_kernels.py"
            if compiled is not None
            else "NumPy form — compiled kernel unavailable: "
                 f"{reconstruct_kernel.unavailable_reason()}"
        )
    )
    r.note(
        "kernel vs NumPy, slice calls and batches are timed in CPU time of the measuring thread "
        "(time.thread_time): time the OS gave to other processes on this shared machine is left out"
    )
    bandwidth = r.metric("memory_bandwidth_B_per_s", memory_bandwidth(ctx), "B/s")
    rows = []
    for label, n_slices in (("30k", 1_000), ("1M", 33_334), ("10M", 333_334))[: ctx.pick(2, 3)]:
        alpha, beta, distance = sweep_samples(n_slices, seed=2)
        n = beta.size
        out_fast = np.zeros(beta.shape + (3,), np.float32)
        out_slow = np.zeros_like(out_fast)
        reconstruct(alpha, beta, distance, offset, out=out_fast)
        numpy_out_columns(alpha, beta, distance, offset, out_slow)
        worst = float(np.abs(out_fast - out_slow).max())
        if worst > 1e-6 * 6.0 * 2 + 2e-7:  # twice the float32 bound at 6 m (tests pin it)
            raise AssertionError(
                f"kernel and numpy_out_columns disagree by {worst:.2e} m at {label}"
            )
        fast_s, slow_s = paired(
            partial(reconstruct, alpha, beta, distance, offset, out=out_fast),
            partial(numpy_out_columns, alpha, beta, distance, offset, out_slow),
            ctx.pick(5, 9),
            min_time=ctx.pick(0.05, 0.2),
            clock=time.thread_time,
        )
        speed = r.metric(
            f"vs_numpy_out_{label}", [s / f for f, s in zip(fast_s, slow_s, strict=True)], "×"
        )
        r.metric(f"kernel_ns_per_point_{label}", [f / n * 1e9 for f in fast_s], "ns")
        r.metric(f"numpy_out_ns_per_point_{label}", [s / n * 1e9 for s in slow_s], "ns")
        share = r.metric(f"bandwidth_share_{label}",
                         [20 * n / f / bandwidth.median for f in fast_s], "of copy bandwidth")
        # met when either holds: the larger of speed-up / 2 and bandwidth share / 50 % is ≥ 1
        r.goal(f"{label} points: ≥ 2× plain NumPy out= or ≥ 50 % of copy bandwidth (here "
               f"{speed.median:.2f}×, {share.median:.0%}; shown: the larger of ×/2 and share/50 %)",
               max(speed.median / 2, share.median / 0.5), 1, True, "of goal")
        # before issue 18: the same call with the compiled kernels hidden (the NumPy form)
        from backend import geometry

        def numpy_form(alpha=alpha, beta=beta, distance=distance, out_slow=out_slow):
            real = geometry.kernels
            geometry.kernels = lambda: None
            try:
                reconstruct(alpha, beta, distance, offset, out=out_slow)
            finally:
                geometry.kernels = real

        fast2_s, form_s = paired(
            partial(reconstruct, alpha, beta, distance, offset, out=out_fast),
            numpy_form,
            ctx.pick(3, 5),
            min_time=ctx.pick(0.05, 0.2),
            clock=time.thread_time,
        )
        before = r.metric(
            f"vs_numpy_form_{label}", [b / f for f, b in zip(fast2_s, form_s, strict=True)], "×"
        )
        rows.append(
            {
                "points": label,
                "kernel ns/pt": float(np.median(fast_s)) / n * 1e9,
                "NumPy form (before) ns/pt": float(np.median(form_s)) / n * 1e9,
                "vs NumPy form": before,
                "numpy out= ns/pt": float(np.median(slow_s)) / n * 1e9,
                "speed-up": speed,
                "bandwidth share": share.median,
                "max |Δ| µm": worst * 1e6,
            }
        )
    r.table("kernel_vs_numpy_out", rows)


def slice_calls(ctx: Context, n_slices: int) -> None:
    """One 30-sample slice per call (the session), compiled vs NumPy, and 100 robots batched."""
    from backend import geometry
    from backend.geometry import Mount, mount_arrays, odom_points_batch

    r = ctx.result
    repeats = ctx.pick(5, 9)
    alpha, beta, distance = sweep_samples(n_slices, seed=3)
    mount = Mount()
    pose = (1.5, -0.4, 0.7)
    calls = [(float(alpha[i, 0]), beta[i], distance[i]) for i in range(min(300, n_slices))]

    def one_per_call():
        for a, b, d in calls:
            mount.odom_points_from_samples(a, b, d, pose)

    def numpy_per_call():
        real = geometry.kernels
        geometry.kernels = lambda: None
        try:
            one_per_call()
        finally:
            geometry.kernels = real

    fast_s, slow_s = paired(one_per_call, numpy_per_call, repeats, clock=time.thread_time)
    r.metric("slice_call_us", [s / len(calls) * 1e6 for s in fast_s], "µs")
    r.metric("slice_call_numpy_us", [s / len(calls) * 1e6 for s in slow_s], "µs")
    r.metric("slice_call_speedup", [s / f for f, s in zip(fast_s, slow_s, strict=True)], "×")

    robots = 100
    rot, trans, offs = mount_arrays([Mount(yaw=0.01 * i) for i in range(robots)])
    k = SLICE_SAMPLES
    starts = np.arange(robots + 1) * k
    b_all = beta[:robots].reshape(-1).copy()
    d_all = distance[:robots].reshape(-1).copy()
    a_all = alpha[:robots, 0].astype(np.float64)
    poses = np.tile(np.array(pose), (robots, 1))
    batch_s = repeat(
        lambda: odom_points_batch(a_all, starts, b_all, d_all, poses, rot, trans, offs),
        repeats,
        clock=time.thread_time,
    )
    per = r.metric("batch_100_robots_us_per_slice", [s / robots * 1e6 for s in batch_s], "µs")
    best = min(r.metrics["slice_call_us"].median, per.median)
    r.goal(
        "one 30-sample slice ≤ 5 µs (single call, or per slice in a 100-robot batch)",
        best,
        5,
        False,
        "µs",
    )


def run(ctx: Context) -> None:
    try:
        from backend.geometry import DEFAULT_MIRROR_OFFSET, Mount, reconstruct
    except ImportError as exc:
        raise NotAvailable(f"backend.geometry: {exc}") from None
    r = ctx.result
    against_numpy(ctx, reconstruct, DEFAULT_MIRROR_OFFSET)
    n_slices = ctx.pick(6_667, 33_334)          # 200 k / 1 M points
    n_slow = ctx.pick(3_000, 20_000)
    repeats = ctx.pick(5, 9)
    offset = DEFAULT_MIRROR_OFFSET

    alpha, beta, distance = sweep_samples(n_slices)
    n_fast = beta.size
    out = np.empty(beta.shape + (3,), np.float32)
    flat = (np.broadcast_to(alpha, beta.shape).ravel(), beta.ravel(), distance.ravel())
    a_slow, b_slow, d_slow = (v[:n_slow].tolist() for v in flat)
    slow_in = (a_slow, b_slow, d_slow)

    # The comparison is only fair if all three compute the same points.
    fast_check = reconstruct(flat[0][:1000], flat[1][:1000], flat[2][:1000], offset)
    for name, fn in (("paper", paper_per_point), ("closed form", closed_form_per_point)):
        worst = float(
            np.abs(
                np.asarray(fn(a_slow[:1000], b_slow[:1000], d_slow[:1000], offset)) - fast_check
            ).max()
        )
        if worst > 1e-5:
            raise AssertionError(f"reconstruct and the {name} baseline disagree by {worst:.2e} m")
    r.note(
        "reconstruct (float32) agrees with both per-point baselines (float64) to "
        f"{worst * 1e6:.2f} µm"
    )

    ctx.log(f"{n_fast} points vectorised vs {n_slow} per point, {repeats} repeats")
    fast = lambda: reconstruct(alpha, beta, distance, offset, out=out)  # noqa: E731
    fast_s, paper_s = paired(
        fast, lambda: paper_per_point(*slow_in, offset), repeats, clock=time.thread_time
    )
    fast2_s, closed_s = paired(fast, lambda: closed_form_per_point(*slow_in, offset), repeats,
                               clock=time.thread_time)
    fast_rate = [n_fast / s for s in fast_s + fast2_s]
    speed = r.metric("reconstruct_points_per_s", fast_rate, "points/s")
    r.metric("reconstruct_ns_per_point", [1e9 / v for v in fast_rate], "ns")
    r.metric("baseline_paper_points_per_s", [n_slow / s for s in paper_s], "points/s")
    r.metric("baseline_closed_form_points_per_s", [n_slow / s for s in closed_s], "points/s")
    vs_paper = r.metric(
        "speedup_vs_paper",
        [(n_fast / f) / (n_slow / s) for f, s in zip(fast_s, paper_s, strict=False)],
        "×",
    )
    vs_closed = r.metric(
        "speedup_vs_closed_form",
        [(n_fast / f) / (n_slow / s) for f, s in zip(fast2_s, closed_s, strict=False)],
        "×",
    )

    # α per sample: what a caller gets who flattens the sweep first.
    per_sample_alpha = [
        n_fast / s
        for s in repeat(
            lambda: reconstruct(*flat, offset, out=out.reshape(-1, 3)),
            repeats,
            clock=time.thread_time,
        )
    ]
    r.metric("alpha_per_sample_points_per_s", per_sample_alpha, "points/s")

    slice_calls(ctx, n_slices)

    # The robot-frame call per 30-sample slice, α a scalar (the figure of earlier runs).
    mount = Mount()
    slices = [(float(alpha[i, 0]), beta[i], distance[i]) for i in range(min(300, n_slices))]

    def per_slice():
        for a, b, d in slices:
            mount.points_from_samples(a, b, d)

    per_slice_s = repeat(per_slice, repeats, clock=time.thread_time)
    r.metric(
        "per_slice_points_per_s (30/call)",
        [len(slices) * SLICE_SAMPLES / s for s in per_slice_s],
        "points/s",
    )
    r.metric("per_slice_call_us", [s / len(slices) * 1e6 for s in per_slice_s], "µs")

    r.goal("speed-up vs the paper's formula per point ≥ 100×", vs_paper.median, 100, True, "×")
    r.goal(
        "speed-up vs the closed form per point ≥ 100× (stricter)", vs_closed.median, 100, True, "×"
    )
    r.goal("throughput ≥ 50 M points/s (one core)", speed.median, 50e6, True, "points/s")
