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
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field, replace

import numpy as np

from backend.geometry import odom_to_robot
from backend.points import KIND_MIRRORED, KIND_PLANAR, PointSet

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
        for name in ("max_age_s", "range_m", "voxel_m", "robot_length_m", "robot_width_m",
                     "robot_height_m", "lookahead_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PerceptionParams.{name} must be > 0, got {getattr(self, name)}")
        if self.max_obstacle_extent_m < 0:
            raise ValueError(f"PerceptionParams.max_obstacle_extent_m must be >= 0, got {self.max_obstacle_extent_m}")
        if self.cluster_cell_voxels < 1:
            raise ValueError(f"PerceptionParams.cluster_cell_voxels must be >= 1, got {self.cluster_cell_voxels}")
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


# ---------------------------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------------------------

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


class _Deferred:
    """A value computed on first use (then kept): what :class:`_LazyField` stores until then.

    Two threads forcing it at once may both compute it; the first stored wins and both get
    that one object (the computation is pure, so the values are the same anyway)."""

    __slots__ = ("_build", "_value")
    _UNSET = object()

    def __init__(self, build):
        self._build = build
        self._value = _Deferred._UNSET

    def value(self):
        value = self._value
        if value is _Deferred._UNSET:
            value = self._build()
            if self._value is _Deferred._UNSET:
                self._value = value
                self._build = None  # drop the inputs it kept alive
            value = self._value
        return value

    def __reduce__(self):  # pickled / deep-copied as the value itself
        return _forced, (self.value(),)


def _forced(value):
    return value


def _value_of(obstacles):
    """`_obstacles` returns () or a _Deferred of the Obstacle tuple."""
    return obstacles.value() if type(obstacles) is _Deferred else obstacles


class _Once:
    """A computation with side effects (the track update) that runs exactly once, by
    whichever thread asks first; others wait for it and get the same value."""

    __slots__ = ("_build", "_value", "_lock")

    def __init__(self, build):
        self._build = build
        self._value = _Deferred._UNSET
        self._lock = threading.Lock()

    def value(self):
        if self._value is _Deferred._UNSET:
            with self._lock:
                if self._value is _Deferred._UNSET:
                    self._value = self._build()
                    self._build = None
        return self._value


class _LazyField:
    """A dataclass field (no default) whose stored value may be a :class:`_Deferred`: reading
    the attribute forces it once and replaces it by the value, so readers only ever see the
    value (type, equality, repr, ``dataclasses.replace`` as before)."""

    def __set_name__(self, owner, name):
        self._name = name

    def __get__(self, obj, owner=None):
        if obj is None:
            raise AttributeError(self._name)  # dataclass: the field has no default
        value = obj.__dict__[self._name]
        if type(value) is _Deferred:
            value = value.value()
            obj.__dict__[self._name] = value
        return value

    def __set__(self, obj, value):  # only via the dataclass __init__ (object.__setattr__)
        obj.__dict__[self._name] = value


@dataclass(frozen=True)
class PerceptionResult:
    """What one update saw.  Everything is in the robot frame at ``pose`` (odometry frame).

    ``blocking_xy`` (M, 2) float32: centres of the floor-plan columns holding an occupied voxel
    inside the corridor's height band — what the avoidance policy plans against, with
    ``params`` (the perception parameters, body grown by half a voxel: see
    :attr:`Perception.planning_params`).  ``newest_t`` tells how fresh the data behind it is.
    """

    obstacles: tuple[Obstacle, ...] = _LazyField()
    corridor: Corridor
    clearance_m: float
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


# ---------------------------------------------------------------------------------------------
# Connected components of voxels
# ---------------------------------------------------------------------------------------------

def half_neighbourhood(reach: int) -> np.ndarray:
    """Offsets (K, 3) to the voxels within Chebyshev distance ``reach``, one of each ± pair
    (the other half is the same pairs seen from the other side): 13 for reach 1 (the
    26-neighbourhood), 62 for reach 2."""
    r = range(-reach, reach + 1)
    return np.array([(dx, dy, dz) for dx in r for dy in r for dz in r if (dx, dy, dz) > (0, 0, 0)],
                    dtype=np.int64)

_KEY_BITS = 21  # per axis: voxel indices in ±2^20 (±52 km at 5 cm)
_KEY_OFFSET = 1 << (_KEY_BITS - 1)
_PAIR_BATCH = 2_000_000  # neighbour queries searched in one call (16 MB of keys)


def voxel_keys(ijk: np.ndarray) -> np.ndarray:
    """One int64 per voxel index triple (N, 3); sorting keys sorts by x, then y, then z."""
    v = ijk.astype(np.int64, copy=False) + _KEY_OFFSET
    return (v[:, 0] << (2 * _KEY_BITS)) | (v[:, 1] << _KEY_BITS) | v[:, 2]


_DELTAS: dict[int, np.ndarray] = {}


def _neighbour_deltas(reach: int) -> np.ndarray:
    """Key offsets of :func:`half_neighbourhood` (computed once per reach)."""
    deltas = _DELTAS.get(reach)
    if deltas is None:
        deltas = voxel_keys(half_neighbourhood(reach)) - voxel_keys(np.zeros((1, 3), np.int64))
        deltas.flags.writeable = False
        _DELTAS[reach] = deltas
    return deltas


def _unique_inverse(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sorted distinct keys, index of each key's distinct value, one member of each): what
    ``np.unique(keys, return_inverse=True)`` gives, from one argsort and a diff (fewer calls)."""
    n = len(keys)
    order = keys.argsort()
    sorted_keys = keys[order]
    new = np.empty(n, bool)
    new[:1] = True
    np.not_equal(sorted_keys[1:], sorted_keys[:-1], out=new[1:])
    first = new.nonzero()[0]
    inverse = np.empty(n, np.intp)
    inverse[order] = new.cumsum() - 1
    return sorted_keys[first], inverse, order[first]


def neighbour_pairs(sorted_keys: np.ndarray, reach: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (a, b) of voxels within Chebyshev distance ``reach``, each pair once.

    ``sorted_keys`` are the voxels' :func:`voxel_keys` in ascending order.  One binary search
    per neighbour offset: 13 (reach 1: touching, the 26-neighbourhood) or 62 (reach 2: one
    empty voxel may lie between) × O(M log M).
    """
    m = len(sorted_keys)
    if m < 2:
        empty = np.empty(0, np.int64)
        return empty, empty
    # The key is linear in the indices, so a neighbour's key is key + a constant per offset.
    deltas = _neighbour_deltas(reach)
    if m * len(deltas) <= _PAIR_BATCH:
        # Small sets: every offset in one search (per-call overhead dominates there).
        wanted = (sorted_keys[None, :] + deltas[:, None]).ravel()
        pos = np.searchsorted(sorted_keys, wanted)
        np.minimum(pos, m - 1, out=pos)
        found = (sorted_keys[pos] == wanted).nonzero()[0]
        return found % m, pos[found]
    firsts, seconds = [], []
    for delta in deltas:  # large sets: one search per offset keeps memory flat
        wanted = sorted_keys + delta  # sorted, like the keys: cache-friendly searches
        pos = np.minimum(np.searchsorted(sorted_keys, wanted), m - 1)
        found = sorted_keys[pos] == wanted
        firsts.append(np.flatnonzero(found))
        seconds.append(pos[found])
    return np.concatenate(firsts), np.concatenate(seconds)


def cluster_voxels(ijk: np.ndarray, cell_voxels: int = 1) -> np.ndarray:
    """Obstacle label (0 … C−1) of each voxel (M, 3): voxels in touching cells of
    ``cell_voxels`` voxels on a side share a label."""
    return _cluster_voxels(ijk, cell_voxels)[0]


def _cluster_voxels(ijk: np.ndarray, cell_voxels: int) -> tuple[np.ndarray, int]:
    """(:func:`cluster_voxels` labels, number of labels)."""
    cells = np.floor_divide(ijk, cell_voxels) if cell_voxels > 1 else ijk
    grid = _dense_cells(cells)
    if grid is None:
        cell_keys, cell_of_voxel, _ = _unique_inverse(voxel_keys(cells))
        n_cells = len(cell_keys)
        a, b = neighbour_pairs(cell_keys)
    else:
        n_cells, cell_of_voxel, a, b = grid
    labels, n = _connected_components(n_cells, a, b)
    return labels[cell_of_voxel], n


_HALF_26 = half_neighbourhood(1)
_ALL, _ANY = np.logical_and.reduce, np.logical_or.reduce  # 1-D: no Python-level wrapper
_INT64_MAX, _INT64_MIN = int(np.iinfo(np.int64).max), int(np.iinfo(np.int64).min)
_DENSE_CELLS_PER_CELL = 64  # a grid look-up table instead of sorting + searching, up to this size


def _dense_cells(cells: np.ndarray):
    """(number of distinct cells, cell of each row, neighbour pairs a, b) of cell triples (M, 3),
    cells numbered in key order, found in a look-up table over the cells' bounding box (one
    empty layer around it, so a neighbour never wraps to another row) — or None when that
    box has more than ``_DENSE_CELLS_PER_CELL`` entries a row."""
    m = len(cells)
    if m < 2:
        return None
    lo, hi = _column_bounds(cells)
    lo -= 1
    dims = hi - lo + 2
    ny, nz = int(dims[1]), int(dims[2])
    box = int(dims[0]) * ny * nz
    if box > _DENSE_CELLS_PER_CELL * m:
        return None
    rel = cells - lo
    lin = rel[:, 0] * (ny * nz)
    lin += rel[:, 1] * nz
    lin += rel[:, 2]
    mark = np.zeros(box, bool)
    mark[lin] = True
    occupied = mark.nonzero()[0]  # ascending: the cells in key order
    n = len(occupied)
    lut = np.full(box, -1, np.int32 if n < 1 << 31 else np.int64)
    lut[occupied] = np.arange(n)
    offsets = _HALF_26 @ np.array([ny * nz, nz, 1])
    neighbour = lut[occupied[None, :] + offsets[:, None]].ravel()
    found = (neighbour >= 0).nonzero()[0]
    return n, lut[lin].astype(np.intp), found % n, neighbour[found].astype(np.intp)


def split_large_clusters(label: np.ndarray, ijk: np.ndarray, tile_voxels: int) -> np.ndarray:
    """Relabel voxels so that no cluster spans more than ``tile_voxels`` in x or y: clusters
    that do are cut along a grid of that pitch (others keep their label).  Labels come back
    dense, 0 … K−1."""
    if len(label) == 0 or tile_voxels < 1:
        return label
    return _split_large_clusters(label, int(label.max()) + 1, ijk, tile_voxels)[0]


def _split_large_clusters(label: np.ndarray, n: int, ijk: np.ndarray, tile_voxels: int
                          ) -> tuple[np.ndarray, int]:
    """:func:`split_large_clusters` of dense labels 0 … n−1 (all used): (labels, count)."""
    ij = ijk[:, :2]
    large_cluster = np.zeros(n, bool)
    for axis in (0, 1):  # 1-D ufunc.at: several times faster than on (M, 2) rows
        lo = np.full(n, _INT64_MAX)
        hi = np.full(n, _INT64_MIN)
        np.minimum.at(lo, label, ij[:, axis])
        np.maximum.at(hi, label, ij[:, axis])
        hi -= lo
        large_cluster |= hi >= tile_voxels  # extent hi − lo + 1 > tile
    if not _ANY(large_cluster):
        return label, n  # dense already: what the relabelling below would give back
    large = large_cluster[label]
    # Voxels of large clusters take their tile (x, y) on the grid; the others (0, 0).  The
    # new labels are the ranks of (label, tile x, tile y).
    key = label.astype(np.int64, copy=True)
    for axis in (0, 1):
        tile = np.floor_divide(ij[:, axis], tile_voxels)
        tile *= large
        tile_lo = int(tile.min())
        span = int(tile.max()) - tile_lo + 1
        tile -= tile_lo
        key *= span
        key += tile
    bound = int(key.max()) + 1
    if bound <= 4 * len(key) + 1024:  # small key space: ranks by marking, no sort
        rank = np.zeros(bound, np.int64)
        rank[key] = 1
        np.cumsum(rank, out=rank)
        return rank[key] - 1, int(rank[-1])
    distinct, dense, _ = _unique_inverse(key)
    return dense, len(distinct)


def _column_bounds(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) of each column of a 2-D array: one 1-D reduction a column, which is many
    times faster than ``a.min(axis=0)`` over rows of 2 or 3."""
    return (np.array([a[:, k].min() for k in range(a.shape[1])]),
            np.array([a[:, k].max() for k in range(a.shape[1])]))


def _rows_finite(xyz: np.ndarray) -> np.ndarray:
    """Mask of the rows of an (N, 3) array that are finite (columns, not ``all(axis=1)``)."""
    finite = np.isfinite(xyz[:, 0])
    finite &= np.isfinite(xyz[:, 1])
    finite &= np.isfinite(xyz[:, 2])
    return finite


def connected_components(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Component label (0 … C−1, in order of each component's smallest member) for n nodes.

    Union-find done in bulk: every round hooks the root of each edge's larger root onto the
    smaller one (``np.minimum.at``), then compresses paths by pointer jumping until every node
    points at its root.  Rounds end when both ends of every edge share a root — typically
    a handful; bounded by ``n`` in the worst case.
    """
    return _connected_components(n, a, b)[0]


def _connected_components(n: int, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, int]:
    """(:func:`connected_components` labels, number of components)."""
    parent = np.arange(n, dtype=np.int64)
    if n == 0 or len(a) == 0:
        return parent, n
    for _ in range(n):
        ra, rb = parent[a], parent[b]
        differ = ra != rb
        if not _ANY(differ):
            break
        ra, rb = ra[differ], rb[differ]
        np.minimum.at(parent, np.maximum(ra, rb), np.minimum(ra, rb))  # hook roots: the smaller index wins, so no cycles
        while True:  # compress: point every node at its root
            grand = parent[parent]
            if _ALL(grand == parent):
                break
            parent = grand
    # A node's parent is never above it, so each root is its component's smallest member and
    # the roots' ranks number the components in that order (as np.unique(parent) would).
    root = parent == np.arange(n)
    rank = root.cumsum()
    return rank[parent] - 1, int(rank[-1])


# ---------------------------------------------------------------------------------------------
# Corridor geometry (pure functions, shared with the avoidance policy)
# ---------------------------------------------------------------------------------------------

def path_travel(xy: np.ndarray, curvature, params: PerceptionParams) -> np.ndarray:
    """(K, M) free travel (m) along forward arcs before the body meets each point.

    ``xy`` (M, 2): occupied columns in the robot frame.  ``curvature`` (K,) rad/m, + to the
    left (0 = straight).  Entry [k, m] is how far the robot's centre can move along arc k
    before point m reaches the body's front edge, or ``inf`` where the point is not in the
    swept band within ``lookahead_m``.  The front edge is taken ``front_m`` ahead of the centre
    along the arc: exact for straight paths, close for arcs no tighter than the body.
    Points beside or behind the front edge are not on the forward path; points inside the
    body are its own rig unless ``ignore_own_footprint`` is off (then they give 0).
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    k = np.atleast_1d(np.asarray(curvature, dtype=np.float64))[:, None]
    hw, front, look = params.half_width_m, params.front_m, params.lookahead_m
    x, y = xy[None, :, 0], xy[None, :, 1]
    straight = np.abs(k) < 1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        radius = np.where(straight, np.inf, 1.0 / np.where(straight, 1.0, k))  # centre at (0, R)
        # On an arc: the point's distance from the turn centre decides whether it is in the
        # band; the angle the robot turns until the point is straight ahead decides when.
        dist = np.hypot(x, y - radius)
        phi = np.mod(np.arctan2(x, np.where(radius > 0, radius - y, y - radius)), 2 * np.pi)
        arc_s = np.abs(radius) * phi - front
        arc_band = np.abs(dist - np.abs(radius)) <= hw
    s = np.where(straight, x - front, arc_s)
    band = np.where(straight, np.abs(y) <= hw, arc_band)
    hits = band & (s >= 0) & (s <= look)
    travel = np.where(hits, s, np.inf)
    if not params.ignore_own_footprint:
        travel = np.where(_inside_body(x, y, params), 0.0, travel)
    return travel


def path_clearance(xy: np.ndarray, curvature, params: PerceptionParams) -> np.ndarray:
    """(K,) free travel along each arc of ``curvature`` (inf if nothing is in the way)."""
    k = np.atleast_1d(np.asarray(curvature, dtype=np.float64))
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(xy) == 0:
        return np.full(k.shape, np.inf)
    return path_travel(xy, k, params).min(axis=1)


def footprint_distance(xy: np.ndarray, params: PerceptionParams) -> float:
    """Smallest distance (m) from the footprint to the columns ``xy`` (M, 2), robot frame.
    ``params`` are planning parameters (Perception.planning_params: the length already grown
    by half a voxel), so the distance is to the voxels' near faces; columns inside the body
    are its own rig where ``ignore_own_footprint`` says so."""
    if len(xy) == 0:
        return math.inf
    half_length = params.robot_length_m / 2
    half_width = params.robot_width_m / 2 + params.voxel_m / 2
    dx = np.maximum(np.abs(xy[:, 0]) - half_length, 0.0)
    dy = np.maximum(np.abs(xy[:, 1]) - half_width, 0.0)
    d = np.hypot(dx, dy)
    if params.ignore_own_footprint:
        d = d[(dx > 0) | (dy > 0)]
    return float(d.min()) if len(d) else math.inf


def _inside_body(x, y, params: PerceptionParams) -> np.ndarray:
    return (np.abs(x) <= params.robot_length_m / 2) & (np.abs(y) <= params.robot_width_m / 2)


def spin_clear(xy: np.ndarray, params: PerceptionParams) -> bool:
    """True if the body can turn on the spot: no occupied column in its swept disc."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(xy) == 0:
        return True
    r2 = np.einsum("ij,ij->i", xy, xy)
    inside = r2 <= params.turn_radius_m ** 2
    if params.ignore_own_footprint:
        inside &= ~_inside_body(xy[:, 0], xy[:, 1], params)
    return not _ANY(inside)


def corridor_polygon(curvature: float, params: PerceptionParams, in_place: bool = False,
                     reverse: bool = False, n: int = 16) -> np.ndarray:
    """Outline (K, 2) float32 of the corridor: the band from the body's rear to the look-ahead.

    Straight or along an arc of ``curvature``; a disc of :attr:`~PerceptionParams.turn_radius_m`
    when turning on the spot; mirrored in x for reverse motion.
    """
    if in_place:
        a = np.linspace(0.0, 2 * np.pi, 4 * n, endpoint=False)
        r = params.turn_radius_m
        return np.stack((r * np.cos(a), r * np.sin(a)), axis=1).astype(np.float32)
    hw = params.half_width_m
    s = np.linspace(-params.front_m, params.front_m + params.lookahead_m, n)
    if abs(curvature) < 1e-6:
        cx, cy, hx, hy = s, np.zeros_like(s), np.zeros_like(s), np.ones_like(s)
    else:
        theta = curvature * s
        cx, cy = np.sin(theta) / curvature, (1 - np.cos(theta)) / curvature
        hx, hy = -np.sin(theta), np.cos(theta)  # unit normal to the left of the path
    left = np.stack((cx + hw * hx, cy + hw * hy), axis=1)
    right = np.stack((cx - hw * hx, cy - hw * hy), axis=1)
    poly = np.concatenate((left, right[::-1]))
    if reverse:
        poly[:, 0] *= -1
    return poly.astype(np.float32)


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


# ---------------------------------------------------------------------------------------------
# Perception
# ---------------------------------------------------------------------------------------------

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

    def select(self, mask: np.ndarray) -> "_Tracks":
        return _Tracks(*(getattr(self, f)[mask] for f in _TRACK_FIELDS))

    @staticmethod
    def concatenate(a: "_Tracks", b: "_Tracks") -> "_Tracks":
        if len(b.ids) == 0:
            return a
        return _Tracks(*(np.concatenate((getattr(a, f), getattr(b, f))) for f in _TRACK_FIELDS))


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
        self._tracks = _Tracks()
        self._next_id = 1
        self._lock = threading.Lock()
        self._listeners: list = []
        self.latest: PerceptionResult | None = None
        self._planning: tuple[PerceptionParams, PerceptionParams] | None = None
        self._last_corridor: tuple | None = None  # (params, motion key, Corridor)

    def subscribe(self, fn) -> None:
        """Call ``fn(result)`` after every update, on the updating thread (keep it quick)."""
        self._listeners.append(fn)

    def reset(self) -> None:
        """Forget all tracks (e.g. after the odometry frame was reset)."""
        with self._lock:
            self._tracks = _Tracks()
            self.latest = None

    # -- the pipeline ------------------------------------------------------------------------
    def update(self, points_odom, pose, now: float, motion: tuple[float, float] = (0.0, 0.0),
               verdict=None) -> PerceptionResult:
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
        for fn in list(self._listeners):
            fn(result)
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
            corridor_voxels = columns.band_idx[hit[columns.of_band]] if len(hit) else columns.band_idx[:0]

            def cluster():
                with self._lock:  # the tracks: one update's clustering at a time
                    return self._obstacles(voxels, solid_xyz, solid_t, corridor_voxels, pose, now)
            clustering = _Once(cluster)
            # The top view only feeds the display: built when first read (often never).
            occupancy = _Deferred(lambda: _occupancy(split.floor_xyz, voxels, columns.band, p))

            result = PerceptionResult(
                obstacles=_Deferred(lambda: _value_of(clustering.value())), corridor=corridor,
                clearance_m=clearance, occupancy=occupancy,
                t=float(now), pose=(x0, y0, heading), blocking_xy=columns.xy, params=planning,
                newest_t=split.newest_t, n_points=split.n_points, n_voxels=len(voxels.keys),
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
        return _Split(xyz.compress(floor, axis=0), xyz.compress(solid, axis=0), t[solid],
                      int(np.count_nonzero(near)), newest_t)

    @property
    def planning_params(self) -> PerceptionParams:
        """The parameters with the body grown by half a voxel on every side, so distances
        computed from voxel *centres* are distances to the voxels' near faces."""
        p, cached = self.params, self._planning
        if cached is None or cached[0] is not p:
            half = p.voxel_m / 2
            cached = (p, replace(p, robot_length_m=p.robot_length_m + 2 * half,
                                 side_margin_m=p.side_margin_m + half))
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
        corridor = Corridor(poly, z_lo, z_hi, 0.0 if in_place else p.lookahead_m,
                            curvature, in_place, reverse)
        self._last_corridor = (p, key, corridor)
        return corridor

    def _obstacles(self, voxels: "_Voxels", xyz: np.ndarray, t: np.ndarray,
                   corridor_voxels: np.ndarray, pose, now: float) -> tuple[Obstacle, ...]:
        p = self.params
        m = len(voxels.keys)
        if m == 0:
            self._expire(now)
            return ()
        voxel_label, n_clusters = _cluster_voxels(voxels.ijk, p.cluster_cell_voxels)
        tile = round(p.max_obstacle_extent_m / p.voxel_m)
        if p.max_obstacle_extent_m > 0 and tile >= 1:
            voxel_label, n_clusters = _split_large_clusters(voxel_label, n_clusters, voxels.ijk, tile)
        point_label = voxel_label[voxels.point_voxel]

        count = np.bincount(point_label, minlength=n_clusters)
        # A stable sort keeps each cluster's points in store order (so the sums below are
        # the same whatever the label's integer type); 16-bit labels sort by radix, O(N).
        order = (point_label.astype(np.int16) if n_clusters <= 1 << 15 else point_label
                 ).argsort(kind="stable")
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
            keep = keep.nonzero()[0]
            lo, hi, centroid, count, last_t, in_corridor = (
                v[keep] for v in (lo, hi, centroid, count, last_t, in_corridor))
        ids, first_seen = self._match(centroid, lo, hi, pose, now)
        if last_t.dtype != np.float64:
            last_t = last_t.astype(np.float64)
        # The tracks (ids) are settled above; the Obstacle objects are built when the result's
        # obstacles are first read: one pass, Python scalars from tolist (the same values
        # float()/int() give).
        return _Deferred(lambda: tuple(map(
            Obstacle, ids.tolist(), map(tuple, lo.tolist()), map(tuple, hi.tolist()),
            map(tuple, centroid.tolist()), count.tolist(), first_seen.tolist(),
            last_t.tolist(), in_corridor.tolist())))

    def _match(self, centroid_robot: np.ndarray, lo_robot: np.ndarray, hi_robot: np.ndarray,
               pose, now: float) -> tuple[np.ndarray, np.ndarray]:
        """Ids for this update's clusters: each takes the unclaimed track whose footprint box
        (odometry frame) is nearest to its own — 0 when they overlap, so a wall keeps its id
        while more of it comes into view — if that is within ``match_distance_m``; centroid
        distance breaks ties.  Greedy over the pairs within that distance, nearest first
        (equal costs: cluster order, then track order).
        """
        self._expire(now)
        centroid, lo, hi = _footprints_to_odom(centroid_robot, lo_robot, hi_robot, pose)
        tracks = self._tracks
        n_new, n_tracks = len(centroid), len(tracks.ids)
        ids = np.zeros(n_new, np.int64)
        first_seen = np.full(n_new, float(now))
        claimed = None
        if n_new and n_tracks:
            # Gap between the boxes per axis (0 where they overlap), cluster × track; the gap
            # in x alone rules out most pairs (with a little slack for rounding: the exact
            # test on the full gap follows).
            md = self.params.match_distance_m
            gx = np.maximum(lo[:, None, 0] - tracks.hi[None, :, 0], tracks.lo[None, :, 0] - hi[:, None, 0])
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
                for r, k in zip(rows[by_cost].tolist(), cols[by_cost].tolist()):
                    if new_ids[r] == 0 and not taken[k]:
                        new_ids[r] = track_ids[k]
                        new_first[r] = track_first[k]
                        taken[k] = True
                ids = np.array(new_ids, np.int64)
                first_seen = np.array(new_first, np.float64)
                claimed = np.array(taken, bool)
        fresh = (ids == 0).nonzero()[0]
        if len(fresh):
            ids[fresh] = np.arange(self._next_id, self._next_id + len(fresh))
            self._next_id += len(fresh)
        # Tracks now: this update's clusters, plus unclaimed old tracks not yet expired.
        current = _Tracks(ids, centroid, lo, hi, first_seen, np.full(n_new, float(now)))
        self._tracks = _Tracks.concatenate(current, tracks if claimed is None else tracks.select(~claimed))
        return ids, first_seen

    def _expire(self, now: float) -> None:
        alive = self._tracks.last_update >= now - self.params.forget_after_s
        if not _ALL(alive):
            self._tracks = self._tracks.select(alive)


# ---------------------------------------------------------------------------------------------
# Helpers of the pipeline
# ---------------------------------------------------------------------------------------------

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
    def build(cls, xyz: np.ndarray, params: PerceptionParams) -> "_Voxels":
        """Bin points into voxels.  Voxels under ``min_voxel_points`` drop out with their
        points (``point_voxel`` indexes the kept points only; ``kept`` says which)."""
        ijk = np.floor(xyz / np.float32(params.voxel_m)).astype(np.int64)
        n = len(ijk)
        if n == 0:
            return cls(np.empty(0, np.int64), np.empty((0, 3), np.int64), np.empty(0, np.intp),
                       params.voxel_m)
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
    def of(cls, voxels: _Voxels, params: PerceptionParams) -> "_Columns":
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
        xy = ((voxels.ijk[:, :2].take(band_idx[new], axis=0) + 0.5) * voxels.voxel_m).astype(np.float32)
        of_band = new.cumsum()
        of_band -= 1
        return cls(band, band_idx, xy, of_band)


def _travel(xy: np.ndarray, curvature: float, params: PerceptionParams) -> np.ndarray:
    """:func:`path_travel` for one arc, (M,): the same arithmetic on scalars instead of
    (1, M) broadcasts."""
    hw, front, look = params.half_width_m, params.front_m, params.lookahead_m
    x, y = xy[:, 0], xy[:, 1]
    if abs(curvature) < 1e-6:
        s = x - front
        band = np.abs(y) <= hw
    else:
        radius = 1.0 / curvature  # centre at (0, R)
        dist = np.hypot(x, y - radius)
        phi = np.mod(np.arctan2(x, radius - y if radius > 0 else y - radius), 2 * np.pi)
        s = abs(radius) * phi - front
        band = np.abs(dist - abs(radius)) <= hw
    band &= s >= 0
    band &= s <= look
    travel = np.where(band, s, np.inf)
    if not params.ignore_own_footprint:
        travel[_inside_body(x, y, params)] = 0.0
    return travel


def _corridor_hits(blocking_xy: np.ndarray, corridor: Corridor, planning: PerceptionParams
                   ) -> tuple[float, np.ndarray]:
    """(clearance along the corridor's path — 0 when turning on the spot is blocked —, mask
    of the columns inside the corridor)."""
    if len(blocking_xy) == 0:
        return math.inf, np.empty(0, bool)
    xy = blocking_xy.astype(np.float64)
    if corridor.in_place:
        hit = np.einsum("ij,ij->i", xy, xy) <= planning.turn_radius_m ** 2
        if planning.ignore_own_footprint:
            hit &= ~_inside_body(xy[:, 0], xy[:, 1], planning)
        return (0.0 if _ANY(hit) else math.inf), hit
    if corridor.reverse:
        xy[:, 0] *= -1
    travel = _travel(xy, corridor.turn_rad_per_m, planning)
    return float(travel.min()), np.isfinite(travel)


def _footprints_to_odom(centroid, lo, hi, pose):
    """Robot-frame centroids and boxes → odometry-frame xy centroids (K, 2) and the xy boxes
    (K, 2) each bounding the turned boxes' corners."""
    x0, y0, heading = pose
    c, s = math.cos(heading), math.sin(heading)
    rot_t = np.array([[c, s], [-s, c]])  # the rotation, transposed
    shift = np.array([x0, y0], np.float64)
    centroid_odom = np.asarray(centroid, np.float64).reshape(-1, 3)[:, :2] @ rot_t + shift
    lo2, hi2 = np.asarray(lo, np.float64).reshape(-1, 3)[:, :2], np.asarray(hi, np.float64).reshape(-1, 3)[:, :2]
    corners = np.empty((len(lo2), 4, 2))  # (K, 4, 2): lo, (hi x, lo y), hi, (lo x, hi y)
    corners[:, 0] = lo2
    corners[:, 1, 0], corners[:, 1, 1] = hi2[:, 0], lo2[:, 1]
    corners[:, 2] = hi2
    corners[:, 3, 0], corners[:, 3, 1] = lo2[:, 0], hi2[:, 1]
    corners = corners @ rot_t + shift
    return centroid_odom, corners.min(axis=1), corners.max(axis=1)


_GRIDS: dict[tuple[float, float], tuple[int, int]] = {}


def _occupancy(floor_xyz: np.ndarray, voxels: _Voxels, in_band: np.ndarray,
               params: PerceptionParams) -> Occupancy:
    """Top view: floor, overhead-only and blocking columns (blocking wins)."""
    res = params.voxel_m
    first, n = _GRIDS.get((params.range_m, res)) or _GRIDS.setdefault(
        (params.range_m, res), (int(math.floor(-params.range_m / res)),
                                int(math.ceil(params.range_m / res)) - int(math.floor(-params.range_m / res)) + 1))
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
