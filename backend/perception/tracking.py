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
        if n_new and n_tracks:
            # Gap between the boxes per axis (0 where they overlap), cluster × track; the gap
            # in x alone rules out most pairs (with a little slack for rounding: the exact
            # test on the full gap follows).
            md = params.match_distance_m
            gx = np.maximum(
                lo[:, None, 0] - tracks.hi[None, :, 0], tracks.lo[None, :, 0] - hi[:, None, 0]
            )
            rows, cols = np.nonzero(gx <= md * (1 + 1e-9) + 1e-12)
            gx = gx[rows, cols]
            gy = np.maximum(lo[rows, 1] - tracks.hi[cols, 1], tracks.lo[cols, 1] - hi[rows, 1])
            np.maximum(gx, 0.0, out=gx)
            np.maximum(gy, 0.0, out=gy)
            gx *= gx
            gy *= gy
            gx += gy
            gap = np.sqrt(gx, out=gx)
            close = (gap <= md).nonzero()[0]
            rows, cols, gap = rows[close], cols[close], gap[close]
            if len(rows):
                dx = centroid[rows, 0] - tracks.centroid[cols, 0]
                dy = centroid[rows, 1] - tracks.centroid[cols, 1]
                cost = gap + 1e-3 * np.sqrt(dx * dx + dy * dy)
                by_cost = cost.argsort(kind="stable")
                track_ids, track_first = tracks.ids.tolist(), tracks.first_seen.tolist()
                new_ids, new_first = ids.tolist(), first_seen.tolist()
                taken = [False] * n_tracks
                for r, k in zip(rows[by_cost].tolist(), cols[by_cost].tolist(), strict=True):
                    if new_ids[r] == 0 and not taken[k]:
                        new_ids[r] = track_ids[k]
                        new_first[r] = track_first[k]
                        taken[k] = True
                ids = np.array(new_ids, np.int64)
                first_seen = np.array(new_first, np.float64)
                claimed = np.array(taken, bool)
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
