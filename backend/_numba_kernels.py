"""The numba functions behind backend/reconstruct_kernel.py (imported only by its loader:
importing this module imports numba).  Module level, so ``cache=True`` can keep them on disk."""

from __future__ import annotations

import math

import numba
import numpy as np

# contract (FMA) and friends, but not "no NaNs": poly_ok must see a NaN β

jit = numba.njit(
    cache=True, nogil=True, error_model="numpy", fastmath={"contract", "arcp", "nsz", "afn"}
)


@jit
def poly_ok(beta):
    for i in range(beta.shape[0]):
        if not abs(beta[i]) <= 1.0:  # NaN too
            return False
    return True


BLOCK = 4096
"""Samples per block of the two-pass form: its float64 scratch (64 KB) stays in L2."""


@jit
def _terms(beta, distance, offset, ms, qs):
    """ms = L·cos β − |OH|, qs = L·sin β (polynomials: |β| ≤ 1 rad, checked by the caller)."""
    for k in range(beta.shape[0]):
        length = np.float64(distance[k])
        b = np.float64(beta[k])
        b2 = b * b
        s = b * (
            1.0
            + b2
            * (
                -1.0 / 6
                + b2
                * (1.0 / 120 + b2 * (-1.0 / 5040 + b2 * (1.0 / 362880 + b2 * (-1.0 / 39916800))))
            )
        )
        c = 1.0 + b2 * (
            -0.5
            + b2
            * (
                1.0 / 24
                + b2
                * (-1.0 / 720 + b2 * (1.0 / 40320 + b2 * (-1.0 / 3628800 + b2 * (1.0 / 479001600))))
            )
        )
        ms[k] = length * c - offset
        qs[k] = length * s


@jit
def _terms_libm(beta, distance, offset, ms, qs):
    for k in range(beta.shape[0]):
        length = np.float64(distance[k])
        b = np.float64(beta[k])
        ms[k] = length * math.cos(b) - offset
        qs[k] = length * math.sin(b)


@jit
def _combine(ms, qs, along_m, along_q, const, out):
    """out[g, 3k + j] = const[j] + ms[g, k]·along_m[g, j] + qs[g, k]·along_q[j]."""
    q0, q1, q2 = along_q[0], along_q[1], along_q[2]
    k0, k1, k2 = const[0], const[1], const[2]
    for g in range(ms.shape[0]):
        a0, a1, a2 = along_m[g, 0], along_m[g, 1], along_m[g, 2]
        for k in range(ms.shape[1]):
            m = ms[g, k]
            q = qs[g, k]
            out[g, 3 * k] = k0 + m * a0 + q * q0
            out[g, 3 * k + 1] = k1 + m * a1 + q * q1
            out[g, 3 * k + 2] = k2 + m * a2 + q * q2


@jit
def affine(beta, distance, offset, along_m, along_q, const, group, out):
    """out[i] = const + m·along_m[i // group] + q·along_q, for 1-D float32 beta, distance.

    along_m: (N // group, 3) float64 (N a multiple of group); along_q, const: (3,) float64;
    out: (N, 3) float32, C-contiguous.  Per block of whole groups (or of one large group),
    two passes over arrays indexed from 0 — m and q into float64 scratch, then the affine
    combination — because LLVM vectorises neither a loop over out[i, j] nor one whose index
    might be negative (numba's wrap-around), and a loop of 30 samples barely at all."""
    n = beta.shape[0]
    if n == 0:
        return
    poly = poly_ok(beta)
    chunk = max(1, BLOCK // group) * group if group < BLOCK else BLOCK
    scratch = np.empty((2, min(n, chunk)))
    flat = out.reshape(-1)
    for start in range(0, n, chunk):
        stop = min(n, start + chunk)
        size = stop - start
        ms, qs = scratch[0, :size], scratch[1, :size]
        if poly:
            _terms(beta[start:stop], distance[start:stop], offset, ms, qs)
        else:
            _terms_libm(beta[start:stop], distance[start:stop], offset, ms, qs)
        if group < BLOCK:  # whole groups in this chunk
            rows = size // group
            g0 = start // group
            _combine(
                ms.reshape(rows, group),
                qs.reshape(rows, group),
                along_m[g0 : g0 + rows],
                along_q,
                const,
                flat[3 * start : 3 * stop].reshape(rows, 3 * group),
            )
        else:  # part of one group
            g = start // group
            _combine(
                ms.reshape(1, size),
                qs.reshape(1, size),
                along_m[g : g + 1],
                along_q,
                const,
                flat[3 * start : 3 * stop].reshape(1, 3 * size),
            )


@jit
def _double_angle(alpha, c2, s2):
    """cos 2α, sin 2α per slice: polynomials while |2α| ≤ π/2 (a vectorised loop; libm
    per slice costs ≈ 5 ns a point at 30 samples a slice), libm otherwise."""
    poly = True
    for g in range(alpha.shape[0]):
        if not abs(alpha[g]) <= 0.7853981633974483:
            poly = False
    if not poly:
        for g in range(alpha.shape[0]):
            c2[g] = math.cos(2.0 * alpha[g])
            s2[g] = math.sin(2.0 * alpha[g])
        return
    for g in range(alpha.shape[0]):
        x = 2.0 * alpha[g]
        x2 = x * x
        # Taylor to x^15 / x^16: truncation ≤ (π/2)^17/17! ≈ 6e-12 at |x| = π/2
        s2[g] = x * (
            1.0
            + x2
            * (
                -1.0 / 6
                + x2
                * (
                    1.0 / 120
                    + x2
                    * (
                        -1.0 / 5040
                        + x2
                        * (
                            1.0 / 362880
                            + x2
                            * (
                                -1.0 / 39916800
                                + x2 * (1.0 / 6227020800 + x2 * (-1.0 / 1307674368000))
                            )
                        )
                    )
                )
            )
        )
        c2[g] = 1.0 + x2 * (
            -0.5
            + x2
            * (
                1.0 / 24
                + x2
                * (
                    -1.0 / 720
                    + x2
                    * (
                        1.0 / 40320
                        + x2
                        * (
                            -1.0 / 3628800
                            + x2
                            * (
                                1.0 / 479001600
                                + x2 * (-1.0 / 87178291200 + x2 * (1.0 / 20922789888000))
                            )
                        )
                    )
                )
            )
        )


@jit
def mirrored(alpha, beta, distance, offset, rotation, translation, group, out):
    """Mirrored samples mapped by p ↦ rotation·p + translation: α one value per ``group``.

    In the LIDAR frame P = c + m·u + q·v with c = (−|OH|, 0, 0), u = (−cos 2α, 0, sin 2α),
    v = (0, 1, 0), so out = (A·c + t) + m·(A·u) + q·(A·v) (geometry._reflected_kernel)."""
    groups = alpha.shape[0]
    c2 = np.empty(groups)
    s2 = np.empty(groups)
    _double_angle(alpha, c2, s2)
    along_m = np.empty((groups, 3))
    for j in range(3):
        r0, r2 = rotation[j, 0], rotation[j, 2]
        for g in range(groups):
            along_m[g, j] = r2 * s2[g] - r0 * c2[g]
    along_q = np.empty(3)
    const = np.empty(3)
    for j in range(3):
        along_q[j] = rotation[j, 1]
        const[j] = translation[j] - rotation[j, 0] * offset
    affine(beta, distance, offset, along_m, along_q, const, group, out)


@jit
def odom_slice(alpha, x, y, heading, rotation, translation, offset, beta, distance):
    """One slice straight to the odometry frame (Mount.odom_points_from_samples): the pose
    Rz(heading), (x, y, 0) folded into the mount's rotation and translation."""
    ch, sh = math.cos(heading), math.sin(heading)
    a = np.empty((3, 3))
    for k in range(3):
        a[0, k] = ch * rotation[0, k] - sh * rotation[1, k]
        a[1, k] = sh * rotation[0, k] + ch * rotation[1, k]
        a[2, k] = rotation[2, k]
    t = np.empty(3)
    t[0] = ch * translation[0] - sh * translation[1] + x
    t[1] = sh * translation[0] + ch * translation[1] + y
    t[2] = translation[2]
    n = beta.shape[0]
    out = np.empty((n, 3), np.float32)
    alphas = np.empty(1)
    alphas[0] = alpha
    mirrored(alphas, beta, distance, offset, a, t, max(1, n), out)
    return out


@jit
def odom_batch(alpha, starts, beta, distance, poses, rotations, translations, offsets, out):
    """Many slices (of many robots) in one call: slice s is samples starts[s] … starts[s+1]−1,
    its tilt alpha[s], robot pose poses[s] = (x, y, heading), mount rotations[s] (3, 3),
    translations[s] (3,) and |OH| offsets[s]; out (N, 3) float32 in the odometry frame."""
    a = np.empty((3, 3))
    t = np.empty(3)
    alphas = np.empty(1)
    for s in range(alpha.shape[0]):
        lo, hi = starts[s], starts[s + 1]
        if hi <= lo:
            continue
        ch, sh = math.cos(poses[s, 2]), math.sin(poses[s, 2])
        r = rotations[s]
        for k in range(3):
            a[0, k] = ch * r[0, k] - sh * r[1, k]
            a[1, k] = sh * r[0, k] + ch * r[1, k]
            a[2, k] = r[2, k]
        t[0] = ch * translations[s, 0] - sh * translations[s, 1] + poses[s, 0]
        t[1] = sh * translations[s, 0] + ch * translations[s, 1] + poses[s, 1]
        t[2] = translations[s, 2]
        alphas[0] = alpha[s]
        mirrored(alphas, beta[lo:hi], distance[lo:hi], offsets[s], a, t, hi - lo, out[lo:hi])
