"""Accumulated points to a file other tools open: PLY (binary little-endian) or NumPy .npy.

PLY holds one `vertex` element per point, odometry frame:

    x y z   float32, metres
    t       float64, capture time on the link clock, seconds
    sweep   uint32, the sweep counter the point came in

The link's samples carry no return strength (the robot sends distance and angle only), so
there is no quality property. `.npy` keeps the old --points output: the (N, 3) float32 xyz.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from backend.points import PointSet

FORMATS = (".ply", ".npy")
PLY_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("t", "<f8"), ("sweep", "<u4")])
_PLY_TYPES = {"<f4": "float", "<f8": "double", "<u4": "uint"}


def points_format(path: str | Path) -> str:
    """The format a path's suffix names: '.ply', or '.npy' (also for no/any other suffix,
    which np.save gives .npy — the old behaviour)."""
    return ".ply" if Path(path).suffix.lower() == ".ply" else ".npy"


def write_ply(path: str | Path, points: PointSet) -> None:
    n = len(points)
    rows = np.empty(n, PLY_DTYPE)
    rows["x"], rows["y"], rows["z"] = points.xyz[:, 0], points.xyz[:, 1], points.xyz[:, 2]
    rows["t"], rows["sweep"] = points.t, points.sweep
    header = [
        "ply",
        "format binary_little_endian 1.0",
        "comment mirrorscan points, odometry frame, metres",
        f"element vertex {n}",
    ]
    header += [
        f"property {_PLY_TYPES[PLY_DTYPE[name].str]} {name}" for name in PLY_DTYPE.names or ()
    ]
    header.append("end_header")
    with open(path, "wb") as f:
        f.write(("\n".join(header) + "\n").encode("ascii"))
        f.write(rows.tobytes())


def save_points(path: str | Path, points: PointSet) -> None:
    """Write `points` in the format the suffix names (OSError if it cannot be written)."""
    if points_format(path) == ".ply":
        write_ply(path, points)
    else:
        np.save(path, points.xyz)
