"""Scan-window data straight from the models, without the firmware's timing: fast and exact.

What the robot would send for a parked robot sweeping its mirror — each position of the sweep
order in turn, `rotations` settled A1 rotations per position — as the arrays the calibration
takes (:class:`backend.calibration.Observations`): reported tilt, the servo's move direction,
β and L as the wire carries them (β to 1/8°, L to 1 mm). The mirror's true tilt and the rays
go through the rig's errors (backend/sim/rig_errors.py), the ranges through the A1's noise
model (backend/sim/lidar.py). The VirtualRobot gives the same kind of data with the
firmware's timing, ringing and all, but ≈ 50× slower; the tests and the bench use this one.
"""
from __future__ import annotations

import math

import numpy as np

from backend.calibration import Observations

from .lidar import A1Model
from .rig_errors import PerturbedRig
from .scene import Scene
from .sweep import INTERLACED, sweep_sequence

PLANAR_MIN_DEG = 27.0  # planar samples kept from here on (beyond the mirror's 25° and its edge)
PLANAR_MAX_DEG = 75.0


def scan_window(scene: Scene, seed: int = 0, *, alpha_min_deg: int = 0, alpha_max_deg: int = 20,
                beta_half_deg: float = 20.0, sweeps: int = 3, rotations: int = 1,
                order: int = INTERLACED, rig_seed: int | None = None) -> Observations:
    """Observations of `sweeps` sweeps over α = alpha_min … alpha_max (1° steps). `rig_seed`
    (default `seed`) draws the rig's fixed errors: the same for every station of one robot."""
    rng_lidar, rng_servo, rng_phase = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3)
    )
    if rig_seed is not None:
        rng_servo = np.random.default_rng(np.random.SeedSequence(rig_seed).spawn(3)[1])
    rig = None if scene.rig_errors is None else PerturbedRig(scene.rig_errors, rng_servo)
    lidar = A1Model(scene.lidar, rng_lidar, rig)
    spec = scene.lidar
    per_rotation = spec.sample_rate_hz / spec.rotation_hz
    positions = [
        alpha_min_deg + i for i, _ in sweep_sequence(alpha_max_deg - alpha_min_deg + 1, order)
    ]
    pose = scene.robot.start
    # (position, direction of the move there) for every slice, in sweep order; the rotations of
    # one pair are measured in one vectorised cast (the order of slices matters only through
    # the direction, and the robot is parked).
    visits, last, direction = [], None, 0
    for _ in range(sweeps):
        for alpha_cmd in positions:
            if last is not None and alpha_cmd != last:
                direction = 1 if alpha_cmd > last else -1
            last = alpha_cmd
            visits.append((alpha_cmd, direction))
    pairs, counts = np.unique(np.array(visits), axis=0, return_counts=True)
    cols: dict[str, list] = {k: [] for k in ("alpha", "direction", "beta", "distance", "quality")}
    planar_beta, planar_distance = [], []
    n_rot = int(per_rotation)
    for (alpha_cmd, direction), count in zip(pairs.tolist(), counts.tolist(), strict=False):
        true_deg = (
            alpha_cmd if rig is None else float(rig.true_alpha_deg(alpha_cmd, alpha_cmd, direction))
        )
        phases = rng_phase.random(count * rotations)
        angles = ((phases[:, None] + np.arange(n_rot)) * (360.0 / per_rotation)).ravel()
        angles = np.remainder(angles + spec.azimuth_deg, 360.0)
        path, cos_inc = lidar.cast(angles, math.radians(true_deg), scene, scene.mount, pose)
        distance_q2, quality = lidar.measure(path, cos_inc)
        reported = angles + spec.angle_jitter_deg * rng_phase.standard_normal(angles.size)
        beta_deg = np.remainder(reported - spec.azimuth_deg + 180.0, 360.0) - 180.0
        beta_deg = np.round(beta_deg * 8.0) / 8.0  # the wire's 1/8° offsets
        distance_m = np.floor((distance_q2.astype(np.int64) + 2) / 4) / 1000.0
        ok = distance_m > 0
        window = ok & (np.abs(beta_deg) <= beta_half_deg)
        planar = ok & (np.abs(beta_deg) >= PLANAR_MIN_DEG) & (np.abs(beta_deg) <= PLANAR_MAX_DEG)
        k = int(window.sum())
        cols["alpha"].append(np.full(k, math.radians(alpha_cmd)))
        cols["direction"].append(np.full(k, direction, dtype=np.int8))
        cols["beta"].append(np.radians(beta_deg[window]))
        cols["distance"].append(distance_m[window])
        cols["quality"].append(quality[window].astype(np.uint8))
        planar_beta.append(np.radians(beta_deg[planar]))
        planar_distance.append(distance_m[planar])
    return Observations(
        alpha=np.concatenate(cols["alpha"]),
        direction=np.concatenate(cols["direction"]),
        beta=np.concatenate(cols["beta"]),
        distance=np.concatenate(cols["distance"]),
        quality=np.concatenate(cols["quality"]),
        planar_beta=np.concatenate(planar_beta),
        planar_distance=np.concatenate(planar_distance),
    )
