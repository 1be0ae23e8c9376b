"""RPLIDAR A1 model: rotation, sample timing, ray casting through the mirror rig, noise.

What it produces is what a real A1 sends in SCAN mode, sample by sample (:class:`A1Samples`:
start flag, quality, raw A1 angle in q6, distance in q2), plus each sample's time.

Model (parameters in :class:`backend.sim.scene.LidarSpec`, documented in docs/simulator.md):

* **Rotation** at `rotation_hz` (A1: 5.5–10 Hz, default 7.5); each rotation's period is drawn
  with a relative standard deviation `rotation_jitter` (1 %), as the A1's motor is not
  regulated tightly.  The start flag marks the first sample of each rotation (A1 angle 0°).
* **Samples** at a constant `sample_rate_hz` (≈ 2000/s in SCAN mode: ≈ 267 per rotation at
  7.5 Hz; `set_sample_rate` switches it, as the emulator's express scan modes do).  The
  reported angle has Gaussian jitter `angle_jitter_deg`; A1 angles increase clockwise seen
  from above.  With `advance(parallax_deg=…)` a sample looks along turret − parallax(range)
  (the A1's optics, which its express capsules leave to the host to correct).
* **Rays**: β = A1 angle − `azimuth_deg`; the ray I(β) = (−cos β, sin β, 0) of the LIDAR frame
  (backend.geometry).  Rays that meet the rig's mirror (:class:`backend.geometry.MirrorModel`
  of the scene's :class:`~backend.geometry.Mount`) are reflected there; the measured length is
  the whole path L = |OM| + |MP|.  Others are planar.  Both are cast against the scene.
* **Range noise**: Gaussian, σ = 0.5 mm up to 1.5 m, σ = 0.5 % of the range beyond (the
  datasheet's "< 0.5 mm" resolution read as σ, its "< 1 % of range" as a 2σ bound), scaled
  by `range_noise` (1; 0 gives exact ranges); then quantised to the A1's 0.25 mm.
* **Dropouts** (distance 0, quality 0): no hit, range beyond 12 m or under 0.15 m, a random
  `dropout_rate` (1.5 %), and grazing incidence — probability rising linearly from 0 at 70°
  to 1 at 90° from the surface normal.
* **Quality** (6 bits): 0 for no return, else round(10 + 37·cos(incidence)·(1 − L/12)),
  within 1…47 — stronger for near, head-on returns (a model, not a measurement).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from backend.geometry import MirrorModel, Mount

from .scene import LidarSpec, Scene

RANGE_MIN_M = 0.15
RANGE_MAX_M = 12.0
GRAZING_START_DEG = 70.0
PARALLAX_BINS = 720  # turret-angle bins of the parallax learnt from the previous rotation
PARALLAX_TOLERANCE_DEG = 0.05  # a guess off by more: that sample is cast again


@dataclass
class A1Samples:
    """A run of A1 samples in SCAN-mode units, with the time each was measured.

    The same arrays come from the A1 model and from a real A1 parsed by backend.rplidar.
    """

    t: np.ndarray  # float64 seconds
    start_flag: np.ndarray  # bool: first sample of a new rotation
    quality: np.ndarray  # uint8, 0…63
    angle_q6: np.ndarray  # uint16, raw A1 angle in 1/64°, 0…23039
    distance_q2: np.ndarray  # uint16, 1/4 mm; 0 = no return

    def __len__(self) -> int:
        return int(self.t.size)

    @classmethod
    def empty(cls) -> A1Samples:
        return cls(np.zeros(0), np.zeros(0, bool), np.zeros(0, np.uint8), np.zeros(0, np.uint16),
                   np.zeros(0, np.uint16))

    def __getitem__(self, index) -> A1Samples:
        return A1Samples(
            self.t[index],
            self.start_flag[index],
            self.quality[index],
            self.angle_q6[index],
            self.distance_q2[index],
        )

    def without_low_quality(self, min_quality: int) -> A1Samples:
        """These samples with the returns of quality below `min_quality` made no-returns
        (distance 0, quality 0), as the A1 reports a missed return; the rest unchanged."""
        weak = (self.quality < min_quality) & (self.distance_q2 > 0)
        if not weak.any():
            return self
        return A1Samples(
            self.t,
            self.start_flag,
            np.where(weak, 0, self.quality).astype(np.uint8),
            self.angle_q6,
            np.where(weak, 0, self.distance_q2).astype(np.uint16),
        )

    @classmethod
    def concatenate(cls, parts: list[A1Samples]) -> A1Samples:
        if not parts:
            return cls.empty()
        return cls(*(np.concatenate([getattr(p, f) for p in parts])
                     for f in ("t", "start_flag", "quality", "angle_q6", "distance_q2")))


def world_transform(
    mount: Mount, pose: tuple[float, float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """(rotation, translation) taking LIDAR-frame vectors to the world for a robot at `pose`."""
    x, y, heading = pose
    c, s = math.cos(heading), math.sin(heading)
    yaw = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    rotation = yaw @ mount.rotation
    translation = yaw @ mount.translation + np.array([x, y, 0.0])
    return rotation, translation


def mirror_rays(mirror: MirrorModel, alpha_rad: np.ndarray, beta_rad: np.ndarray):
    """Where each ray I(β) meets the mirror at tilt α, in the LIDAR frame.

    Returns (hit mask, |OM|, reflected direction R).  The mirror plane and its rectangle are
    those of `MirrorModel` (through the hinge line (−offset, ·, hinge_height), normal n(α)).
    """
    incident = np.stack((-np.cos(beta_rad), np.sin(beta_rad), np.zeros_like(beta_rad)), axis=-1)
    n = MirrorModel.normal(alpha_rad)
    hinge = np.array([-mirror.offset, 0.0, mirror.hinge_height])
    n_dot_i = np.einsum("...k,...k->...", n, incident)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (n @ hinge) / n_dot_i
    # Grazing (α = 0, hinge in the scan plane): the ray lies in the mirror; it leaves unchanged,
    # so take the hinge crossing as the contact point.
    grazing = np.abs(n_dot_i) < 1e-12
    t = np.where(grazing, mirror.offset / np.cos(beta_rad), t)
    point = t[..., None] * incident
    across_dir = np.stack(
        (np.cos(alpha_rad), np.zeros_like(alpha_rad), -np.sin(alpha_rad)), axis=-1
    )
    across = np.einsum("...k,...k->...", point - hinge, across_dir)
    hit = (
        np.isfinite(t)
        & (t > 0)
        & (np.abs(point[..., 1]) <= mirror.half_width)
        & (np.abs(across) <= mirror.half_height)
    )
    reflected = incident - 2.0 * n_dot_i[..., None] * n
    return hit, t, reflected


class A1Model:
    """One simulated A1.  `advance(t_end, …)` returns the samples measured up to t_end."""

    def __init__(self, spec: LidarSpec, rng: np.random.Generator, rig=None):
        """`rig`: a :class:`backend.sim.rig_errors.PerturbedRig` whose mirror the rays meet
        (None: the nominal mirror of the mount)."""
        self.spec = spec
        self.rig = rig
        # One stream per random quantity, each drawn once per sample (or rotation) in order, so
        # the samples depend on simulated time only — not on how it is cut into steps.
        self._rng_period, self._rng_drop, self._rng_range, self._rng_angle = rng.spawn(4)
        self.rotations = 0  # completed rotations
        self._k = 0  # index of the next sample (its time is t0 + (k - k0) / sample_rate)
        self.sample_rate_hz = spec.sample_rate_hz
        self._k0, self._t0 = 0, 0.0
        self._parallax: np.ndarray | None = None  # degrees, per turret-angle bin
        self._rot_start = 0.0
        self._period = self._draw_period()
        self._first = True

    @property
    def rotation_period(self) -> float:
        """The current rotation's period, seconds."""
        return self._period

    def _draw_period(self) -> float:
        jitter = self.spec.rotation_jitter * self._rng_period.standard_normal()
        return (1.0 / self.spec.rotation_hz) * (1.0 + max(-0.5, min(0.5, jitter)))

    def set_sample_rate(self, rate_hz: float, t: float) -> None:
        """Sample at `rate_hz` from time t on (an A1 switching scan mode); the samples before t
        are skipped, as when a scan starts."""
        self.timing(t)
        self.sample_rate_hz = float(rate_hz)
        self._k0, self._t0 = self._k, float(t)

    def timing(self, t_end: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Times, true A1 angles (degrees, 0…360) and start flags of the samples before t_end."""
        rate = self.sample_rate_hz
        k_end = max(self._k, self._k0 + math.ceil((t_end - self._t0) * rate - 1e-9))
        times = self._t0 + (np.arange(self._k, k_end) - self._k0) / rate
        self._k = k_end
        angles = np.empty(times.size)
        start = np.zeros(times.size, dtype=bool)
        if times.size and self._first:
            start[0] = True
            self._first = False
        i = 0
        while i < times.size:  # one pass per rotation boundary inside this interval
            rot_end = self._rot_start + self._period
            j = int(np.searchsorted(times, rot_end, side="left"))
            angles[i:j] = 360.0 * (times[i:j] - self._rot_start) / self._period
            if j < times.size:
                self._rot_start = rot_end
                self._period = self._draw_period()
                self.rotations += 1
                start[j] = True
            i = j
        return times, angles, start

    def advance(self, t_end: float, scene: Scene, mount: Mount, pose, alpha_deg_at,
                parallax_deg=None) -> A1Samples:
        """Samples measured up to `t_end` by an A1 on `mount` of a robot at `pose` (world).

        `alpha_deg_at(times)` gives the mirror tilt in degrees at each sample's time.
        `parallax_deg(distance_m)`, if given, is the angle between the turret and the bearing
        of a return at that distance (the A1's optics): each sample is then measured along
        turret − parallax and its reported angle is that bearing. The parallax is guessed from
        what the previous rotation saw at that turret angle (0.5° bins) and the samples whose
        guess was off by more than PARALLAX_TOLERANCE_DEG are cast again, so a static scene
        costs about one cast a sample; the bearing and the distance always belong together.
        """
        times, angles, start = self.timing(t_end)
        n = times.size
        if n == 0:
            return A1Samples.empty()
        spec = self.spec
        alpha = np.radians(alpha_deg_at(times))
        if parallax_deg is not None:
            if self._parallax is None:
                self._parallax = np.full(PARALLAX_BINS, float(parallax_deg(np.array([2.0]))[0]))
            parallax = self._parallax  # updated in place below
            turret = angles
            bins = (turret * (PARALLAX_BINS / 360.0)).astype(np.int64) % PARALLAX_BINS
            guess = parallax[bins]
            angles = np.remainder(turret - guess, 360.0)
        path, cos_inc = self._cast(angles, alpha, scene, mount, pose)
        if parallax_deg is not None:
            found = parallax_deg(np.where(np.isfinite(path), path, 0.0))
            redo = np.abs(found - guess) > PARALLAX_TOLERANCE_DEG
            if redo.any():
                angles[redo] = np.remainder(turret[redo] - found[redo], 360.0)
                path[redo], cos_inc[redo] = self._cast(
                    angles[redo], alpha[redo], scene, mount, pose
                )
                found[redo] = parallax_deg(np.where(np.isfinite(path[redo]), path[redo], 0.0))
            parallax[bins] = found

        distance_q2, quality = self.measure(path, cos_inc)

        reported = angles + spec.angle_jitter_deg * self._rng_angle.standard_normal(n)
        if parallax_deg is None:
            # The jitter never moves a sample across the rotation's 0° (its start flag stays true).
            angle_q6 = np.clip(np.round(reported * 64.0), 0, 360 * 64 - 1).astype(np.uint16)
        else:  # bearings wrap: the rotation's first samples lie just below 360°
            angle_q6 = (np.round(reported * 64.0).astype(np.int64) % (360 * 64)).astype(np.uint16)
        return A1Samples(times, start, quality.astype(np.uint8), angle_q6, distance_q2)

    def measure(self, path: np.ndarray, cos_inc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What the A1 reports for true path lengths and incidences: (distance q2, quality),
        with dropouts, range noise and the 0.25 mm quantisation."""
        spec, n = self.spec, path.size
        grazing_cos = math.cos(math.radians(GRAZING_START_DEG))
        p_drop = spec.dropout_rate + np.clip((grazing_cos - cos_inc) / grazing_cos, 0.0, 1.0)
        with np.errstate(invalid="ignore"):
            dropped = (
                (~np.isfinite(path))
                | (path > RANGE_MAX_M)
                | (path < RANGE_MIN_M)
                | (self._rng_drop.random(n) < p_drop)
            )
        finite = np.where(dropped, 1.0, path)
        sigma = spec.range_noise * np.where(finite <= 1.5, 0.0005, 0.005 * finite)
        measured = finite + sigma * self._rng_range.standard_normal(n)
        distance_q2 = np.where(dropped, 0, np.clip(np.round(measured * 4000.0), 1, 0xFFFF)).astype(
            np.uint16
        )
        quality = np.where(
            dropped, 0, np.clip(np.round(10 + 37 * cos_inc * (1 - finite / RANGE_MAX_M)), 1, 47)
        )
        return distance_q2, quality

    def cast(self, angles_deg, alpha_rad, scene: Scene, mount: Mount, pose=(0.0, 0.0, 0.0)):
        """(path length, |cos incidence|) of rays at A1 angles (degrees) and true mirror tilt
        α (radians), no noise: the truth a measurement is compared with."""
        return self._cast(np.asarray(angles_deg, dtype=np.float64), alpha_rad, scene, mount, pose)

    def _cast(self, angles, alpha, scene: Scene, mount: Mount, pose):
        """(path length, |cos incidence|) of rays at A1 angles `angles` (degrees), mirror tilt
        `alpha` (radians; the true tilt: rig errors are applied by the caller)."""
        n = angles.size
        beta = np.radians(np.remainder(angles - self.spec.azimuth_deg + 180.0, 360.0) - 180.0)
        mirror = mount.mirror
        rays = mirror_rays if self.rig is None else self.rig.mirror_rays
        on_mirror, to_mirror, reflected = rays(mirror, alpha, beta)
        incident = np.stack((-np.cos(beta), np.sin(beta), np.zeros(n)), axis=-1)
        # Ray start and direction in the LIDAR frame: the mirror point for reflected rays.
        origin_l = np.where(on_mirror[:, None], to_mirror[:, None] * incident, 0.0)
        dir_l = np.where(on_mirror[:, None], reflected, incident)
        rotation, translation = world_transform(mount, pose)
        origins = origin_l @ rotation.T + translation
        dirs = dir_l @ rotation.T
        distance, hit_id, normal = scene.cast_with_normals(origins, dirs)
        path = distance + np.where(on_mirror, to_mirror, 0.0)
        cos_inc = np.abs(np.einsum("nk,nk->n", dirs, normal))
        return path, cos_inc
