"""Binning the solid points into voxels (:class:`_Voxels`) and their floor-plan columns in the
corridor's height band (:class:`_Columns`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backend.perception._arrays import _ALL, _column_bounds
from backend.perception.clustering import _KEY_BITS, _unique_inverse, voxel_keys
from backend.perception.params import PerceptionParams

_RADIX_MIN_POINTS = 1_500  # from this many points, voxels are sorted by radix on a compact index …
_DENSE_MIN_POINTS = 20_000  # … and from this many counted on a dense grid, no sort at all …
_DENSE_MAX_CELLS = 4  # … if that grid has at most this many cells a point


@dataclass(frozen=True)
class _Voxels:
    """Occupied voxels of one update: sorted keys, index triples, and each point's voxel."""

    keys: np.ndarray  # (M,) int64, ascending
    ijk: np.ndarray  # (M, 3) int64
    point_voxel: np.ndarray  # (N,) index into keys for every point kept
    voxel_m: float
    kept: np.ndarray | None = None  # mask of the points kept (None: all)

    @classmethod
    def build(cls, xyz: np.ndarray, params: PerceptionParams) -> _Voxels:
        """Bin points into voxels.  Voxels under ``min_voxel_points`` drop out with their
        points (``point_voxel`` indexes the kept points only; ``kept`` says which)."""
        ijk = np.floor(xyz / np.float32(params.voxel_m)).astype(np.int64)
        n = len(ijk)
        if n == 0:
            return cls(
                np.empty(0, np.int64),
                np.empty((0, 3), np.int64),
                np.empty(0, np.intp),
                params.voxel_m,
            )
        grid = _compact_index(ijk) if n >= _RADIX_MIN_POINTS else None
        counts = None
        if grid is None:
            keys, inverse, first = _unique_inverse(voxel_keys(ijk))
            ijk_voxel = ijk.take(first, axis=0)
        else:
            lin, lo, dims = grid
            box = int(dims[0]) * int(dims[1]) * int(dims[2])
            if n >= _DENSE_MIN_POINTS and box <= _DENSE_MAX_CELLS * n:
                # Count on the dense grid: O(N), no sort.  Grid order is key order.
                counts = np.bincount(lin, minlength=box)
                occupied = counts.nonzero()[0]
                counts = counts[occupied]
                lut = np.empty(box, np.intp)
                lut[occupied] = np.arange(len(occupied))
                inverse = lut[lin]
                ijk_voxel = _unravel(occupied, lo, dims)
            else:
                order = _radix_argsort(lin, box)
                sorted_lin = lin[order]
                new = np.empty(n, bool)
                new[0] = True
                np.not_equal(sorted_lin[1:], sorted_lin[:-1], out=new[1:])
                inverse = np.empty(n, np.intp)
                inverse[order] = new.cumsum() - 1
                ijk_voxel = ijk.take(order[new], axis=0)
            keys = voxel_keys(ijk_voxel)
        kept = None
        if params.min_voxel_points > 1:
            if counts is None:
                counts = np.bincount(inverse, minlength=len(keys))
            enough = counts >= params.min_voxel_points
            if not _ALL(enough):
                kept = enough[inverse]
                inverse = (np.cumsum(enough) - 1)[inverse[kept]]
                keys, ijk_voxel = keys[enough], ijk_voxel.compress(enough, axis=0)
        return cls(keys, ijk_voxel, inverse, params.voxel_m, kept)

    @property
    def lo_z(self) -> np.ndarray:
        return self.ijk[:, 2] * self.voxel_m

    @property
    def hi_z(self) -> np.ndarray:
        return (self.ijk[:, 2] + 1) * self.voxel_m

    def centre_xy(self) -> np.ndarray:
        return ((self.ijk[:, :2] + 0.5) * self.voxel_m).astype(np.float32)


def _compact_index(ijk: np.ndarray):
    """(index of each voxel triple on the grid of their bounding box, the box's low corner,
    its dims), or None if the box has more than 2^32 cells.  Index order is key order."""
    lo, hi = _column_bounds(ijk)
    dims = hi - lo + 1
    ny, nz = int(dims[1]), int(dims[2])
    if int(dims[0]) * ny * nz > 1 << 32:
        return None
    lin = ijk[:, 0] - lo[0]
    lin *= ny * nz
    lin += (ijk[:, 1] - lo[1]) * nz
    lin += ijk[:, 2] - lo[2]
    return lin, lo, dims


def _unravel(index: np.ndarray, lo: np.ndarray, dims: np.ndarray) -> np.ndarray:
    """Voxel triples (M, 3) of :func:`_compact_index` indices."""
    plane, nz = int(dims[1] * dims[2]), int(dims[2])
    ijk = np.empty((len(index), 3), np.int64)
    np.floor_divide(index, plane, out=ijk[:, 0])
    rest = index - ijk[:, 0] * plane
    np.floor_divide(rest, nz, out=ijk[:, 1])
    np.subtract(rest, ijk[:, 1] * nz, out=ijk[:, 2])
    ijk += lo
    return ijk


def _radix_argsort(values: np.ndarray, bound: int) -> np.ndarray:
    """``np.argsort(values, kind="stable")`` of non-negative ints below ``bound`` ≤ 2^32, by
    16-bit digits: NumPy radix-sorts 16-bit keys (O(N)), several times faster here than its
    comparison sort of 64-bit keys."""
    order = np.argsort((values & 0xFFFF).astype(np.uint16), kind="stable")
    if bound > 1 << 16:
        high = (values >> 16).astype(np.uint16)
        order = order[np.argsort(high[order], kind="stable")]
    return order


@dataclass(frozen=True)
class _Columns:
    """The floor-plan columns of the voxels in the corridor's height band."""

    band: np.ndarray  # (M,) bool: voxel in the height band
    band_idx: np.ndarray  # (B,) indices of those voxels
    xy: np.ndarray  # (K, 2) float32 centres of their distinct columns, in (x, y) order
    of_band: np.ndarray  # (B,) column of each band voxel

    @classmethod
    def of(cls, voxels: _Voxels, params: PerceptionParams) -> _Columns:
        z_lo, z_hi = params.corridor_z
        band = voxels.hi_z > z_lo
        band &= voxels.lo_z < z_hi
        band_idx = band.nonzero()[0]
        b = len(band_idx)
        if b == 0:
            return cls(band, band_idx, np.empty((0, 2), np.float32), band_idx)
        # Keys sort by x, then y, then z: a column's voxels are neighbours in key order.
        column_key = voxels.keys[band_idx] >> _KEY_BITS
        new = np.empty(b, bool)
        new[0] = True
        np.not_equal(column_key[1:], column_key[:-1], out=new[1:])
        xy = ((voxels.ijk[:, :2].take(band_idx[new], axis=0) + 0.5) * voxels.voxel_m).astype(
            np.float32
        )
        of_band = new.cumsum()
        of_band -= 1
        return cls(band, band_idx, xy, of_band)
