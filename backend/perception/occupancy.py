"""The top-view occupancy grid the terminal draws (:class:`Occupancy`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from backend.perception._arrays import _ALL
from backend.perception.params import PerceptionParams

if TYPE_CHECKING:
    from backend.perception.voxels import _Voxels

# Occupancy cell values (Occupancy.grid).
CELL_UNKNOWN = 0
"""Nothing measured in this column."""
CELL_FLOOR = 1
"""Only floor measured: seen and free."""
CELL_OBSTACLE = 2
"""Occupied inside the robot's height band: the robot cannot pass."""
CELL_OVERHEAD = 3
"""Occupied only above the robot's height band: passable (e.g. a high shelf)."""


@dataclass(frozen=True)
class Occupancy:
    """Top-view grid in the robot frame: ``grid[iy, ix]`` covers x ∈ origin_x + ix·res … .

    Cell values: :data:`CELL_UNKNOWN`, :data:`CELL_FLOOR`, :data:`CELL_OBSTACLE`,
    :data:`CELL_OVERHEAD`.
    """

    grid: np.ndarray  # (ny, nx) uint8
    origin_xy: tuple[float, float]
    resolution_m: float

    def cell_of(self, x: float, y: float) -> tuple[int, int] | None:
        """(iy, ix) of a robot-frame point, or None outside the grid."""
        ix = int(math.floor((x - self.origin_xy[0]) / self.resolution_m))
        iy = int(math.floor((y - self.origin_xy[1]) / self.resolution_m))
        ny, nx = self.grid.shape
        return (iy, ix) if 0 <= ix < nx and 0 <= iy < ny else None


_GRIDS: dict[tuple[float, float], tuple[int, int]] = {}


def _occupancy(
    floor_xyz: np.ndarray, voxels: _Voxels, in_band: np.ndarray, params: PerceptionParams
) -> Occupancy:
    """Top view: floor, overhead-only and blocking columns (blocking wins)."""
    res = params.voxel_m
    first, n = _GRIDS.get((params.range_m, res)) or _GRIDS.setdefault(
        (params.range_m, res),
        (
            int(math.floor(-params.range_m / res)),
            int(math.ceil(params.range_m / res)) - int(math.floor(-params.range_m / res)) + 1,
        ),
    )
    grid = np.zeros((n, n), np.uint8)
    flat = grid.reshape(-1)
    if len(floor_xyz):
        f = np.floor(floor_xyz[:, :2] / np.float32(res)).astype(np.int64)
        f -= first
        ok = (f[:, 0] >= 0) & (f[:, 0] < n) & (f[:, 1] >= 0) & (f[:, 1] < n)
        cell = f[:, 1] * n + f[:, 0]
        flat[cell if _ALL(ok) else cell[ok]] = CELL_FLOOR
    if len(voxels.keys):
        ij = voxels.ijk[:, :2] - first
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < n) & (ij[:, 1] >= 0) & (ij[:, 1] < n)
        cell = ij[:, 1] * n + ij[:, 0]
        flat[cell[ok & ~in_band]] = CELL_OVERHEAD
        flat[cell[ok & in_band]] = CELL_OBSTACLE
    return Occupancy(grid, (first * res, first * res), res)
