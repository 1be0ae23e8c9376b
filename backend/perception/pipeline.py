"""The update pipeline: :class:`Perception` (decay → robot frame → voxels → corridor verdict,
then clustering and tracking) and :func:`with_planar`."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import cast

import numpy as np

from backend.geometry import odom_to_robot
from backend.observers import Caller
from backend.perception._arrays import _ALL, _ANY, _rows_finite
from backend.perception.clustering import _cluster_voxels, _split_large_clusters
from backend.perception.corridor import _corridor_hits, corridor_polygon
from backend.perception.lazy import _Deferred, _Once, _value_of
from backend.perception.occupancy import Occupancy, _occupancy
from backend.perception.params import PerceptionParams
from backend.perception.results import Corridor, Obstacle, PerceptionResult
from backend.perception.tracking import Tracker
from backend.perception.voxels import _Columns, _Voxels
from backend.points import KIND_MIRRORED, KIND_PLANAR, PointSet


def with_planar(points: PointSet, planar_xyz, planar_t: float, sweep: int = 0) -> PointSet:
    """The store plus one planar rotation (odometry frame, z = LIDAR height) as KIND_PLANAR
    points, for sessions that keep the latest 360° scan apart from the 3D ring buffer."""
    xyz = np.asarray(planar_xyz, dtype=np.float32).reshape(-1, 3)
    n = len(xyz)
    if n == 0:
        return points
    return PointSet(
        np.concatenate((points.xyz, xyz)),
        np.concatenate((points.t, np.full(n, float(planar_t)))),
        np.concatenate((points.sweep, np.full(n, sweep, np.uint32))),
        np.concatenate((points.kind, np.full(n, KIND_PLANAR, np.uint8))),
    )


@dataclass(frozen=True)
class _Split:
    """The store of one update in the robot frame, split by height (see Perception._split)."""

    floor_xyz: np.ndarray  # (F, 3) float32: floor points in the processing square
    solid_xyz: np.ndarray  # (S, 3) float32: candidate obstacle points
    solid_t: np.ndarray  # (S,) float64: their capture times
    n_points: int  # points in the processing square
    newest_t: float  # capture time of the newest point kept by decay (-inf: none)


class Perception:
    """Rolling obstacle perception for one robot.  :meth:`update` is called by the session
    (one thread); results are immutable and can be handed to any thread."""

    def __init__(self, params: PerceptionParams | None = None):
        self.params = params or PerceptionParams()
        self._tracker = Tracker()
        self._lock = threading.Lock()
        self.listeners: Caller[[PerceptionResult]] = Caller()
        self.latest: PerceptionResult | None = None
        self._planning: tuple[PerceptionParams, PerceptionParams] | None = None
        self._last_corridor: tuple | None = None  # (params, motion key, Corridor)

    @property
    def _next_id(self) -> int:
        """The id the next new track gets."""
        return self._tracker.next_id

    def subscribe(self, fn: Callable[[PerceptionResult], object]) -> Callable[[], None]:
        """Call ``fn(result)`` after every update, on the updating thread (keep it quick);
        returns the function that unsubscribes it. A listener that raises is counted in
        ``listeners.failures`` and does not stop the update (backend.observers.Caller)."""
        return self.listeners.add(fn)

    def reset(self) -> None:
        """Forget all tracks (e.g. after the odometry frame was reset)."""
        with self._lock:
            self._tracker.reset()
            self.latest = None

    # -- the pipeline ------------------------------------------------------------------------
    def update(
        self, points_odom, pose, now: float, motion: tuple[float, float] = (0.0, 0.0), verdict=None
    ) -> PerceptionResult:
        """Process the store once.

        Args:
            points_odom: a :class:`~backend.points.PointSet` (odometry frame, with times,
                sweeps and kinds), or a bare (N, 3) array (no decay applied).
            pose: the robot's current (x, y, heading) in the odometry frame (m, m, rad).
            now: link-clock time of this update (s).
            motion: current (speed m/s, turn rate rad/s) — decides the corridor's shape.
            verdict: called with the result as soon as its corridor part (clearance,
                ``blocking_xy`` — all the arbiter reads) is known, before the clustering and
                tracking behind ``obstacles`` (≈ 70 % of an update) run; a thread reading
                ``obstacles`` meanwhile waits for them. They run before this returns, once
                per update, in order.
        """
        result, clustering = self._verdict(points_odom, pose, now, motion)
        if verdict is not None:
            verdict(result)
        clustering.value()  # the tracks are settled before the next update can start
        self.listeners.call(result)
        return result

    def _verdict(self, points_odom, pose, now: float, motion) -> tuple[PerceptionResult, _Once]:
        """The result with its corridor verdict, and the pending clustering behind its obstacles."""
        p = self.params
        with self._lock:
            x0, y0, heading = (float(v) for v in pose)
            split = self._split(points_odom, now, x0, y0, heading)
            voxels = _Voxels.build(split.solid_xyz, p)
            solid_xyz, solid_t = split.solid_xyz, split.solid_t
            if voxels.kept is not None:
                solid_xyz, solid_t = solid_xyz.compress(voxels.kept, axis=0), solid_t[voxels.kept]
            columns = _Columns.of(voxels, p)

            corridor = self._corridor(motion)
            planning = self.planning_params
            clearance, hit = _corridor_hits(columns.xy, corridor, planning)
            corridor_voxels = (
                columns.band_idx[hit[columns.of_band]] if len(hit) else columns.band_idx[:0]
            )

            def cluster():
                with self._lock:  # the tracks: one update's clustering at a time
                    return self._obstacles(voxels, solid_xyz, solid_t, corridor_voxels, pose, now)

            clustering = _Once(cluster)
            # The top view only feeds the display: built when first read (often never).
            occupancy = _Deferred(lambda: _occupancy(split.floor_xyz, voxels, columns.band, p))

            result = PerceptionResult(
                # _Deferred values, forced when first read (results._LazyField)
                obstacles=cast(
                    "tuple[Obstacle, ...]", _Deferred(lambda: _value_of(clustering.value()))
                ),
                corridor=corridor,
                clearance_m=clearance,
                occupancy=cast(Occupancy, occupancy),
                t=float(now),
                pose=(x0, y0, heading),
                blocking_xy=columns.xy,
                params=planning,
                newest_t=split.newest_t,
                n_points=split.n_points,
                n_voxels=len(voxels.keys),
            )
            self.latest = result
        return result, clustering

    def _split(self, points, now: float, x0: float, y0: float, heading: float) -> _Split:
        """Decay (points older than ``max_age_s``, mirrored points of old sweeps, non-finite
        points), the current robot frame, the processing square, and floor / solid / ceiling
        — as masks over the whole store, so each array is selected once."""
        p = self.params
        if not isinstance(points, PointSet):
            xyz = np.asarray(points, dtype=np.float32).reshape(-1, 3)
            if not np.isfinite(xyz).all():
                xyz = xyz.compress(_rows_finite(xyz), axis=0)
            t = np.full(len(xyz), now, np.float64)
            keep = None
            newest_t = float(now) if len(xyz) else -math.inf
        else:
            xyz, t = points.xyz, points.t
            if len(t) == 0:
                empty = np.empty((0, 3), np.float32)
                return _Split(empty, empty, np.empty(0, np.float64), 0, -math.inf)
            keep = t >= now - p.max_age_s
            all_finite = bool(np.isfinite(xyz).all())
            if not all_finite:
                keep &= _rows_finite(xyz)
            mirrored = points.kind == KIND_MIRRORED
            if _ANY(mirrored):
                newest = int(points.sweep.max(where=mirrored, initial=0))
                oldest_kept = newest - (p.keep_sweeps - 1)
                if oldest_kept > 0:
                    keep &= ~mirrored | (points.sweep >= oldest_kept)
            if _ALL(keep):
                keep = None
                newest_t = float(t.max())
            else:
                newest_t = float(t.max(where=keep, initial=-math.inf))
                if not all_finite:
                    # select first, so the frame change below meets no inf or nan
                    xyz, t, keep = xyz.compress(keep, axis=0), t[keep], None
        xyz = odom_to_robot(xyz, x0, y0, heading)
        x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
        ax, ay = np.abs(x), np.abs(y)
        near = (ax <= p.range_m) & (ay <= p.range_m)
        if keep is not None:
            near &= keep
        floor = z < p.floor_z_m
        solid = z >= p.floor_z_m
        solid &= z <= p.max_z_m
        solid &= near
        floor &= near
        if p.ignore_own_footprint:
            solid &= ~((ax <= p.robot_length_m / 2) & (ay <= p.robot_width_m / 2))  # _inside_body
        # (np.compress / np.take along axis 0: several times faster than xyz[mask] here)
        return _Split(
            xyz.compress(floor, axis=0),
            xyz.compress(solid, axis=0),
            t[solid],
            int(np.count_nonzero(near)),
            newest_t,
        )

    @property
    def planning_params(self) -> PerceptionParams:
        """The parameters with the body grown by half a voxel on every side, so distances
        computed from voxel *centres* are distances to the voxels' near faces."""
        p, cached = self.params, self._planning
        if cached is None or cached[0] is not p:
            half = p.voxel_m / 2
            cached = (
                p,
                replace(
                    p,
                    robot_length_m=p.robot_length_m + 2 * half,
                    side_margin_m=p.side_margin_m + half,
                ),
            )
            self._planning = cached
        return cached[1]

    def _corridor(self, motion) -> Corridor:
        speed, turn = float(motion[0]), float(motion[1])
        p = self.params
        in_place = abs(speed) < 1e-3 and abs(turn) > 1e-3
        reverse = speed < -1e-3
        curvature = 0.0 if abs(speed) < 1e-3 else turn / speed
        key = (curvature, in_place, reverse)
        cached = self._last_corridor
        if cached is not None and cached[0] is p and cached[1] == key:
            return cached[2]  # same motion as last time: the same (immutable) corridor
        z_lo, z_hi = p.corridor_z
        # Reversing is driving forward in the frame mirrored in x; the signed curvature
        # turn/speed already describes the path there (the turn centre stays at y = 1/κ).
        poly = corridor_polygon(curvature, p, in_place, reverse)
        poly.flags.writeable = False  # shared by the results of updates with this motion
        corridor = Corridor(
            poly, z_lo, z_hi, 0.0 if in_place else p.lookahead_m, curvature, in_place, reverse
        )
        self._last_corridor = (p, key, corridor)
        return corridor

    def _obstacles(
        self,
        voxels: _Voxels,
        xyz: np.ndarray,
        t: np.ndarray,
        corridor_voxels: np.ndarray,
        pose,
        now: float,
    ) -> tuple[Obstacle, ...] | _Deferred:
        p = self.params
        m = len(voxels.keys)
        if m == 0:
            self._tracker.expire(now, p)
            return ()
        voxel_label, n_clusters = _cluster_voxels(voxels.ijk, p.cluster_cell_voxels)
        tile = round(p.max_obstacle_extent_m / p.voxel_m)
        if p.max_obstacle_extent_m > 0 and tile >= 1:
            voxel_label, n_clusters = _split_large_clusters(
                voxel_label, n_clusters, voxels.ijk, tile
            )
        point_label = voxel_label[voxels.point_voxel]

        count = np.bincount(point_label, minlength=n_clusters)
        # A stable sort keeps each cluster's points in store order (so the sums below are
        # the same whatever the label's integer type); 16-bit labels sort by radix, O(N).
        order = (point_label.astype(np.int16) if n_clusters <= 1 << 15 else point_label).argsort(
            kind="stable"
        )
        starts = np.zeros(n_clusters, np.int64)
        np.cumsum(count[:-1], out=starts[1:])
        sorted_xyz = xyz.take(order, axis=0)
        lo = np.minimum.reduceat(sorted_xyz, starts, axis=0)
        hi = np.maximum.reduceat(sorted_xyz, starts, axis=0)
        centroid = np.add.reduceat(sorted_xyz.astype(np.float64), starts, axis=0) / count[:, None]
        last_t = np.maximum.reduceat(t.take(order), starts)
        in_corridor = np.zeros(n_clusters, bool)
        in_corridor[voxel_label[corridor_voxels]] = True

        keep = count >= p.min_obstacle_points
        if not _ALL(keep):
            kept = keep.nonzero()[0]
            lo, hi, centroid, last_t = lo[kept], hi[kept], centroid[kept], last_t[kept]
            count, in_corridor = count[kept], in_corridor[kept]
        ids, first_seen = self._tracker.match(centroid, lo, hi, pose, now, p)
        if last_t.dtype != np.float64:
            last_t = last_t.astype(np.float64)
        # The tracks (ids) are settled above; the Obstacle objects are built when the result's
        # obstacles are first read: one pass, Python scalars from tolist (the same values
        # float()/int() give).
        return _Deferred(
            lambda: tuple(
                map(
                    Obstacle,
                    ids.tolist(),
                    map(tuple, lo.tolist()),
                    map(tuple, hi.tolist()),
                    map(tuple, centroid.tolist()),
                    count.tolist(),
                    first_seen.tolist(),
                    last_t.tolist(),
                    in_corridor.tolist(),
                )
            )
        )
