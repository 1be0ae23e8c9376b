"""Mirror geometry: raw LIDAR samples (α, β, L) → 3D points, and the rig's mount → robot frame.

Frames (docs/geometry.md has the derivation, the errata and the error bound):

* **LIDAR frame** (the paper's Fig. 5, docs/geometry.md): origin O at the LIDAR's optical
  centre, scan plane z = 0, z up the rotation axis.  A sample at rotation angle β leaves along
  I(β) = (−cos β, sin β, 0).  The mirror turns about its *hinge line* x = −|OH|, z = 0 (along y);
  α is its tilt against the scan plane, its normal n = (−sin α, 0, −cos α).
* **Robot frame**: x forward, y left, z up, origin on the floor under the robot's centre.
* **Odometry frame**: the robot frame at the pose where odometry started (x, y, heading).

The fast path, :func:`reconstruct`, is the closed form of the law of reflection with the
paper's errata corrected.  Because every ray in the scan plane meets the mirror *on its hinge
line* (M = (|OH|/cos β)·I has x = −|OH|), the closed form simplifies to

    m = L·cos β − |OH|                    (horizontal run of the path, beyond the hinge)
    P = (−|OH| − m·cos 2α,  L·sin β,  m·sin 2α)

which needs no division and has no cancellation worse than one subtraction of two lengths,
so it is computed in float32 (the error bound is in docs/geometry.md and pinned by tests).
:class:`MirrorModel` is the independent reference: a real ray–plane intersection and
reflection of a finite mirror, in float64.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from backend.board import MIRROR_HALF_WIDTH_DEG

from .reconstruct_kernel import kernels

DEFAULT_MIRROR_OFFSET = 0.05
"""|OH|: distance from the LIDAR's optical centre to the mirror's hinge line, metres."""

DEFAULT_MIRROR_HALF_WIDTH_DEG = MIRROR_HALF_WIDTH_DEG
"""Half the mirror's width seen from the LIDAR, degrees of β (protocol MIRROR_HALF_WIDTH_CDEG)."""

DEFAULT_LIDAR_HEIGHT = 0.15
"""Height of the LIDAR's optical centre above the floor, metres."""

_F32 = np.float32


# ---------------------------------------------------------------------------------------------
# Fast path (LIDAR frame)
# ---------------------------------------------------------------------------------------------

def _as_f32(x) -> np.ndarray:
    """The argument as a float32 array, without a copy when it already is one."""
    return np.asarray(x, dtype=_F32)


def _double_angle_trig(alpha) -> tuple[np.ndarray, np.ndarray]:
    """cos 2α and sin 2α as float32.  α has one value per slice, so float64 here is free."""
    two_alpha = 2.0 * np.asarray(alpha, dtype=np.float64)
    return np.cos(two_alpha).astype(_F32), np.sin(two_alpha).astype(_F32)


def _output(shape: tuple[int, ...], out: np.ndarray | None) -> np.ndarray:
    if out is None:
        return np.empty(shape + (3,), dtype=_F32)
    if out.dtype != _F32 or out.shape != shape + (3,):
        raise ValueError(
            f"out must be float32 of shape {shape + (3,)}, got {out.dtype} {out.shape}"
        )
    return out


def _times_distance(trig: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """trig·L, in place when the fresh trig array already has the product's shape."""
    if isinstance(trig, np.ndarray) and trig.shape == np.broadcast_shapes(
        trig.shape, distance.shape
    ):
        trig *= distance
        return trig
    return trig * distance


def _write_affine(out: np.ndarray, const, terms) -> np.ndarray:
    """out[..., j] = const[j] + Σ value·coef[j] over terms = [(value, coef), …], skipping zeros.

    The kernels below write each output coordinate as an affine combination of a few
    per-sample arrays, straight into out's strided columns: no (N, 3) temporaries.
    """
    for j in range(3):
        column = out[..., j]
        live = [(value, coef[j]) for value, coef in terms if _nonzero(coef[j])]
        if not live:
            column[...] = const[j]
            continue
        (value, coef), rest = live[0], live[1:]
        np.multiply(value, coef, out=column)
        for value, coef in rest:
            column += value * coef
        if _nonzero(const[j]):
            column += const[j]
    return out


def _nonzero(c) -> bool:
    """Any element non-zero. A scalar is tested directly: np.any on one is a whole ufunc
    and reduction, and the session calls this a dozen times per 30-sample slice."""
    if np.ndim(c) == 0:
        return bool(c != 0)
    return bool(np.any(c != 0))


def _reflected_kernel(alpha, beta, distance, mirror_offset, out, rotation=None, translation=None):
    """Mirrored points mapped by p ↦ rotation·p + translation (identity by default).

    In the LIDAR frame P = c + m·u + q·v with c = (−|OH|, 0, 0), u = (−cos 2α, 0, sin 2α),
    v = (0, 1, 0) and the per-sample terms m = L·cos β − |OH|, q = L·sin β; so any rigid map
    is out = (A·c + t) + m·(A·u) + q·(A·v), with the coefficients computed once per α.
    """
    beta = _as_f32(beta)
    distance = _as_f32(distance)
    offset = _as_f32(mirror_offset)
    alpha = np.asarray(alpha)
    shape = np.broadcast_shapes(alpha.shape, beta.shape, distance.shape, offset.shape)
    out = _output(shape, out)

    compiled = kernels()
    group = _tilt_group(alpha.shape, shape) if compiled is not None else None
    if group is not None and offset.ndim == 0 and out.flags.c_contiguous and out.size:
        # the compiled kernel (backend/reconstruct_kernel.py), coefficients in float64
        compiled.mirrored(
            np.ascontiguousarray(alpha, np.float64).reshape(-1),
            _flat_samples(beta, shape), _flat_samples(distance, shape), float(offset),
            np.eye(3) if rotation is None else np.asarray(rotation, np.float64),
            np.zeros(3) if translation is None else np.asarray(translation, np.float64),
            group, out.reshape(-1, 3),
        )
        return out

    cos_2a, sin_2a = _double_angle_trig(alpha)
    a = (np.eye(3) if rotation is None else rotation).astype(_F32)
    t = (np.zeros(3) if translation is None else translation).astype(_F32)
    const = [t[j] - a[j, 0] * offset for j in range(3)]
    along_m = [a[j, 2] * sin_2a - a[j, 0] * cos_2a for j in range(3)]
    along_q = a[:, 1]
    m = _times_distance(np.cos(beta), distance)
    m -= offset
    q = _times_distance(np.sin(beta), distance)
    return _write_affine(out, const, [(m, along_m), (q, along_q)])


def _flat_samples(values: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """A writable, contiguous 1-D float32 array of ``values`` broadcast to ``shape``: numba's
    dispatcher types a read-only (broadcast) array on its slow path, ≈ 1 ms a call."""
    if values.shape == shape and values.flags.c_contiguous and values.flags.writeable:
        return values.reshape(-1)
    return np.array(np.broadcast_to(values, shape), dtype=_F32, order="C").reshape(-1)


def _tilt_group(alpha_shape: tuple[int, ...], shape: tuple[int, ...]) -> int | None:
    """How many consecutive samples (C order) share one α, when α's shape is the result's
    leading axes followed by ones (a scalar, (S, 1) against (S, K), or one per sample);
    None for other broadcasts (then the whole-array form runs)."""
    if not alpha_shape:
        return max(1, math.prod(shape))
    padded = (1,) * (len(shape) - len(alpha_shape)) + tuple(alpha_shape)
    k = len(padded)
    while k and padded[k - 1] == 1:
        k -= 1
    if padded[:k] != shape[:k]:
        return None
    return math.prod(shape[k:])


def reconstruct(
    alpha, beta, distance, mirror_offset=DEFAULT_MIRROR_OFFSET, *, out=None
) -> np.ndarray:
    """3D points in the LIDAR frame from mirrored samples (corrected form of the paper's Eq. 5).

    P = (|OH|/cos β)·I + (L − |OH|/cos β)·R with I = (−cos β, sin β, 0) and
    R = (−cos 2α·cos β, sin β, sin 2α·cos β).

    Args:
        alpha: mirror tilt, radians.
        beta: LIDAR rotation angle in the paper's frame (0 = perpendicular to the hinge), radians.
        distance: measured path length L = |OM| + |MP|, metres.
        mirror_offset: |OH|, metres.
        out: optional float32 buffer of the result's shape to write into.

    All four broadcast; the result has the broadcast shape + (3,) — (N, 3) for 1-D input —
    in float32.  No sample is dropped: filter L = 0 (no return) and rays that missed the mirror
    (see :meth:`Mount.reflects`) before or after.
    """
    return _reflected_kernel(alpha, beta, distance, mirror_offset, out)


def planar_points(beta, distance, *, out=None) -> np.ndarray:
    """Points of samples that miss the mirror: L·I(β) in the scan plane (z = 0), float32."""
    return _planar_kernel(beta, distance, out)


def _planar_kernel(beta, distance, out, rotation=None, translation=None):
    """Planar points L·I(β) = −L·cos β·x̂ + L·sin β·ŷ, mapped like :func:`_reflected_kernel`."""
    beta = _as_f32(beta)
    distance = _as_f32(distance)
    out = _output(np.broadcast_shapes(beta.shape, distance.shape), out)
    a = (np.eye(3) if rotation is None else rotation).astype(_F32)
    t = (np.zeros(3) if translation is None else translation).astype(_F32)
    length_cos = _times_distance(np.cos(beta), distance)
    length_sin = _times_distance(np.sin(beta), distance)
    return _write_affine(out, t, [(length_cos, -a[:, 0]), (length_sin, a[:, 1])])


def reconstruct_as_printed(
    alpha, beta, distance, mirror_offset=DEFAULT_MIRROR_OFFSET
) -> np.ndarray:
    """The paper's Eq. 2/4 and Eq. 5 *as printed* — wrong; kept only so tests pin the erratum.

    As printed the reflection matrix has 1 + 2 sin²α in its top-left (1 − 2 sin²α = cos 2α is
    right, so its R is not a unit vector) and the path to the mirror is |OH|·tan β (|OH|/cos β is
    right).  Never use it for points; docs/geometry.md shows by how much it is off.
    """
    a = np.asarray(alpha, dtype=np.float64)
    b = np.asarray(beta, dtype=np.float64)
    length = np.asarray(distance, dtype=np.float64)
    to_mirror = np.asarray(mirror_offset, dtype=np.float64) * np.tan(b)
    incident = np.stack(np.broadcast_arrays(-np.cos(b), np.sin(b), np.zeros_like(b)), axis=-1)
    reflected = np.stack(
        np.broadcast_arrays(
            -(1.0 + 2.0 * np.sin(a) ** 2) * np.cos(b), np.sin(b), np.sin(2 * a) * np.cos(b)
        ),
        axis=-1,
    )
    return to_mirror[..., None] * incident + (length - to_mirror)[..., None] * reflected


# ---------------------------------------------------------------------------------------------
# General mirror model (the reference)
# ---------------------------------------------------------------------------------------------

_EDGE_TOLERANCE = 1e-9  # metres


@dataclass(frozen=True)
class MirrorModel:
    """A finite plane mirror turning about a hinge line parallel to y; exact ray tracing.

    The hinge line passes through H = (−offset, 0, hinge_height).  At tilt α the mirror is the
    plane through the hinge line with normal n(α) = (−sin α, 0, −cos α).  Its reflecting area is
    a rectangle on that plane: |y| ≤ half_width along the hinge and |s| ≤ half_height across it
    (s measured in the plane from the hinge line).

    With the hinge in the scan plane (hinge_height = 0, the paper's rig and the fast path's
    assumption) a ray meets the mirror on the hinge line itself, at y = offset·tan β: the width
    alone decides which β are reflected, |β| ≤ atan(half_width / offset), whatever α is.  A
    non-zero hinge_height (a rig whose axis is off the scan plane) is supported for
    calibration studies; then half_height matters too.
    """

    offset: float = DEFAULT_MIRROR_OFFSET
    half_width: float = DEFAULT_MIRROR_OFFSET * math.tan(
        math.radians(DEFAULT_MIRROR_HALF_WIDTH_DEG)
    )
    hinge_height: float = 0.0
    half_height: float = math.inf

    @classmethod
    def from_half_width_angle(cls, offset: float, half_width_deg: float, **kwargs) -> MirrorModel:
        """The mirror whose edges are seen from the LIDAR at ±half_width_deg of β."""
        return cls(
            offset=offset, half_width=offset * math.tan(math.radians(half_width_deg)), **kwargs
        )

    @property
    def max_beta(self) -> float:
        """Largest |β| (radians) that hits the mirror when the hinge is in the scan plane."""
        return math.atan2(self.half_width, self.offset)

    @staticmethod
    def normal(alpha) -> np.ndarray:
        """Unit normal n(α) = (−sin α, 0, −cos α), shape α.shape + (3,)."""
        a = np.asarray(alpha, dtype=np.float64)
        return np.stack(np.broadcast_arrays(-np.sin(a), np.zeros_like(a), -np.cos(a)), axis=-1)

    def meet(self, alpha, beta) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where the rays I(β) meet the mirror at tilt α: (hit mask, path |OM|, reflected R).

        A ray hits when it meets the mirror's rectangle ahead of the LIDAR.  Shapes: the
        broadcast of α and β, with a trailing 3 for R (a unit vector, R = I − 2(n·I)n).  For
        misses |OM| is meaningless.  A ray caster continues hits from |OM|·I along R.
        """
        a, b = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (alpha, beta)))
        incident = np.stack((-np.cos(b), np.sin(b), np.zeros_like(b)), axis=-1)
        n = self.normal(a)
        hinge = np.array([-self.offset, 0.0, self.hinge_height])

        n_dot_i = np.einsum("...k,...k->...", n, incident)
        n_dot_h = n @ hinge
        parallel = np.abs(n_dot_i) < 1e-12
        in_plane = parallel & (np.abs(n_dot_h) < 1e-12)
        with np.errstate(divide="ignore", invalid="ignore"):
            path = np.where(parallel, np.nan, n_dot_h / np.where(parallel, 1.0, n_dot_i))
            # A ray lying in the mirror plane (α = 0, hinge in the scan plane) grazes it; its
            # reflection is itself, so any point of contact gives the same result: take the
            # hinge line, where the ray crosses x = −offset.
            path = np.where(in_plane, self.offset / np.cos(b), path)
        contact = path[..., None] * incident

        across_dir = np.stack((np.cos(a), np.zeros_like(a), -np.sin(a)), axis=-1)
        across = np.einsum("...k,...k->...", contact - hinge, across_dir)
        tol = _EDGE_TOLERANCE  # edges are inclusive; rounding must not decide a ray on an edge
        with np.errstate(invalid="ignore"):
            hit = (
                np.isfinite(path) & (path > 0)
                & (np.abs(contact[..., 1]) <= self.half_width + tol)
                & (np.abs(across) <= self.half_height + tol)
            )
        reflected = incident - 2.0 * n_dot_i[..., None] * n
        return hit, path, reflected

    def trace(self, alpha, beta, distance) -> tuple[np.ndarray, np.ndarray]:
        """Trace samples: (points in the LIDAR frame, float64 (..., 3); hit mask, bool (...)).

        Hits (see :meth:`meet`) whose measured path reaches the mirror are reflected and the
        rest of the path, L − |OM|, runs along R; a return from nearer than the mirror never
        reached it.  Misses are planar points L·I.
        """
        a, b, length = np.broadcast_arrays(
            *(np.asarray(v, dtype=np.float64) for v in (alpha, beta, distance))
        )
        hit, path, reflected = self.meet(a, b)
        with np.errstate(invalid="ignore"):
            hit &= path <= length + _EDGE_TOLERANCE
        incident = np.stack((-np.cos(b), np.sin(b), np.zeros_like(b)), axis=-1)
        path = np.where(hit, path, 0.0)
        mirrored = path[..., None] * incident + (length - path)[..., None] * reflected
        planar = length[..., None] * incident
        return np.where(hit[..., None], mirrored, planar), hit


# ---------------------------------------------------------------------------------------------
# Mount: LIDAR frame → robot frame; robot ↔ odometry frame
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Mount:
    """How the mirror rig sits on the robot.

    Args:
        mirror_offset: |OH|, metres.
        mirror_half_width_deg: half the mirror's width as seen from the LIDAR, degrees of β
            (the firmware clamps the horizontal window to it: MIRROR_HALF_WIDTH_CDEG).
        height: height of the LIDAR's optical centre above the floor, metres.
        upside_down: the rig is mounted upside down (turned 180° about the mirror's look
            direction), so the reflected fan goes down; the A1 then also turns the other way
            seen from above (y flips as well as z).
        yaw: rig yaw on the robot, radians, counter-clockwise; 0 = the mirror looks forward
            (the β = 0 ray goes along robot +x).
        x, y: position of the LIDAR's optical centre on the robot, metres.

    Calibrated rig parameters (``backend.calibration``; docs/geometry.md §7). All default to
    the nominal rig, and then reconstruction is exactly the closed form above:

        tilt_bias: radians added to the reported tilt (the horn's seat on the spline plus the
            servo's zero offset: the data cannot tell the two apart).
        servo_scale: true tilt per reported degree (the servo's gain error).
        servo_hysteresis: half the servo's dead-band, radians: the horn stops this short of the
            target on the side it came from (true α = bias + scale·α − direction·hysteresis).
        mirror_yaw, mirror_roll: radians; the mirror (hinge line and normal) turned about the
            vertical (z) and about the β = 0 ray (x) through the hinge's centre H.
    """

    mirror_offset: float = DEFAULT_MIRROR_OFFSET
    mirror_half_width_deg: float = DEFAULT_MIRROR_HALF_WIDTH_DEG
    height: float = DEFAULT_LIDAR_HEIGHT
    upside_down: bool = False
    yaw: float = 0.0
    x: float = 0.0
    y: float = 0.0
    tilt_bias: float = 0.0
    servo_scale: float = 1.0
    servo_hysteresis: float = 0.0
    mirror_yaw: float = 0.0
    mirror_roll: float = 0.0
    _rotation: np.ndarray = field(init=False, repr=False, compare=False)
    _translation64: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        values = (
            self.mirror_offset,
            self.mirror_half_width_deg,
            self.height,
            self.yaw,
            self.x,
            self.y,
            self.tilt_bias,
            self.servo_scale,
            self.servo_hysteresis,
            self.mirror_yaw,
            self.mirror_roll,
        )
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"mount values must be finite numbers, got {values}")
        if self.mirror_offset <= 0:
            raise ValueError(f"mirror_offset must be > 0 m, got {self.mirror_offset}")
        if not 0 <= self.mirror_half_width_deg < 90:
            raise ValueError(
                f"mirror_half_width_deg must be in [0, 90), got {self.mirror_half_width_deg}"
            )
        if not 0.5 <= self.servo_scale <= 1.5:
            raise ValueError(f"servo_scale must be in 0.5 … 1.5, got {self.servo_scale}")
        limit = math.radians(10.0)
        for name in ("tilt_bias", "servo_hysteresis", "mirror_yaw", "mirror_roll"):
            if abs(getattr(self, name)) > limit:
                raise ValueError(
                    f"{name} must be within ±10° (in radians), got {getattr(self, name)}"
                )
        # LIDAR → rig upright: the β = 0 ray (LIDAR −x) is robot +x, so turn 180° about z.
        # Upside down: additionally 180° about the look axis, (x, y, z) → (x, −y, −z).
        flip = np.diag([-1.0, 1.0, -1.0]) if self.upside_down else np.diag([-1.0, -1.0, 1.0])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        yaw = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        rotation = yaw @ flip
        rotation[np.abs(rotation) < 1e-15] = 0.0  # exact zeros for right angles: fewer terms
        object.__setattr__(self, "_rotation", rotation)
        object.__setattr__(self, "_translation64", np.array([self.x, self.y, self.height]))

    # -- calibrated rig ----------------------------------------------------------------------
    @property
    def mirror_is_nominal(self) -> bool:
        """No mirror yaw or roll: the closed form (hinge along y in the scan plane) holds."""
        return self.mirror_yaw == 0.0 and self.mirror_roll == 0.0

    @property
    def servo_is_nominal(self) -> bool:
        return self.tilt_bias == 0.0 and self.servo_scale == 1.0 and self.servo_hysteresis == 0.0

    def true_alpha(self, alpha_rad, direction: int = 0):
        """The mirror's tilt from the reported one: bias + scale·α − direction·hysteresis.

        `direction` is the sign of the servo's last move (+1 up, −1 down, 0 unknown); see
        :class:`MoveDirection`."""
        if self.servo_is_nominal:
            return alpha_rad
        return (
            self.tilt_bias
            + self.servo_scale * alpha_rad
            - float(np.sign(direction)) * self.servo_hysteresis
        )

    def mirror_normal(self, alpha_true) -> tuple[np.ndarray, np.ndarray]:
        """(hinge centre H, mirror normal n) in the LIDAR frame at true tilt α (one value)."""
        n0 = np.array([-math.sin(alpha_true), 0.0, -math.cos(alpha_true)])
        return np.array([-self.mirror_offset, 0.0, 0.0]), _mirror_turn(
            self.mirror_yaw, self.mirror_roll
        ) @ n0

    def reconstruct_general(self, alpha_true, beta_rad, distance_m) -> np.ndarray:
        """LIDAR-frame points (float64) for a turned mirror: ray–plane hit, reflection, rest
        of the path. One α per call (a slice). Equals :func:`reconstruct` for yaw = roll = 0."""
        beta = np.asarray(beta_rad, dtype=np.float64)
        length = np.asarray(distance_m, dtype=np.float64)
        hinge, n = self.mirror_normal(float(alpha_true))
        incident = np.stack((-np.cos(beta), np.sin(beta), np.zeros_like(beta)), axis=-1)
        n_dot_i = incident @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            path = np.where(
                np.abs(n_dot_i) < 1e-12, self.mirror_offset / np.cos(beta), (n @ hinge) / n_dot_i
            )
        reflected = incident - 2.0 * n_dot_i[..., None] * n
        return path[..., None] * incident + (length - path)[..., None] * reflected

    @property
    def rotation(self) -> np.ndarray:
        """3×3 rotation LIDAR frame → robot frame (a copy)."""
        return self._rotation.copy()

    @property
    def translation(self) -> np.ndarray:
        """Position of the LIDAR's optical centre in the robot frame, metres."""
        return np.array([self.x, self.y, self.height])

    @property
    def mirror(self) -> MirrorModel:
        """The general model of this rig's mirror."""
        return MirrorModel.from_half_width_angle(self.mirror_offset, self.mirror_half_width_deg)

    def reflects(self, beta_rad) -> np.ndarray:
        """Mask of the samples whose β lies on the mirror (the rest are planar points)."""
        return np.abs(np.asarray(beta_rad)) <= math.radians(self.mirror_half_width_deg)

    def to_robot(self, points_lidar) -> np.ndarray:
        """Points (..., 3) in the LIDAR frame → robot frame, float32."""
        p = np.asarray(points_lidar)
        out = p @ self._rotation.T.astype(_F32)
        out += self.translation.astype(_F32)
        return out.astype(_F32, copy=False)

    def points_from_samples(
        self, alpha_rad, beta_rad, distance_m, *, out=None, direction: int = 0
    ) -> np.ndarray:
        """Mirrored samples straight to robot-frame points (float32), in one vectorised pass.

        `alpha_rad` is the reported tilt; a calibrated servo model maps it to the true one
        (`direction`: see :meth:`true_alpha`)."""
        alpha = self.true_alpha(alpha_rad, direction)
        if not self.mirror_is_nominal:
            return self._general_points(alpha, beta_rad, distance_m, out)
        return _reflected_kernel(
            alpha, beta_rad, distance_m, self.mirror_offset, out, self._rotation, self.translation
        )

    def _general_points(self, alpha, beta_rad, distance_m, out) -> np.ndarray:
        """Robot-frame points of a turned mirror, α per sample or one for all (float32)."""
        alpha, beta, length = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64)
                                                    for v in (alpha, beta_rad, distance_m)))
        lidar = np.empty(alpha.shape + (3,))
        for a in np.unique(alpha):  # one α per slice: usually a single pass
            sel = alpha == a
            lidar[sel] = self.reconstruct_general(a, beta[sel], length[sel])
        points = lidar @ self._rotation.T + self.translation
        result = _output(alpha.shape, out)
        result[...] = points
        return result

    def odom_points_from_samples(
        self,
        alpha_rad: float,
        beta_rad,
        distance_m,
        pose: tuple[float, float, float],
        direction: int = 0,
    ) -> np.ndarray:
        """One slice's mirrored samples straight to odometry-frame points (N × 3 float32).

        The session's hot path: the same points as ``to_odom(points_from_samples(...), *pose)``
        within float32 rounding (tests/test_geometry.py pins the bound), in one kernel.  The
        pose is folded into the mount's affine map once per slice, in float64 (α is one value
        per slice): with m = L·cos β − |OH| and q = L·sin β every point is
        P = c + m·u + q·v, so P = (c − |OH|·u) + (L·cos β)·u + (L·sin β)·v — one (N, 2) × (2, 3)
        product plus a constant row.  ``beta_rad``, ``distance_m``: 1-D float32 arrays.
        """
        alpha_rad = self.true_alpha(alpha_rad, direction)
        if not self.mirror_is_nominal:  # a calibrated, turned mirror: the general form
            return to_odom(self._general_points(alpha_rad, beta_rad, distance_m, None), *pose)
        x, y, heading = pose
        compiled = kernels()
        if compiled is not None and beta_rad.dtype == _F32 and distance_m.dtype == _F32:
            return compiled.odom_slice(
                float(alpha_rad),
                float(x),
                float(y),
                float(heading),
                self._rotation,
                self._translation64,
                float(self.mirror_offset),
                beta_rad,
                distance_m,
            )
        ch, sh = math.cos(heading), math.sin(heading)
        r = self._rotation
        # odometry ← robot ← LIDAR: A = Rz(heading)·R, t = Rz(heading)·t_mount + (x, y, 0)
        a0 = [ch * r[0, k] - sh * r[1, k] for k in range(3)]
        a1 = [sh * r[0, k] + ch * r[1, k] for k in range(3)]
        a = (a0, a1, [r[2, 0], r[2, 1], r[2, 2]])
        tx, ty = self.x, self.y
        t = (ch * tx - sh * ty + x, sh * tx + ch * ty + y, self.height)
        c2, s2 = math.cos(2.0 * alpha_rad), math.sin(2.0 * alpha_rad)
        offset = self.mirror_offset
        coef = np.empty((3, 3), np.float64)
        for j in range(3):
            along_m = a[j][2] * s2 - a[j][0] * c2
            coef[0, j] = along_m
            coef[1, j] = a[j][1]
            coef[2, j] = t[j] - a[j][0] * offset - offset * along_m
        coef = coef.astype(_F32)
        n = len(beta_rad)
        terms = np.empty((n, 2), _F32)
        np.cos(beta_rad, out=terms[:, 0])
        np.sin(beta_rad, out=terms[:, 1])
        terms *= distance_m.reshape(n, 1)
        out = terms @ coef[:2]
        out += coef[2]
        return out

    def planar_from_samples(self, beta_rad, distance_m, *, out=None) -> np.ndarray:
        """Samples outside the mirror straight to robot-frame points (float32, z = height)."""
        return _planar_kernel(beta_rad, distance_m, out, self._rotation, self.translation)

    def samples_to_robot(self, alpha_rad, beta_rad, distance_m) -> tuple[np.ndarray, np.ndarray]:
        """Any samples of a rotation: (robot-frame points, kind) — kind 0 mirrored, 1 planar.

        For links that deliver whole rotations (a bare A1 with a fixed mirror angle).
        """
        beta = np.asarray(beta_rad)
        shape = np.broadcast_shapes(np.shape(alpha_rad), beta.shape, np.shape(distance_m))
        beta, distance = (
            np.broadcast_to(beta, shape),
            np.broadcast_to(np.asarray(distance_m), shape),
        )
        on_mirror = self.reflects(beta)
        points = self.planar_from_samples(beta, distance)
        if on_mirror.any():
            alpha = np.broadcast_to(np.asarray(alpha_rad), shape)
            points[on_mirror] = self.points_from_samples(
                alpha[on_mirror], beta[on_mirror], distance[on_mirror]
            )
        return points, np.where(on_mirror, 0, 1).astype(np.uint8)


def mount_arrays(mounts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rotations (R, 3, 3), translations (R, 3), mirror offsets (R,)) of nominal-mirror
    mounts, float64, for :func:`odom_points_batch` (build once per fleet, index per slice)."""
    mounts = list(mounts)
    if any(not m.mirror_is_nominal for m in mounts):
        raise ValueError("odom_points_batch needs nominal mirrors (no mirror_yaw / mirror_roll)")
    return (np.array([m._rotation for m in mounts]).reshape(-1, 3, 3),
            np.array([m._translation64 for m in mounts]).reshape(-1, 3),
            np.array([m.mirror_offset for m in mounts], np.float64))


def odom_points_batch(alpha_rad, starts, beta_rad, distance_m, poses, rotations, translations,
                      offsets) -> np.ndarray:
    """Slices of many robots to odometry-frame points in one call (N × 3 float32).

    Slice s is samples ``starts[s] … starts[s + 1] − 1`` of the 1-D float32 ``beta_rad`` and
    ``distance_m``, at true tilt ``alpha_rad[s]`` (``Mount.true_alpha`` applied), robot pose
    ``poses[s]`` = (x, y, heading), on the mount ``rotations[s]``, ``translations[s]``,
    ``offsets[s]`` (:func:`mount_arrays`, indexed per slice).  The same points as
    ``Mount.odom_points_from_samples`` slice by slice; one call amortises the per-call cost
    that dominates a 30-sample slice (docs/performance.md, reconstruct).
    """
    alpha = np.ascontiguousarray(alpha_rad, np.float64).reshape(-1)
    starts = np.ascontiguousarray(starts, np.int64).reshape(-1)
    beta = np.ascontiguousarray(beta_rad, _F32).reshape(-1)
    distance = np.ascontiguousarray(distance_m, _F32).reshape(-1)
    poses = np.ascontiguousarray(poses, np.float64).reshape(-1, 3)
    rotations = np.ascontiguousarray(rotations, np.float64).reshape(-1, 3, 3)
    translations = np.ascontiguousarray(translations, np.float64).reshape(-1, 3)
    offsets = np.ascontiguousarray(offsets, np.float64).reshape(-1)
    n_slices = alpha.shape[0]
    if not (starts.shape[0] == n_slices + 1 and poses.shape[0] == rotations.shape[0] == n_slices
            and translations.shape[0] == offsets.shape[0] == n_slices):
        raise ValueError(f"odom_points_batch: {n_slices} slices need {n_slices + 1} starts and "
                         f"{n_slices} poses, rotations, translations and offsets")
    if beta.shape != distance.shape or (n_slices and (starts[0] != 0 or starts[-1] != beta.shape[0]
                                                       or np.any(np.diff(starts) < 0))):
        raise ValueError("odom_points_batch: starts must rise from 0 to the number of samples")
    out = np.empty((beta.shape[0], 3), _F32)
    compiled = kernels()
    if compiled is not None:
        compiled.odom_batch(
            alpha, starts, beta, distance, poses, rotations, translations, offsets, out
        )
        return out
    for s in range(n_slices):  # the NumPy form, slice by slice
        lo, hi = starts[s], starts[s + 1]
        x, y, heading = poses[s]
        c, si = math.cos(heading), math.sin(heading)
        turn = np.array([[c, -si, 0.0], [si, c, 0.0], [0.0, 0.0, 1.0]])
        shift = turn @ translations[s] + np.array([x, y, 0.0])
        _reflected_kernel(alpha[s], beta[lo:hi], distance[lo:hi], offsets[s], out[lo:hi],
                          turn @ rotations[s], shift)
    return out


def _mirror_turn(yaw: float, roll: float) -> np.ndarray:
    """Rz(yaw)·Rx(roll): how a turned mirror's hinge and normal sit against the nominal ones."""
    cy, sy, cr, sr = math.cos(yaw), math.sin(yaw), math.cos(roll), math.sin(roll)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ rx


class MoveDirection:
    """The sign of the servo's last move, from the commanded tilt of successive slices.

    A servo with a dead-band stops short of its target on the side it came from, so the
    true tilt depends on the direction of the move that brought it there (+1 up, −1 down;
    0 until the first move is seen)."""

    def __init__(self):
        self.direction = 0
        self._last: int | None = None

    def update(self, alpha_cmd_cdeg: int) -> int:
        if self._last is not None and alpha_cmd_cdeg != self._last:
            self.direction = 1 if alpha_cmd_cdeg > self._last else -1
        self._last = alpha_cmd_cdeg
        return self.direction


def to_odom(points_robot, x: float, y: float, heading: float) -> np.ndarray:
    """Robot-frame points (..., 3) → odometry frame, for the robot at pose (x, y, heading)."""
    c, s = math.cos(heading), math.sin(heading)
    p = np.asarray(points_robot, dtype=_F32)
    out = np.empty(p.shape, dtype=_F32)
    px, py = p[..., 0], p[..., 1]
    np.multiply(px, _F32(c), out=out[..., 0])
    out[..., 0] -= py * _F32(s)
    out[..., 0] += _F32(x)
    np.multiply(px, _F32(s), out=out[..., 1])
    out[..., 1] += py * _F32(c)
    out[..., 1] += _F32(y)
    out[..., 2] = p[..., 2]
    return out


def odom_to_robot(points_odom, x: float, y: float, heading: float) -> np.ndarray:
    """Inverse of :func:`to_odom`: odometry-frame points → the frame of the robot at the pose."""
    c, s = math.cos(heading), math.sin(heading)
    p = np.asarray(points_odom, dtype=_F32)
    out = np.empty(p.shape, dtype=_F32)
    dx = p[..., 0] - _F32(x)
    dy = p[..., 1] - _F32(y)
    np.multiply(dx, _F32(c), out=out[..., 0])
    out[..., 0] += dy * _F32(s)
    np.multiply(dy, _F32(c), out=out[..., 1])
    out[..., 1] -= dx * _F32(s)
    out[..., 2] = p[..., 2]
    return out
