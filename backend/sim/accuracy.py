"""The paper's accuracy experiment: known targets in front of the rig → accuracy over (β, α).

Targets: a flat wall straight ahead at a known distance D and, in front of it, a box whose
front face is at a known distance (both perpendicular to the robot's x axis). The robot is
parked, sweeps the scan window (backend/sim/window_scan.py) and reconstructs with a given
Mount (the nominal rig, or a calibrated one).

**Accuracy** (the paper's definition): accuracy = 1 − |measured − true| / true, where *true* is
the target's distance from the LIDAR along the robot's x axis (what a tape measure gives) and
*measured* is the x coordinate of the reconstructed points on it. Per cell of the window
(one mirror position α × a β bin of `BETA_BIN_DEG`) the measured distance is the mean of the
cell's points (the paper averages repeated measurements), and the relative error is averaged
over the targets seen in the cell: accuracy(cell) = 1 − |mean((x − D)/D)|. The **absolute
error** is per point, |x − D| in mm, reported as p50 and p95 (the A1's noise included).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from backend.calibration import Observations
from backend.geometry import Mount

from .scene import Scene, scene_from_dict
from .window_scan import scan_window

PAPER_ACCURACY = (0.96, 0.995)
"""The paper's reported measurement accuracy, worst (at the window's border) to best."""
BETA_BIN_DEG = 4.0
TARGET_GATE_M = 0.25   # a point further than this from every target's face is not counted
EDGE_MARGIN_M = 0.04   # points this close to the box's outline are not counted (edge hits)


@dataclass(frozen=True)
class Target:
    """A face perpendicular to the robot's x axis at `distance` (LIDAR frame, metres),
    spanning y in `y` and z in `z` (robot frame)."""

    name: str
    distance: float
    y: tuple[float, float] = (-math.inf, math.inf)
    z: tuple[float, float] = (-math.inf, math.inf)


def target_scene(
    wall_m: float,
    box_m: float | None = None,
    *,
    rig_errors=None,
    lidar_height: float = 0.15,
    box_size: tuple[float, float, float] = (0.4, 0.6, 0.5),
) -> tuple[Scene, list[Target]]:
    """A wall straight ahead at `wall_m` and optionally a box (depth, width, height) whose
    front face is at `box_m`: the scene and its targets."""
    walls = [{"name": "wall", "center": [wall_m + 0.05, 0.0], "size": [0.1, 12.0], "z": [0.0, 5.0]}]
    targets = [Target("wall", wall_m)]
    boxes = []
    if box_m is not None:
        depth, width, height = box_size
        boxes.append(
            {
                "name": "box",
                "center": [box_m + depth / 2, 0.0],
                "size": [depth, width],
                "z": [0.0, height],
            }
        )
        targets.insert(0, Target("box", box_m, (-width / 2, width / 2), (0.0, height)))
    data = {
        "name": f"targets {wall_m:g} m",
        "walls": walls,
        "boxes": boxes,
        "rig": {"height": lidar_height},
    }
    if rig_errors is not None:
        data["rig_errors"] = rig_errors
    return scene_from_dict(data), targets


def robot_points(mount: Mount, obs: Observations) -> np.ndarray:
    """Robot-frame points of mirrored observations (one reconstruction per α and direction)."""
    out = np.empty((len(obs), 3), np.float32)
    keys = np.stack((obs.alpha, obs.direction.astype(np.float64)), axis=1)
    for alpha, direction in np.unique(keys, axis=0):
        sel = (obs.alpha == alpha) & (obs.direction == direction)
        out[sel] = mount.points_from_samples(
            float(alpha),
            obs.beta[sel].astype(np.float32),
            obs.distance[sel].astype(np.float32),
            direction=int(direction),
        )
    return out


def assign(
    points: np.ndarray, targets: list[Target], lidar_x: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """(target index or −1, the target's true distance) for each point: the first target whose
    face the point lies on (within TARGET_GATE_M of its plane, inside its outline)."""
    index = np.full(len(points), -1)
    truth = np.full(len(points), np.nan)
    x = points[:, 0] - lidar_x
    for k, t in enumerate(targets):
        inside = (
            (points[:, 1] > t.y[0] + EDGE_MARGIN_M)
            & (points[:, 1] < t.y[1] - EDGE_MARGIN_M)
            & (points[:, 2] > t.z[0] + EDGE_MARGIN_M)
            & (points[:, 2] < t.z[1] - EDGE_MARGIN_M)
        )
        if math.isinf(t.y[0]):  # the wall: everything in front of it that no other target took
            inside = np.ones(len(points), bool)
        hit = (index < 0) & inside & (np.abs(x - t.distance) < TARGET_GATE_M)
        index[hit], truth[hit] = k, t.distance
    return index, truth


@dataclass
class AccuracyMap:
    """Accuracy over the window: `accuracy[i, j]` for mirror position `alpha_deg[i]` and β bin
    centred on `beta_deg[j]` (NaN: no point there); per-point absolute errors in mm."""

    alpha_deg: np.ndarray
    beta_deg: np.ndarray
    accuracy: np.ndarray
    abs_error_mm: np.ndarray
    points: int
    per_distance: dict = field(default_factory=dict)  # wall distance → worst accuracy

    @property
    def worst(self) -> float:
        return float(np.nanmin(self.accuracy))

    @property
    def best(self) -> float:
        return float(np.nanmax(self.accuracy))

    def error_mm(self, q: float) -> float:
        return float(np.percentile(self.abs_error_mm, q))

    def summary(self) -> dict:
        return {
            "worst": self.worst,
            "median": float(np.nanmedian(self.accuracy)),
            "best": self.best,
            "abs_error_mm_p50": self.error_mm(50),
            "abs_error_mm_p95": self.error_mm(95),
            "points": self.points,
            "per_distance": self.per_distance,
        }


def accuracy_map(
    mount_for: Callable[..., Mount] | Mount,
    *,
    wall_distances=(1.0, 2.0, 3.0),
    box_gap_m: float = 0.5,
    rig_errors="typical",
    seed: int = 0,
    sweeps: int = 4,
    alpha_max_deg: int = 20,
    beta_half_deg: float = 20.0,
) -> AccuracyMap:
    """Run the experiment at each wall distance (a box `box_gap_m` in front of each) and keep,
    per cell, the worst accuracy over the distances. `mount_for`: the Mount to reconstruct with
    (or a function scene → Mount). One rig (`seed`) for all distances."""
    n_beta = int(round(2 * beta_half_deg / BETA_BIN_DEG))
    edges = np.linspace(-beta_half_deg, beta_half_deg, n_beta + 1)
    alphas = np.arange(0, alpha_max_deg + 1)
    worst = np.full((alphas.size, n_beta), np.nan)
    errors, per_distance, total = [], {}, 0
    for k, wall in enumerate(wall_distances):
        scene, targets = target_scene(
            wall, wall - box_gap_m if box_gap_m else None, rig_errors=rig_errors
        )
        obs = scan_window(
            scene,
            seed=seed * 1000 + k,
            rig_seed=seed,
            sweeps=sweeps,
            alpha_max_deg=alpha_max_deg,
            beta_half_deg=beta_half_deg,
        )
        mount = (
            mount_for(scene)
            if callable(mount_for)
            else replace(mount_for, height=scene.mount.height)
        )
        points = robot_points(mount, obs)
        index, truth = assign(points, targets, mount.x)
        on = index >= 0
        rel = (points[on, 0] - mount.x - truth[on]) / truth[on]
        errors.append(np.abs(points[on, 0] - mount.x - truth[on]) * 1000)
        total += int(on.sum())
        i = np.rint(np.degrees(obs.alpha[on])).astype(int) - alphas[0]
        j = np.clip(np.digitize(np.degrees(obs.beta[on]), edges) - 1, 0, n_beta - 1)
        cell = i * n_beta + j
        count = np.bincount(cell, minlength=worst.size)
        mean_rel = np.bincount(cell, weights=rel, minlength=worst.size) / np.maximum(count, 1)
        acc = np.where(count > 0, 1.0 - np.abs(mean_rel), np.nan).reshape(worst.shape)
        per_distance[float(wall)] = float(np.nanmin(acc))
        worst = np.fmin(worst, acc)
    centres = (edges[:-1] + edges[1:]) / 2
    return AccuracyMap(
        alphas.astype(float), centres, worst, np.concatenate(errors), total, per_distance
    )


CALIBRATION_STATIONS_M = (0.8, 2.5)
"""Where the calibration parks the robot in front of its wall (two distances: see
backend/calibration.py)."""


def calibration_data(
    rig_errors="typical",
    seed: int = 0,
    stations=CALIBRATION_STATIONS_M,
    sweeps: int = 2,
    alpha_max_deg: int = 30,
) -> list[Observations]:
    """The calibration scans of one rig: a wall alone, the robot parked at each station."""
    return [
        scan_window(
            target_scene(d, rig_errors=rig_errors)[0],
            seed=seed * 1000 + 500 + k,
            rig_seed=seed,
            sweeps=sweeps,
            alpha_max_deg=alpha_max_deg,
        )
        for k, d in enumerate(stations)
    ]


def experiment(
    seed: int = 0, *, rig_errors="typical", sweeps: int = 12, wall_distances=(1.0, 2.0, 3.0)
) -> dict:
    """The whole experiment for one rig: accuracy before calibration, the calibration, accuracy
    after. Returns {"before": AccuracyMap, "after": AccuracyMap, "calibration": Calibration}."""
    from backend.calibration import calibrate

    before = accuracy_map(
        Mount(), rig_errors=rig_errors, seed=seed, sweeps=sweeps, wall_distances=wall_distances
    )
    cal = calibrate(calibration_data(rig_errors, seed), Mount())
    after = accuracy_map(
        cal.mount, rig_errors=rig_errors, seed=seed, sweeps=sweeps, wall_distances=wall_distances
    )
    return {"before": before, "after": after, "calibration": cal}
