"""Rig calibration: the mirror rig's parameters from a scan of a flat wall in front.

The robot stands still in front of a flat wall (the floor around it does not matter) and sweeps
its mirror. The planar samples (beyond the mirror) see the wall directly and fix its distance D
and bearing φ in the LIDAR frame; every mirrored sample must then lie on that plane. A robust
least-squares fit (scipy.optimize.least_squares, soft-L1 loss) moves the rig's parameters until
they do:

    tilt_bias, servo_scale, servo_hysteresis   true α = bias + scale·α − direction·hysteresis
    mirror_offset                              |OH|
    mirror_yaw, mirror_roll                    the mirror turned about z and x (Mount's convention)

(plus D and φ of the wall). The residual of a sample is its distance from the wall plane in
units of the A1's range noise σ(L) (0.5 mm up to 1.5 m, 0.5 % beyond). The result is a
:class:`~backend.geometry.Mount` that reconstruction uses as it is.

A parameter the data cannot determine is refused, with the reason: a rank-deficient Jacobian
(e.g. every move in one direction, so dead-band and bias are the same thing) or a standard
error above the parameter's tolerance (:data:`TOLERANCE`). `fixed=` holds parameters at their
current value instead. docs/geometry.md §8 has the method and its limits.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from backend.geometry import Mount, _mirror_turn
from backend.rplidar import QUALITY_MIN as A1_QUALITY_MIN

PARAMS = (
    "tilt_bias",
    "servo_scale",
    "servo_hysteresis",
    "mirror_offset",
    "mirror_yaw",
    "mirror_roll",
)
ANGLE_PARAMS = {"tilt_bias", "servo_hysteresis", "mirror_yaw", "mirror_roll"}  # radians in Mount
TOLERANCE = {  # the standard error a parameter must reach to count as determined (Mount units)
    "tilt_bias": math.radians(0.05), "servo_scale": 0.003, "servo_hysteresis": math.radians(0.05),
    "mirror_offset": 0.002, "mirror_yaw": math.radians(0.3), "mirror_roll": math.radians(0.3),
}
QUALITY_MIN = A1_QUALITY_MIN
"""Mirrored samples below this A1 quality are left out, when the data carry it
(docs/geometry.md §9)."""
MIN_MIRRORED = 300
MIN_PLANAR = 40
PLANAR_KEPT = 400   # planar samples per station used in the fit
GATE_M = 0.25       # a sample further than this from the wall (nominal rig) is not on it
RANK_RATIO = 1e-7   # singular value ratio below which the Jacobian is taken as rank-deficient


class CalibrationRefused(ValueError):
    """The data cannot determine the rig; the message says why (one line)."""

    def __init__(self, message: str, report: dict | None = None):
        super().__init__(message)
        self.report = report or {}


@dataclass
class Observations:
    """Samples of a parked robot sweeping its mirror in front of a wall.

    Mirrored: reported tilt `alpha` (rad), the servo's last move `direction` (±1, 0 unknown),
    `beta` (rad), `distance` (m), `quality` (A1 quality, 255 when the link does not carry it).
    Planar: `planar_beta`, `planar_distance` of the samples beyond the mirror."""

    alpha: np.ndarray
    direction: np.ndarray
    beta: np.ndarray
    distance: np.ndarray
    quality: np.ndarray | None = None
    planar_beta: np.ndarray = field(default_factory=lambda: np.zeros(0))
    planar_distance: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __len__(self) -> int:
        return int(self.alpha.size)

    def trig(self) -> tuple[np.ndarray, np.ndarray]:
        """(cos β, sin β), computed once."""
        cached = self.__dict__.get("_trig")
        if cached is None or cached[0].size != self.beta.size:
            cached = (np.cos(self.beta), np.sin(self.beta))
            self.__dict__["_trig"] = cached
        return cached

    def select(self, keep: np.ndarray) -> Observations:
        return replace(
            self,
            alpha=self.alpha[keep],
            direction=self.direction[keep],
            beta=self.beta[keep],
            distance=self.distance[keep],
            quality=None if self.quality is None else self.quality[keep],
        )


@dataclass
class Calibration:
    """A fit: the calibrated mount, each estimate with its standard error, residuals."""

    mount: Mount
    estimates: dict[str, float]
    std: dict[str, float]
    walls: list[tuple[float, float]]  # per station: distance D (m) and bearing φ (rad)
    rms_before_mm: float
    rms_after_mm: float
    p95_before_mm: float
    p95_after_mm: float
    samples_used: int
    samples_dropped_quality: int
    fixed: tuple[str, ...] = ()

    def report(self) -> dict:
        """JSON-ready: angles in degrees, |OH| in metres."""
        def show(name, value):
            return math.degrees(value) if name in ANGLE_PARAMS else value
        return {
            "estimates": {_key(k): show(k, v) for k, v in self.estimates.items()},
            "std": {_key(k): show(k, v) for k, v in self.std.items()},
            "fixed": list(self.fixed),
            "walls": [{"distance_m": d, "bearing_deg": math.degrees(b)} for d, b in self.walls],
            "residual_mm": {
                "rms_before": self.rms_before_mm,
                "rms_after": self.rms_after_mm,
                "p95_before": self.p95_before_mm,
                "p95_after": self.p95_after_mm,
            },
            "samples": {
                "used": self.samples_used,
                "dropped_low_quality": self.samples_dropped_quality,
            },
        }


def _key(name: str) -> str:
    return name + "_deg" if name in ANGLE_PARAMS else name


def rig_dict(mount: Mount) -> dict:
    """The mount as a profile's [rig] table / a scene's "rig" (degrees)."""
    out = {
        "mirror_offset": mount.mirror_offset,
        "mirror_half_width_deg": mount.mirror_half_width_deg,
        "height": mount.height,
        "upside_down": mount.upside_down,
        "yaw_deg": math.degrees(mount.yaw),
        "x": mount.x,
        "y": mount.y,
        "servo_scale": mount.servo_scale,
    }
    out.update({_key(k): math.degrees(getattr(mount, k)) for k in sorted(ANGLE_PARAMS)})
    return out


# ---------------------------------------------------------------------------------------------
# The model
# ---------------------------------------------------------------------------------------------

def lidar_points(values: dict, obs: Observations) -> np.ndarray:
    """LIDAR-frame points (N, 3) of the mirrored samples for rig parameters `values` (Mount
    units), vectorised over samples with their own α (Mount.reconstruct_general per sample)."""
    alpha = (
        values["tilt_bias"]
        + values["servo_scale"] * obs.alpha
        - np.sign(obs.direction) * values["servo_hysteresis"]
    )
    turn = _mirror_turn(values["mirror_yaw"], values["mirror_roll"])
    normal = np.stack((-np.sin(alpha), np.zeros_like(alpha), -np.cos(alpha)), axis=-1) @ turn.T
    incident = np.stack((-np.cos(obs.beta), np.sin(obs.beta), np.zeros_like(obs.beta)), axis=-1)
    n_dot_i = np.einsum("nk,nk->n", normal, incident)
    path = -values["mirror_offset"] * normal[:, 0] / n_dot_i
    reflected = incident - 2.0 * n_dot_i[:, None] * normal
    return path[:, None] * incident + (obs.distance - path)[:, None] * reflected


def range_sigma(distance) -> np.ndarray:
    """The A1's range noise σ(L) (datasheet: 0.5 mm to 1.5 m, 0.5 % beyond), plus the wire's 1 mm
    step."""
    d = np.asarray(distance, dtype=np.float64)
    return np.hypot(np.where(d <= 1.5, 0.0005, 0.005 * d), 0.001 / math.sqrt(12))


def wall_residuals_m(values: dict, wall: tuple[float, float], obs: Observations) -> np.ndarray:
    """Signed distance (m) of each mirrored sample's point from the wall plane w·X = D,
    w = (−cos φ, sin φ, 0): :func:`lidar_points` projected on w, in 1-D arrays (the fit
    evaluates this a few hundred times)."""
    distance, bearing = wall
    cb, sb = obs.trig()
    alpha = (
        values["tilt_bias"]
        + values["servo_scale"] * obs.alpha
        - np.sign(obs.direction) * values["servo_hysteresis"]
    )
    turn = _mirror_turn(values["mirror_yaw"], values["mirror_roll"])
    sa, ca = np.sin(alpha), np.cos(alpha)
    nx = -sa * turn[0, 0] - ca * turn[0, 2]  # n = −sin α·T[:, 0] − cos α·T[:, 2]
    ny = -sa * turn[1, 0] - ca * turn[1, 2]
    w_dot_n = (-math.cos(bearing)) * nx + math.sin(bearing) * ny
    n_dot_i = -nx * cb + ny * sb
    w_dot_i = math.cos(bearing) * cb + math.sin(bearing) * sb
    path = -values["mirror_offset"] * nx / n_dot_i
    w_dot_r = w_dot_i - 2.0 * n_dot_i * w_dot_n
    return path * w_dot_i + (obs.distance - path) * w_dot_r - distance


def planar_residuals_m(wall: tuple[float, float], beta, distance) -> np.ndarray:
    d, bearing = wall
    return np.asarray(distance) * np.cos(np.asarray(beta) - bearing) - d


# ---------------------------------------------------------------------------------------------
# The fit
# ---------------------------------------------------------------------------------------------

def calibrate(stations, mount: Mount | None = None, *, fixed=(), quality_min: int = QUALITY_MIN,
              progress=None) -> Calibration:
    """Fit the rig to the observations of one or more *stations* (the robot parked at
    different distances from a wall: one wall alone cannot tell |OH| from the servo's gain),
    starting from `mount` (default: the nominal rig). Raises :class:`CalibrationRefused` with
    the reason when the data cannot determine a parameter. `progress(fraction, text)`, if
    given, is called between the stages."""
    from scipy.optimize import least_squares  # the one place scipy is needed

    stations = [stations] if isinstance(stations, Observations) else list(stations)
    if not stations:
        raise CalibrationRefused("no data")
    mount = mount or Mount()
    unknown = sorted(set(fixed) - set(PARAMS))
    if unknown:
        raise ValueError(f"cannot fix {unknown[0]!r}: the parameters are {', '.join(PARAMS)}")
    free = [p for p in PARAMS if p not in fixed]
    start = {p: float(getattr(mount, p)) for p in PARAMS}
    step = progress or (lambda fraction, text: None)

    kept, walls, dropped_quality = [], [], 0
    for k, obs in enumerate(stations):
        where = f"station {k + 1}: " if len(stations) > 1 else ""
        step(0.1 * (k + 1) / len(stations), f"{where}fitting the wall to the planar samples")
        obs, wall, dropped = _station(obs, start, quality_min, where, least_squares)
        kept.append(obs)
        walls.append(wall)
        dropped_quality += dropped
    n_free = len(free)
    scale = np.array([TOLERANCE[p] for p in free] + [0.001, math.radians(0.1)] * len(kept))
    before = np.concatenate(
        [wall_residuals_m(start, w, o) for o, w in zip(kept, walls, strict=False)]
    )

    def unpack(x):
        values = dict(start)
        values.update(zip(free, (float(v) for v in x[:n_free]), strict=False))
        return values, [(x[n_free + 2 * k], x[n_free + 2 * k + 1]) for k in range(len(kept))]

    def residuals(x):
        values, station_walls = unpack(x)
        parts = []
        for o, w in zip(kept, station_walls, strict=False):
            parts.append(wall_residuals_m(values, w, o) / range_sigma(o.distance))
            parts.append(
                planar_residuals_m(w, o.planar_beta, o.planar_distance)
                / range_sigma(o.planar_distance)
            )
        return np.concatenate(parts)

    x0 = np.array([start[p] for p in free] + [v for w in walls for v in w])
    n_used = sum(len(o) for o in kept)
    step(0.3, f"fitting {n_free} rig parameters to {n_used} samples")
    fit = least_squares(residuals, x0, loss="soft_l1", f_scale=3.0, x_scale=scale, method="trf")
    # Once more without what is still off the plane (a box in front, a door frame).
    values, station_walls = unpack(fit.x)
    masks = [
        np.abs(wall_residuals_m(values, w, o) / range_sigma(o.distance)) < 8.0
        for o, w in zip(kept, station_walls, strict=False)
    ]
    if any(not m.all() for m in masks) and all(m.sum() >= MIN_MIRRORED // len(kept) for m in masks):
        before = np.concatenate(
            [
                b[m]
                for b, m in zip(
                    np.split(before, np.cumsum([len(o) for o in kept])[:-1]), masks, strict=False
                )
            ]
        )
        kept = [o.select(m) for o, m in zip(kept, masks, strict=False)]
        step(0.6, f"refitting without {n_used - sum(len(o) for o in kept)} samples off the wall")
        fit = least_squares(
            residuals, fit.x, loss="soft_l1", f_scale=3.0, x_scale=scale, method="trf"
        )

    step(0.85, "checking what the data determine")
    values, station_walls = unpack(fit.x)
    n_residuals = sum(len(o) + o.planar_beta.size for o in kept)
    _check_determined(fit, free, scale, n_residuals)
    after = np.concatenate(
        [wall_residuals_m(values, w, o) for o, w in zip(kept, station_walls, strict=False)]
    )
    try:
        calibrated = replace(mount, **{p: values[p] for p in free})
    except ValueError as exc:
        raise CalibrationRefused(f"the fit left the physical range: {exc}") from None
    std = _std_errors(fit, free, n_residuals)
    step(1.0, "done")
    return Calibration(
        mount=calibrated, estimates={p: values[p] for p in free}, std=std,
        walls=[(float(d), float(b)) for d, b in station_walls],
        rms_before_mm=_rms_mm(before), rms_after_mm=_rms_mm(after),
        p95_before_mm=float(np.percentile(np.abs(before), 95) * 1000),
        p95_after_mm=float(np.percentile(np.abs(after), 95) * 1000),
        samples_used=sum(len(o) for o in kept), samples_dropped_quality=dropped_quality,
        fixed=tuple(p for p in PARAMS if p in fixed),
    )


def _station(obs: Observations, start: dict, quality_min: int, where: str, least_squares):
    """One station's usable samples and its wall (D, φ) from the planar samples."""
    low_quality = np.zeros(len(obs), bool) if obs.quality is None else obs.quality < quality_min
    obs = obs.select(~low_quality)
    if np.unique(np.round(np.degrees(obs.alpha))).size < 5:
        raise CalibrationRefused(
            f"{where}fewer than 5 mirror positions in the data: the tilt parameters need a sweep"
        )
    if len(obs) < MIN_MIRRORED:
        raise CalibrationRefused(
            f"{where}only {len(obs)} mirrored samples (need {MIN_MIRRORED}): scan longer, "
            f"or face a wall nearer than 4 m"
        )
    pb, pd = obs.planar_beta, obs.planar_distance
    if pb.size < MIN_PLANAR:
        raise CalibrationRefused(
            f"{where}only {pb.size} planar samples beyond the mirror (need {MIN_PLANAR}): "
            f"the wall must reach at least 30° to each side"
        )
    d0 = float(np.median(pd * np.cos(pb)))
    sig_p = range_sigma(pd)
    wall_fit = least_squares(
        lambda w: planar_residuals_m(w, pb, pd) / sig_p,
        [d0, 0.0],
        loss="soft_l1",
        f_scale=3.0,
        x_scale=[0.1, 0.05],
    )
    wall = (float(wall_fit.x[0]), float(wall_fit.x[1]))
    on_wall = np.abs(planar_residuals_m(wall, pb, pd)) < 0.05
    if on_wall.sum() < MIN_PLANAR:
        raise CalibrationRefused(
            f"{where}only {int(on_wall.sum())} planar samples lie on one straight wall "
            f"(need {MIN_PLANAR}): face a flat wall that reaches 30° to each side"
        )
    # they fix only D and φ: a few hundred, spread over the rotation, are plenty (and faster)
    pick = np.flatnonzero(on_wall)[::max(1, int(on_wall.sum()) // PLANAR_KEPT)]
    obs = replace(obs, planar_beta=pb[pick], planar_distance=pd[pick])
    with np.errstate(invalid="ignore", divide="ignore"):
        near = np.abs(wall_residuals_m(start, wall, obs)) < GATE_M
    if near.sum() < MIN_MIRRORED:
        raise CalibrationRefused(
            f"{where}only {int(near.sum())} mirrored samples near the wall (need {MIN_MIRRORED}): "
            f"the wall must fill the scan window (tall and wide, nothing in front)"
        )
    return obs.select(near), wall, int(low_quality.sum())


def _rms_mm(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(r))) * 1000)


def _covariance(fit, n_residuals: int) -> np.ndarray:
    """Parameter covariance from the (loss-weighted) Jacobian at the solution."""
    jac = fit.jac
    dof = max(1, n_residuals - jac.shape[1])
    chi2 = max(1.0, 2.0 * fit.cost / dof)  # residuals are in σ: ≈ 1 when the model fits
    _, s, vt = np.linalg.svd(jac, full_matrices=False)
    s_inv2 = np.where(s > s[0] * RANK_RATIO, 1.0 / np.square(s), np.inf)
    with np.errstate(invalid="ignore"):
        return chi2 * (vt.T * s_inv2) @ vt


def _std_errors(fit, free, n_residuals) -> dict[str, float]:
    cov = _covariance(fit, n_residuals)
    return {
        p: float(math.sqrt(cov[i, i])) if np.isfinite(cov[i, i]) else math.inf
        for i, p in enumerate(free)
    }


def _check_determined(fit, free, scale, n_residuals) -> None:
    """Refuse when the Jacobian is rank-deficient or a standard error exceeds its tolerance."""
    jac = fit.jac[:, :len(free)] * scale[:len(free)]  # columns in units of each tolerance
    norms = np.linalg.norm(jac, axis=0)
    for p, norm in zip(free, norms, strict=False):
        if norm < 1e-9:
            raise CalibrationRefused(f"{p} cannot be determined: these data do not depend on it "
                                     f"({_hint(p)}); fix it (--fix {p}) or change the scan")
    _, s, vt = np.linalg.svd(jac / norms, full_matrices=False)
    if s[-1] < s[0] * RANK_RATIO * 1e3:
        null = vt[-1]
        names = [p for p, v in zip(free, null, strict=False) if abs(v) > 0.2]
        raise CalibrationRefused(
            f"{' and '.join(names)} cannot be told apart in these data "
            f"(Jacobian rank {int(np.sum(s > s[0] * RANK_RATIO * 1e3))} of {len(free)}; "
            f"{_hint(names[0])}); fix one of them (--fix NAME) or change the scan"
        )
    std = _std_errors(fit, free, n_residuals)
    loose = sorted(
        (p for p in free if not std[p] <= TOLERANCE[p]), key=lambda p: -std[p] / TOLERANCE[p]
    )
    if loose:
        def shown(p):
            if p in ANGLE_PARAMS:
                return (
                    f"{p} ±{math.degrees(std[p]):.3g}° (needs ≤ {math.degrees(TOLERANCE[p]):.3g}°)"
                )
            return f"{p} ±{std[p]:.3g} (needs ≤ {TOLERANCE[p]:.3g})"
        worst = loose[0]  # the one furthest off drags the others with it: its hint first
        raise CalibrationRefused(
            f"not determined well enough: {', '.join(shown(p) for p in loose)}; "
            f"{_hint(worst)}, or fix it (--fix {worst})"
        )


def _hint(param: str) -> str:
    return {
        "servo_hysteresis": "the mirror must move both up and down: use the interlaced or "
                            "back-and-forth order",
        "tilt_bias": "sweep a wider α range",
        "servo_scale": "sweep a wider α range",
        "mirror_offset": "add a station at another distance from the wall (at one distance |OH| "
                         "and the "
        "servo's gain look alike)",
        "mirror_yaw": "use the full β window and a nearer wall",
        "mirror_roll": "use the full β window and a nearer wall",
    }.get(param, "scan longer")
