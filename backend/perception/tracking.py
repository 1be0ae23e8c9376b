"""Obstacle tracks between updates: stable ids for the clusters of successive updates.

A cluster keeps the id of the track whose footprint box (odometry frame) is nearest to its own,
if that gap is within ``match_distance_m`` (:meth:`Tracker.match`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from backend.perception._arrays import _ALL
from backend.perception.params import PerceptionParams

_TRACK_FIELDS = ("ids", "centroid", "lo", "hi", "first_seen", "last_update")


@dataclass
class _Tracks:
    """Obstacle tracks between updates, all arrays of the same length (odometry frame)."""

    ids: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    centroid: np.ndarray = field(default_factory=lambda: np.empty((0, 2), np.float64))
    lo: np.ndarray = field(default_factory=lambda: np.empty((0, 2), np.float64))  # footprint box
    hi: np.ndarray = field(default_factory=lambda: np.empty((0, 2), np.float64))
    first_seen: np.ndarray = field(default_factory=lambda: np.empty(0, np.float64))
    last_update: np.ndarray = field(default_factory=lambda: np.empty(0, np.float64))

    def select(self, mask: np.ndarray) -> _Tracks:
        return _Tracks(*(getattr(self, f)[mask] for f in _TRACK_FIELDS))

    @staticmethod
    def concatenate(a: _Tracks, b: _Tracks) -> _Tracks:
        if len(b.ids) == 0:
            return a
        return _Tracks(*(np.concatenate((getattr(a, f), getattr(b, f))) for f in _TRACK_FIELDS))


def _footprints_to_odom(centroid, lo, hi, pose):
    """Robot-frame centroids and boxes → odometry-frame xy centroids (K, 2) and the xy boxes
    (K, 2) each bounding the turned boxes' corners."""
    x0, y0, heading = pose
    c, s = math.cos(heading), math.sin(heading)
    rot_t = np.array([[c, s], [-s, c]])  # the rotation, transposed
    shift = np.array([x0, y0], np.float64)
    centroid_odom = np.asarray(centroid, np.float64).reshape(-1, 3)[:, :2] @ rot_t + shift
    lo2, hi2 = (
        np.asarray(lo, np.float64).reshape(-1, 3)[:, :2],
        np.asarray(hi, np.float64).reshape(-1, 3)[:, :2],
    )
    corners = np.empty((len(lo2), 4, 2))  # (K, 4, 2): lo, (hi x, lo y), hi, (lo x, hi y)
    corners[:, 0] = lo2
    corners[:, 1, 0], corners[:, 1, 1] = hi2[:, 0], lo2[:, 1]
    corners[:, 2] = hi2
    corners[:, 3, 0], corners[:, 3, 1] = lo2[:, 0], hi2[:, 1]
    corners = corners @ rot_t + shift
    return centroid_odom, corners.min(axis=1), corners.max(axis=1)


class Tracker:
    """The tracks of one :class:`~backend.perception.Perception` and the next free id (ids are
    never reused, not even after :meth:`reset`)."""

    def __init__(self) -> None:
        self.tracks = _Tracks()
        self.next_id = 1

    def reset(self) -> None:
        """Forget all tracks."""
        self.tracks = _Tracks()

    def match(
        self,
        centroid_robot: np.ndarray,
        lo_robot: np.ndarray,
        hi_robot: np.ndarray,
        pose,
        now: float,
        params: PerceptionParams,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Ids for this update's clusters: each takes the unclaimed track whose footprint box
        (odometry frame) is nearest to its own — 0 when they overlap, so a wall keeps its id
        while more of it comes into view — if that is within ``match_distance_m``; centroid
        distance breaks ties.  Greedy over the pairs within that distance, nearest first
        (equal costs: cluster order, then track order).
        """
        self.expire(now, params)
        centroid, lo, hi = _footprints_to_odom(centroid_robot, lo_robot, hi_robot, pose)
        tracks = self.tracks
        n_new, n_tracks = len(centroid), len(tracks.ids)
        ids = np.zeros(n_new, np.int64)
        first_seen = np.full(n_new, float(now))
        claimed = None
        md = params.match_distance_m
        if n_new and n_tracks and md >= 0:  # (a gap is never negative)
            rows, cols, gap, ordered = _close_pairs(lo, hi, tracks.lo, tracks.hi, md)
            if len(rows):
                dx = centroid[:, 0][rows] - tracks.centroid[:, 0][cols]  # 1-D gathers
                dy = centroid[:, 1][rows] - tracks.centroid[:, 1][cols]
                cost = gap + 1e-3 * np.sqrt(dx * dx + dy * dy)
                won_r, won_c = _greedy_match(rows, cols, cost, n_new, n_tracks, ordered)
                ids[won_r] = tracks.ids[won_c]
                first_seen[won_r] = tracks.first_seen[won_c]
                claimed = np.zeros(n_tracks, bool)
                claimed[won_c] = True
        fresh = (ids == 0).nonzero()[0]
        if len(fresh):
            ids[fresh] = np.arange(self.next_id, self.next_id + len(fresh))
            self.next_id += len(fresh)
        # Tracks now: this update's clusters, plus unclaimed old tracks not yet expired.
        current = _Tracks(ids, centroid, lo, hi, first_seen, np.full(n_new, float(now)))
        self.tracks = _Tracks.concatenate(
            current, tracks if claimed is None else tracks.select(~claimed)
        )
        return ids, first_seen

    def expire(self, now: float, params: PerceptionParams) -> None:
        """Forget the tracks unseen for ``forget_after_s``."""
        alive = self.tracks.last_update >= now - params.forget_after_s
        if not _ALL(alive):
            self.tracks = self.tracks.select(alive)


_GREEDY_LOOP_PAIRS = 64  # up to this many candidate pairs, a plain loop is quicker
_MATRIX_PAIRS = 1 << 15  # up to this many cluster × track pairs, screen them all at once
_SCREEN_MARGIN = 1e-6  # m: boxes are widened this much more than the exact test needs
_MIN_CELL_M = 0.25  # the screening grid's cell: at least this, and twice match_distance_m


Columns = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""Boxes as four 1-D columns: low x, low y, high x, high y (1-D gathers: 2-D fancy indexing
``a[rows, 0]`` measured ≈ 17× slower than ``column[rows]`` on this NumPy build)."""


def _columns(lo: np.ndarray, hi: np.ndarray) -> Columns:
    return lo[:, 0].copy(), lo[:, 1].copy(), hi[:, 0].copy(), hi[:, 1].copy()


def _cell_ranges(box: Columns, grow: float, cell: float) -> Columns:
    """First x, first y, last x, last y grid cell (int64) each box widened by ``grow`` on
    every side touches."""
    return tuple(  # type: ignore[return-value]
        np.floor((v + d) / cell).astype(np.int64)
        for v, d in zip(box, (-grow, -grow, grow, grow), strict=True)
    )


def _cells(ranges: Columns) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(box, cell x, cell y) of every grid cell each box of :func:`_cell_ranges` touches."""
    first_x, first_y, last_x, last_y = ranges
    nx = last_x - first_x + 1
    box = np.repeat(np.arange(len(nx)), nx)
    cx = np.arange(len(box)) - np.repeat(np.cumsum(nx) - nx, nx) + first_x[box]
    ny = (last_y - first_y + 1)[box]
    row = np.repeat(np.arange(len(box)), ny)  # one per (box, cell x)
    box = box[row]
    cy = np.arange(len(row)) - np.repeat(np.cumsum(ny) - ny, ny) + first_y[box]
    return box, cx[row], cy


def _close_pairs(
    lo: np.ndarray, hi: np.ndarray, track_lo: np.ndarray, track_hi: np.ndarray, md: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """(cluster, track, gap, ordered) of the box pairs (K, 2) whose gap is within ``md``;
    ``ordered``: they come in cluster, then track order (small sets)."""
    c, t = _columns(lo, hi), _columns(track_lo, track_hi)
    ordered = len(lo) * len(track_lo) <= _MATRIX_PAIRS
    if ordered:
        rows, cols, gx = _screen_matrix(c, t, md)
    else:
        rows, cols = _screen_grid(c, t, md)
        gx = np.maximum(c[0][rows] - t[2][cols], t[0][cols] - c[2][rows])
    gy = np.maximum(c[1][rows] - t[3][cols], t[1][cols] - c[3][rows])
    np.maximum(gx, 0.0, out=gx)
    np.maximum(gy, 0.0, out=gy)
    gx *= gx
    gy *= gy
    gx += gy
    gap = np.sqrt(gx, out=gx)
    close = (gap <= md).nonzero()[0]
    return rows[close], cols[close], gap[close], ordered


def _screen_matrix(c: Columns, t: Columns, md: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Candidate pairs (cluster, track) for :func:`_close_pairs` and their gap in x: that
    gap alone screens every pair at once (few calls: quickest for small sets)."""
    gx = np.subtract.outer(c[0], t[2])
    np.maximum(gx, np.subtract.outer(-c[2], -t[0]), out=gx)  # t_lo - c_hi, exactly
    rows, cols = np.nonzero(gx <= md + _SCREEN_MARGIN)
    return rows, cols, gx.ravel()[rows * len(t[0]) + cols]


def _screen_grid(c: Columns, t: Columns, md: float) -> tuple[np.ndarray, np.ndarray]:
    """Candidate pairs (cluster, track) for :func:`_close_pairs`, for large sets.

    A grid screens the pairs instead of a cluster × track matrix: boxes widened by half of
    ``md`` that come within ``md`` of each other share a cell, so only boxes sharing one are
    candidates — each pair once, at the lowest cell both touch (no duplicates to sort out).
    """
    grow, cell = md / 2 + _SCREEN_MARGIN, max(_MIN_CELL_M, 2 * md)
    c_range, t_range = _cell_ranges(c, grow, cell), _cell_ranges(t, grow, cell)
    c_box, c_x, c_y = _cells(c_range)
    t_box, t_x, t_y = _cells(t_range)
    # Join on the cell: the tracks' cells sorted by key, each cluster cell's run of equals.
    span = int(max(c_y.max(), t_y.max())) - int(min(c_y.min(), t_y.min())) + 1
    c_key = c_x * span + c_y
    t_key = t_x * span + t_y
    order = np.argsort(t_key, kind="stable")
    t_sorted = t_key[order]
    start = np.searchsorted(t_sorted, c_key, "left")
    count = np.searchsorted(t_sorted, c_key, "right") - start
    at = np.repeat(np.arange(len(c_key)), count)
    rows = c_box[at]
    cols = t_box[order[np.arange(len(at)) - np.repeat(np.cumsum(count) - count, count) + start[at]]]
    # Keep a pair only at the lowest cell both boxes touch.
    first = c_x[at] == np.maximum(c_range[0][rows], t_range[0][cols])
    first &= c_y[at] == np.maximum(c_range[1][rows], t_range[1][cols])
    return rows[first], cols[first]


def _greedy_match(
    rows: np.ndarray,
    cols: np.ndarray,
    cost: np.ndarray,
    n_rows: int,
    n_cols: int,
    ordered: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """The pairs (rows, cols) a greedy matching takes: cheapest first (equal costs: lower
    row, then lower column first), each row and each column at most once.  ``ordered``: the
    pairs come in (row, column) order.

    In bulk: a pair that comes first both among its row's and among its column's remaining
    pairs is one the greedy loop takes (nothing before it competes for either end), so each
    round takes all such pairs and drops the pairs their rows and columns rule out.  A chain
    of pairs each undercutting the next takes a round a link, and a round costs as much as a
    plain loop over some 60 pairs: from ``_GREEDY_LOOP_PAIRS`` pairs left, the loop
    finishes.
    """
    # Pairs already in (row, column) order need only a stable sort by cost.
    order = cost.argsort(kind="stable") if ordered else np.lexsort((cols, rows, cost))
    r, c = rows[order], cols[order]
    taken_r, taken_c = [], []
    if len(r) > _GREEDY_LOOP_PAIRS:
        rank = np.arange(len(r))
        row_done = np.zeros(n_rows, bool)
        col_done = np.zeros(n_cols, bool)
        none = len(r)
        while len(r) > _GREEDY_LOOP_PAIRS:
            first_r = np.full(n_rows, none)
            np.minimum.at(first_r, r, rank)
            first_c = np.full(n_cols, none)
            np.minimum.at(first_c, c, rank)
            win = first_r[r] == rank
            win &= first_c[c] == rank
            wr, wc = r[win], c[win]
            taken_r.append(wr)
            taken_c.append(wc)
            row_done[wr] = True
            col_done[wc] = True
            left = ~row_done[r]
            left &= ~col_done[c]
            r, c, rank = r[left], c[left], rank[left]
    # The pairs left touch no row or column taken so far: the plain loop from scratch.
    free_r, free_c = [True] * n_rows, [True] * n_cols
    tail_r, tail_c = [], []
    for i, k in zip(r.tolist(), c.tolist(), strict=True):
        if free_r[i] and free_c[k]:
            free_r[i] = free_c[k] = False
            tail_r.append(i)
            tail_c.append(k)
    if not taken_r:
        return np.array(tail_r, np.intp), np.array(tail_c, np.intp)
    taken_r.append(np.array(tail_r, np.intp))
    taken_c.append(np.array(tail_c, np.intp))
    return np.concatenate(taken_r), np.concatenate(taken_c)
