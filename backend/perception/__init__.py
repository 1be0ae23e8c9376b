"""Obstacle perception: the rolling 3D point store → voxels → obstacles, corridor, clearance.

Data flow of one :meth:`Perception.update` (all vectorised NumPy, no per-point or per-voxel
Python loops; docs/perception-control.md has the figures and the tuning guide):

1. **Decay** — the session's :class:`~backend.points.PointBuffer` holds points in the odometry
   frame.  Points older than ``max_age_s`` and mirrored points from sweeps older than the
   newest ``keep_sweeps`` are dropped; what is left is the rolling 3D store.
2. **Robot frame** — the store is brought into the *current* robot frame with the latest pose
   (x forward, y left, z up, origin on the floor under the robot's centre), and cropped to a
   square of ``range_m`` around the robot (this bounds the grid and the work).
3. **Voxels** — points are binned into cubes of ``voxel_m``.  Points below ``floor_z_m`` are
   floor (drawn in the top view, never obstacles); points above ``max_z_m`` are ceiling.
   A voxel needs ``min_voxel_points`` points to count (a noise gate).
4. **Obstacles** — occupied voxels are grouped into cells of ``cluster_cell_voxels`` voxels
   on a side; voxels in touching cells (26-neighbourhood) are one obstacle: connected
   components by union-find (:func:`connected_components`) over neighbour pairs found by
   binary search in the sorted cell keys (:func:`neighbour_pairs`).  Each gets its bounds,
   centroid, point count and a stable id: clusters are matched to the previous update's
   tracks by the gap between their footprint boxes in the odometry frame (so an obstacle
   keeps its id while the robot drives past and while more of it comes into view).
5. **Corridor** — the robot's footprint (plus a margin) swept along its current motion, a
   straight band or an arc of the current turn rate, for ``lookahead_m``; over the height
   band ``floor_z_m`` … robot height + ``height_margin_m``.  Clearance is the distance the
   robot can travel along that path before its front meets an occupied voxel.  Overhangs
   count: a table top at 0.40 m is in the band of a 0.5 m robot with nothing on the floor.
6. **Occupancy** — a robot-frame top-view grid for the terminal (:class:`Occupancy`).

The unmirrored 360° planar scan is part of the same store: the session adds its latest rotation
(:func:`with_planar`, ``kind = KIND_PLANAR``, z = LIDAR height) to the ring buffer's mirrored
points, so walls and legs behind and beside the robot are obstacles too.

One module per concern: :mod:`~backend.perception.params`, :mod:`~backend.perception.results`,
:mod:`~backend.perception.lazy` (values computed on first use), :mod:`~backend.perception.voxels`,
:mod:`~backend.perception.clustering` (union-find), :mod:`~backend.perception.corridor`
(geometry the avoidance policy shares), :mod:`~backend.perception.tracking`,
:mod:`~backend.perception.occupancy` and :mod:`~backend.perception.pipeline` (the update).
This package re-exports their public names; import from ``backend.perception``.
"""

from __future__ import annotations

import sys
import types

from backend.perception import clustering as _clustering
from backend.perception import voxels as _voxels
from backend.perception.clustering import _unique_inverse as _unique_inverse
from backend.perception.clustering import (
    cluster_voxels,
    connected_components,
    half_neighbourhood,
    neighbour_pairs,
    split_large_clusters,
    voxel_keys,
)
from backend.perception.corridor import _travel as _travel
from backend.perception.corridor import (
    corridor_polygon,
    footprint_distance,
    path_clearance,
    path_travel,
    spin_clear,
)
from backend.perception.occupancy import (
    CELL_FLOOR,
    CELL_OBSTACLE,
    CELL_OVERHEAD,
    CELL_UNKNOWN,
    Occupancy,
)
from backend.perception.params import PerceptionParams
from backend.perception.pipeline import Perception, with_planar
from backend.perception.results import Corridor, Obstacle, PerceptionResult, Vec3
from backend.perception.voxels import _radix_argsort as _radix_argsort

__all__ = [
    "CELL_FLOOR",
    "CELL_OBSTACLE",
    "CELL_OVERHEAD",
    "CELL_UNKNOWN",
    "Corridor",
    "Obstacle",
    "Occupancy",
    "Perception",
    "PerceptionParams",
    "PerceptionResult",
    "Vec3",
    "cluster_voxels",
    "connected_components",
    "corridor_polygon",
    "footprint_distance",
    "half_neighbourhood",
    "neighbour_pairs",
    "path_clearance",
    "path_travel",
    "spin_clear",
    "split_large_clusters",
    "voxel_keys",
    "with_planar",
]

# The thresholds that pick a code path (tests set them on this package to run every path).
_KNOBS = {
    "_PAIR_BATCH": _clustering,
    "_DENSE_CELLS_PER_CELL": _clustering,
    "_RADIX_MIN_POINTS": _voxels,
    "_DENSE_MIN_POINTS": _voxels,
    "_DENSE_MAX_CELLS": _voxels,
}
_PAIR_BATCH = _clustering._PAIR_BATCH
_DENSE_CELLS_PER_CELL = _clustering._DENSE_CELLS_PER_CELL
_RADIX_MIN_POINTS = _voxels._RADIX_MIN_POINTS
_DENSE_MIN_POINTS = _voxels._DENSE_MIN_POINTS
_DENSE_MAX_CELLS = _voxels._DENSE_MAX_CELLS


class _Package(types.ModuleType):
    """Setting a threshold on the package sets it in the module that reads it."""

    def __setattr__(self, name: str, value: object) -> None:
        home = _KNOBS.get(name)
        if home is not None:
            setattr(home, name, value)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
