"""What an update reports: :class:`PerceptionResult` with its :class:`Obstacle` s and
:class:`Corridor` (the :class:`~backend.perception.occupancy.Occupancy` grid has its own module)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from backend.perception.corridor import footprint_distance, path_clearance, spin_clear
from backend.perception.lazy import _LazyField
from backend.perception.occupancy import Occupancy
from backend.perception.params import PerceptionParams

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Obstacle:
    """One cluster of occupied voxels, in the robot frame of the update that reported it.

    first_seen: link time of the update that first reported this id; last_seen: capture time
    of its newest point.  in_corridor: some of its voxels lie inside the drive corridor.
    """

    id: int
    lo: Vec3
    hi: Vec3
    centroid: Vec3
    count: int
    first_seen: float
    last_seen: float
    in_corridor: bool


@dataclass(frozen=True)
class Corridor:
    """The footprint swept along the current motion: polygon (K, 2) float32, robot frame.

    ``turn_rad_per_m`` is the path's curvature (0 straight, + to the left); ``in_place``
    means the robot turns on the spot and the polygon is the disc its body sweeps.
    """

    polygon: np.ndarray
    z_min: float
    z_max: float
    length_m: float
    turn_rad_per_m: float = 0.0
    in_place: bool = False
    reverse: bool = False


@dataclass(frozen=True)
class PerceptionResult:
    """What one update saw.  Everything is in the robot frame at ``pose`` (odometry frame).

    ``blocking_xy`` (M, 2) float32: centres of the floor-plan columns holding an occupied voxel
    inside the corridor's height band — what the avoidance policy plans against, with
    ``params`` (the perception parameters, body grown by half a voxel: see
    :attr:`Perception.planning_params`).  ``newest_t`` tells how fresh the data behind it is.
    """

    # Stored values may be a _Deferred that _LazyField forces when read; to the type checker
    # these are plain fields (it would take the descriptor for a default).
    if TYPE_CHECKING:
        obstacles: tuple[Obstacle, ...]
    else:
        obstacles: tuple[Obstacle, ...] = _LazyField()
    corridor: Corridor
    clearance_m: float
    if TYPE_CHECKING:
        occupancy: Occupancy
    else:
        occupancy: Occupancy = _LazyField()
    t: float
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    blocking_xy: np.ndarray = field(default_factory=lambda: np.empty((0, 2), np.float32))
    params: PerceptionParams = field(default_factory=lambda: PerceptionParams())
    newest_t: float = -math.inf  # capture time of the newest point used (-inf: none)
    n_points: int = 0
    n_voxels: int = 0

    def obstacle(self, obstacle_id: int) -> Obstacle | None:
        return next((o for o in self.obstacles if o.id == obstacle_id), None)

    def path_clearance(self, curvature) -> np.ndarray:
        """Free travel (m) along forward arcs of each curvature (rad/m), against what this
        update saw; inf where the arc is clear for the look-ahead."""
        return path_clearance(self.blocking_xy, curvature, self.params)

    def spin_clear(self) -> bool:
        """True if the robot can turn on the spot without touching anything seen."""
        return spin_clear(self.blocking_xy, self.params)

    def nearest_m(self) -> float:
        """Distance (m) from the robot's footprint to the nearest occupied column seen in its
        height band, in any direction (inf: none) — the clearance a report states."""
        return footprint_distance(self.blocking_xy, self.params)

    def reverse_clearance(self) -> float:
        """Free travel (m) straight backwards (inf if clear for the look-ahead)."""
        behind = self.blocking_xy * np.array([-1.0, 1.0], np.float32)
        return float(path_clearance(behind, [0.0], self.params)[0])
