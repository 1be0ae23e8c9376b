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

Also reported: α per *sample* (shape (N,), which makes the kernel take cos 2α per sample in
float64) and the session's real call pattern, `Mount.points_from_samples` on one 30-sample
slice per call, where per-call overhead dominates.
"""
from __future__ import annotations

import math

import numpy as np

from .harness import Context, NotAvailable, paired, repeat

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
        out.append((to_mirror * ix + rest * rx, to_mirror * iy + rest * ry, to_mirror * iz + rest * rz))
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


def run(ctx: Context) -> None:
    try:
        from backend.geometry import DEFAULT_MIRROR_OFFSET, Mount, reconstruct
    except ImportError as exc:
        raise NotAvailable(f"backend.geometry: {exc}") from None
    r = ctx.result
    n_slices = ctx.pick(6_667, 33_334)          # 200 k / 1 M points
    n_slow = ctx.pick(3_000, 20_000)
    repeats = ctx.pick(5, 9)
    offset = DEFAULT_MIRROR_OFFSET

    alpha, beta, distance = sweep_samples(n_slices)
    n_fast = beta.size
    out = np.empty(beta.shape + (3,), np.float32)
    flat = [np.broadcast_to(alpha, beta.shape).ravel(), beta.ravel(), distance.ravel()]
    slow_in = [v[:n_slow].tolist() for v in flat]

    # The comparison is only fair if all three compute the same points.
    fast_check = reconstruct(*(v[:1000] for v in flat), offset)
    for name, fn in (("paper", paper_per_point), ("closed form", closed_form_per_point)):
        worst = float(np.abs(np.asarray(fn(*(v[:1000] for v in slow_in), offset)) - fast_check).max())
        if worst > 1e-5:
            raise AssertionError(f"reconstruct and the {name} baseline disagree by {worst:.2e} m")
    r.note(f"reconstruct (float32) agrees with both per-point baselines (float64) to {worst * 1e6:.2f} µm")

    ctx.log(f"{n_fast} points vectorised vs {n_slow} per point, {repeats} repeats")
    fast = lambda: reconstruct(alpha, beta, distance, offset, out=out)  # noqa: E731
    fast_s, paper_s = paired(fast, lambda: paper_per_point(*slow_in, offset), repeats)
    fast2_s, closed_s = paired(fast, lambda: closed_form_per_point(*slow_in, offset), repeats)
    fast_rate = [n_fast / s for s in fast_s + fast2_s]
    speed = r.metric("reconstruct_points_per_s", fast_rate, "points/s")
    r.metric("reconstruct_ns_per_point", [1e9 / v for v in fast_rate], "ns")
    r.metric("baseline_paper_points_per_s", [n_slow / s for s in paper_s], "points/s")
    r.metric("baseline_closed_form_points_per_s", [n_slow / s for s in closed_s], "points/s")
    vs_paper = r.metric("speedup_vs_paper", [(n_fast / f) / (n_slow / s) for f, s in zip(fast_s, paper_s, strict=False)], "×")
    vs_closed = r.metric("speedup_vs_closed_form",
                         [(n_fast / f) / (n_slow / s) for f, s in zip(fast2_s, closed_s, strict=False)], "×")

    # α per sample: what a caller gets who flattens the sweep first.
    per_sample_alpha = [n_fast / s for s in repeat(lambda: reconstruct(*flat, offset, out=out.reshape(-1, 3)),
                                                    repeats)]
    r.metric("alpha_per_sample_points_per_s", per_sample_alpha, "points/s")

    # The session's pattern: one call per 30-sample slice, α a scalar, robot frame.
    mount = Mount()
    slices = [(float(alpha[i, 0]), beta[i], distance[i]) for i in range(min(300, n_slices))]

    def per_slice():
        for a, b, d in slices:
            mount.points_from_samples(a, b, d)

    per_slice_s = repeat(per_slice, repeats)
    r.metric("per_slice_points_per_s (30/call)", [len(slices) * SLICE_SAMPLES / s for s in per_slice_s], "points/s")
    r.metric("per_slice_call_us", [s / len(slices) * 1e6 for s in per_slice_s], "µs")

    r.goal("speed-up vs the paper's formula per point ≥ 100×", vs_paper.median, 100, True, "×")
    r.goal("speed-up vs the closed form per point ≥ 100× (stricter)", vs_closed.median, 100, True, "×")
    r.goal("throughput ≥ 50 M points/s (one core)", speed.median, 50e6, True, "points/s")
