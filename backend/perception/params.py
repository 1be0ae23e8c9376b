"""Perception parameters (:class:`PerceptionParams`)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class PerceptionParams:
    """Perception parameters; defaults fit the demo robot (0.35 × 0.30 × 0.5 m, LIDAR 0.15 m).

    Store and decay:
        max_age_s: points older than this are forgotten (s).  Must exceed a sweep's duration
            (2.8 s for the default 21 positions at 7.5 Hz) or the top of the window is lost;
            6 s holds two sweeps.  Longer memory sees more of the sparse 3D data but trusts
            odometry longer.
        keep_sweeps: mirrored points of the newest this-many sweeps are kept (the current,
            partial one counts); planar points decay by age only.
        range_m: half side of the square around the robot that is processed (m).
    Voxels:
        voxel_m: voxel edge (m); also the occupancy grid's resolution.
        floor_z_m: points below this height are floor (m) — raise it on a bumpy floor.
        max_z_m: points above this height are ignored (ceiling, lamps) (m).
        min_voxel_points: a voxel with fewer points is noise.
        min_obstacle_points: a cluster with fewer points is not reported as an obstacle
            (its voxels still block the corridor: safety first).
        cluster_cell_voxels: voxels are clustered on cells this many voxels on a side, and
            voxels in touching cells are one obstacle: 1 = the voxels themselves must touch;
            2 (default) bridges gaps of one voxel (up to three), which the sparse 3D data of an
            A1 needs (1.35° between samples is 6 cm at 2.5 m) — and is 10× cheaper than a
            reach-2 neighbourhood on the voxels.
        max_obstacle_extent_m: a cluster longer than this in x or y (a wall, or walls joined at
            a corner) is reported as a chain of boxes on a grid of this size, so the boxes stay
            tight around what they bound instead of one box the size of the room (0 = never
            split).  Smaller clusters (a table, a box) are never cut.
    Robot and corridor:
        robot_length_m, robot_width_m, robot_height_m: the body, centred on the robot origin.
        side_margin_m: added to each side of the footprint in the corridor (m).
        height_margin_m: added above the robot's height in the corridor (m).
        lookahead_m: corridor length beyond the robot's front (m).
        ignore_own_footprint: points inside the footprint are the robot's own rig (or a
            collision the body reports anyway) and are not obstacles.
    Tracking:
        match_distance_m: a cluster keeps a track's id if its footprint box comes within
            this of the track's last box (odometry frame, m; 0 = overlapping).
        forget_after_s: a track unseen for this long is forgotten; its id is never reused.
    """

    max_age_s: float = 6.0
    keep_sweeps: int = 2
    range_m: float = 4.0
    voxel_m: float = 0.05
    floor_z_m: float = 0.05
    max_z_m: float = 2.0
    min_voxel_points: int = 1
    min_obstacle_points: int = 3
    cluster_cell_voxels: int = 2
    max_obstacle_extent_m: float = 1.0
    robot_length_m: float = 0.35
    robot_width_m: float = 0.30
    robot_height_m: float = 0.50
    side_margin_m: float = 0.05
    height_margin_m: float = 0.05
    lookahead_m: float = 1.5
    ignore_own_footprint: bool = True
    match_distance_m: float = 0.15
    forget_after_s: float = 2.0

    def __post_init__(self):
        for name in (
            "max_age_s",
            "range_m",
            "voxel_m",
            "robot_length_m",
            "robot_width_m",
            "robot_height_m",
            "lookahead_m",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"PerceptionParams.{name} must be > 0, got {getattr(self, name)}")
        if self.max_obstacle_extent_m < 0:
            raise ValueError(
                "PerceptionParams.max_obstacle_extent_m must be >= 0, "
                f"got {self.max_obstacle_extent_m}"
            )
        if self.cluster_cell_voxels < 1:
            raise ValueError(
                f"PerceptionParams.cluster_cell_voxels must be >= 1, got {self.cluster_cell_voxels}"
            )
        if self.keep_sweeps < 1:
            raise ValueError(f"PerceptionParams.keep_sweeps must be >= 1, got {self.keep_sweeps}")
        if not self.floor_z_m < self.max_z_m:
            raise ValueError("PerceptionParams.floor_z_m must be below max_z_m")

    @property
    def half_width_m(self) -> float:
        """Half the corridor's width: half the body plus the side margin."""
        return self.robot_width_m / 2 + self.side_margin_m

    @property
    def front_m(self) -> float:
        """Distance from the robot origin to its front edge."""
        return self.robot_length_m / 2

    @property
    def corridor_z(self) -> tuple[float, float]:
        """Height band of the corridor: everything between floor and robot top + margin."""
        return self.floor_z_m, self.robot_height_m + self.height_margin_m

    @property
    def turn_radius_m(self) -> float:
        """Radius of the disc the body sweeps when it turns on the spot (half its diagonal)."""
        return math.hypot(self.robot_length_m / 2, self.robot_width_m / 2) + self.side_margin_m
