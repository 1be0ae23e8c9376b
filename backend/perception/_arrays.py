"""Small NumPy helpers the perception modules share (1-D reductions without wrappers)."""

from __future__ import annotations

import numpy as np

_ALL, _ANY = np.logical_and.reduce, np.logical_or.reduce  # 1-D: no Python-level wrapper
_INT64_MAX, _INT64_MIN = int(np.iinfo(np.int64).max), int(np.iinfo(np.int64).min)


def _column_bounds(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) of each column of a 2-D array: one 1-D reduction a column, which is many
    times faster than ``a.min(axis=0)`` over rows of 2 or 3."""
    return (
        np.array([a[:, k].min() for k in range(a.shape[1])]),
        np.array([a[:, k].max() for k in range(a.shape[1])]),
    )


def _rows_finite(xyz: np.ndarray) -> np.ndarray:
    """Mask of the rows of an (N, 3) array that are finite (columns, not ``all(axis=1)``)."""
    finite = np.isfinite(xyz[:, 0])
    finite &= np.isfinite(xyz[:, 1])
    finite &= np.isfinite(xyz[:, 2])
    return finite
