"""Rig errors: how a real mirror rig differs from the nominal one the reconstruction assumes.

The simulator measures with the *perturbed* rig; `backend.geometry.Mount` (reconstruction)
stays nominal unless calibrated (backend/calibration.py). docs/geometry.md §7 documents each
term and docs/simulator.md the scene key.

* **Servo** (true tilt from the tilt the firmware reports, degrees):
  α_true = tilt_offset + servo_scale·α − direction·deadband/2 + jitter[α], where
  `tilt_offset` is how the horn sits on the servo's spline (plus the servo's zero error),
  `servo_scale` its gain error, `deadband` the width of the band in which the servo does not
  correct (it stops short of the target on the side it came from: `direction` is the sign of
  its last move), and `jitter` a fixed error per whole-degree position (potentiometer
  non-linearity, σ `servo_jitter_deg`, drawn once from the robot's seed).
* **Mirror**: its hinge centre at |OH| + `mirror_offset_error_m`; the mirror turned by
  `mirror_yaw_deg` about the vertical and `mirror_roll_deg` about the β = 0 ray, both through
  the hinge centre (Mount.mirror_yaw / mirror_roll use the same convention); and not quite
  flat: a bow of `mirror_bow_m` (sagitta at the mirror's side edges, along the hinge), which
  tilts the local normal along the hinge by 2·bow·u/w² at u from the centre (w = half width).
* The A1's range noise and quality stay as in backend/sim/lidar.py.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from backend.geometry import MirrorModel, _mirror_turn


@dataclass(frozen=True)
class RigErrors:
    """The rig's deviations from nominal (all zero / one: a perfect rig)."""

    tilt_offset_deg: float = 0.0
    servo_scale: float = 1.0
    servo_deadband_deg: float = 0.0
    servo_jitter_deg: float = 0.0
    mirror_offset_error_m: float = 0.0
    mirror_yaw_deg: float = 0.0
    mirror_roll_deg: float = 0.0
    mirror_bow_m: float = 0.0

    def field_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in fields(self))


PRESETS: dict[str, RigErrors] = {
    "none": RigErrors(),
    # A hobby build: the horn one spline tooth-fraction off, an SG90's gain and ≈ 1° dead-band,
    # the mirror glued 1.5 mm off its drawing and half a degree askew, a 0.05 mm bow.
    "typical": RigErrors(
        tilt_offset_deg=1.2,
        servo_scale=1.03,
        servo_deadband_deg=1.0,
        servo_jitter_deg=0.02,
        mirror_offset_error_m=0.0015,
        mirror_yaw_deg=0.6,
        mirror_roll_deg=-0.5,
        mirror_bow_m=0.00005,
    ),
}
"""Named error sets a scene (``"rig_errors": "typical"``) or a sim:// link (``?rig_errors=typical``)
turns on."""

JITTER_POSITIONS = 181  # whole-degree positions with a jitter value: 0…180°


class PerturbedRig:
    """A rig's errors bound to one robot: the jitter table is drawn once from `rng`."""

    def __init__(self, errors: RigErrors, rng: np.random.Generator):
        self.errors = errors
        self._jitter = errors.servo_jitter_deg * rng.standard_normal(JITTER_POSITIONS)

    def true_alpha_deg(self, alpha_deg, target_deg, direction):
        """Mirror tilt (degrees) from the servo's nominal angle, its target and last move."""
        e = self.errors
        index = np.clip(np.round(np.asarray(target_deg)).astype(np.int64), 0, JITTER_POSITIONS - 1)
        return (e.tilt_offset_deg + e.servo_scale * np.asarray(alpha_deg, dtype=np.float64)
                - np.sign(direction) * e.servo_deadband_deg / 2 + self._jitter[index])

    def mirror_rays(self, mirror: MirrorModel, alpha_rad, beta_rad):
        """As backend.sim.lidar.mirror_rays, for the perturbed mirror: (hit, |OM|, R)."""
        e = self.errors
        alpha = np.asarray(alpha_rad, dtype=np.float64)
        beta = np.asarray(beta_rad, dtype=np.float64)
        incident = np.stack((-np.cos(beta), np.sin(beta), np.zeros_like(beta)), axis=-1)
        turn = _mirror_turn(math.radians(e.mirror_yaw_deg), math.radians(e.mirror_roll_deg))
        hinge_dir = turn @ np.array([0.0, 1.0, 0.0])
        normal = np.stack((-np.sin(alpha), np.zeros_like(alpha), -np.cos(alpha)), axis=-1) @ turn.T
        hinge = np.array([-(mirror.offset + e.mirror_offset_error_m), 0.0, mirror.hinge_height])
        n_dot_i = np.einsum("...k,...k->...", normal, incident)
        with np.errstate(divide="ignore", invalid="ignore"):
            path = (normal @ hinge) / n_dot_i
        path = np.where(np.abs(n_dot_i) < 1e-12, hinge[0] / -np.cos(beta), path)
        contact = path[..., None] * incident
        along = (contact - hinge) @ hinge_dir  # distance from the hinge centre along the hinge
        hit = np.isfinite(path) & (path > 0) & (np.abs(along) <= mirror.half_width)
        if e.mirror_bow_m:
            slope = 2.0 * e.mirror_bow_m * along / mirror.half_width ** 2
            normal = normal - slope[..., None] * hinge_dir
            normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
            n_dot_i = np.einsum("...k,...k->...", normal, incident)
        reflected = incident - 2.0 * n_dot_i[..., None] * normal
        return hit, path, reflected


def rig_errors_from_dict(data, fail) -> RigErrors:
    """A preset name, or an object of RigErrors fields with an optional "preset" to start from.
    `fail(where, what)` raises the caller's error; bounds keep the model physical."""
    bounds = {
        "tilt_offset_deg": (-10.0, 10.0),
        "servo_scale": (0.8, 1.2),
        "servo_deadband_deg": (0.0, 5.0),
        "servo_jitter_deg": (0.0, 2.0),
        "mirror_offset_error_m": (-0.02, 0.02),
        "mirror_yaw_deg": (-10.0, 10.0),
        "mirror_roll_deg": (-10.0, 10.0),
        "mirror_bow_m": (-0.001, 0.001),
    }
    if isinstance(data, str):
        if data not in PRESETS:
            fail("", f"unknown preset {data!r} (presets: {', '.join(PRESETS)})")
        return PRESETS[data]
    if not isinstance(data, dict):
        fail("", "expected a preset name or an object")
    unknown = sorted(set(data) - set(bounds) - {"preset"})
    if unknown:
        fail(unknown[0], f"unknown field (allowed: preset, {', '.join(bounds)})")
    base = RigErrors()
    if "preset" in data:
        if data["preset"] not in PRESETS:
            fail("preset", f"unknown preset {data['preset']!r} (presets: {', '.join(PRESETS)})")
        base = PRESETS[data["preset"]]
    values = {}
    for key, (lo, hi) in bounds.items():
        v = data.get(key, getattr(base, key))
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            fail(key, "expected a number")
        if not lo <= v <= hi:
            fail(key, f"{v} out of range (expected within {lo}…{hi})")
        values[key] = float(v)
    return RigErrors(**values)
