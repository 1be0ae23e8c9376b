"""Perception.update against an independent, plain reimplementation of what it documents.

The pipeline in backend/perception.py is written for speed (masks over the whole store, sort +
diff, radix sorts, look-up tables, bulk union-find, a vectorised track match).  The reference
below is written for clarity instead: Python dicts of voxels, breadth-first search over cells,
a greedy match over every cluster × track pair, the occupancy grid painted cell by cell.  On
fixed scenes and drives both must report the same obstacles (bounds, counts, ids, first / last
seen, corridor flags), clearance, blocking columns and occupancy; and every internal code path
of the fast pipeline (small / radix / dense-grid voxels, sorted / look-up cells) must give
bit-for-bit the same result.
"""
from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np
import pytest

import backend.perception as perception
from backend.geometry import odom_to_robot
from backend.perception import (
    CELL_FLOOR,
    CELL_OBSTACLE,
    CELL_OVERHEAD,
    Perception,
    PerceptionParams,
    path_clearance,
    path_travel,
    spin_clear,
)
from backend.points import KIND_MIRRORED, KIND_PLANAR, PointSet
from bench.b_perception import scene_cloud

# -- the reference ------------------------------------------------------------------------------

class Reference:
    """What Perception documents, one obvious step at a time (slow: tests only)."""

    def __init__(self, params: PerceptionParams):
        self.params = params
        self.tracks: list[dict] = []  # id, centroid (2), lo (2), hi (2), first_seen, last_update
        self.next_id = 1

    def planning(self) -> PerceptionParams:
        p, half = self.params, self.params.voxel_m / 2
        return dataclasses.replace(p, robot_length_m=p.robot_length_m + 2 * half,
                                   side_margin_m=p.side_margin_m + half)

    def update(self, points, pose, now, motion=(0.0, 0.0)) -> dict:
        p = self.params
        # 1. decay
        if isinstance(points, PointSet):
            xyz, t = points.xyz, points.t
            keep = (t >= now - p.max_age_s) & np.isfinite(xyz).all(axis=1)
            mirrored = points.kind == KIND_MIRRORED
            if mirrored.any():
                newest = int(points.sweep[mirrored].max())
                keep &= ~mirrored | (points.sweep.astype(np.int64) >= newest - (p.keep_sweeps - 1))
            xyz, t = xyz[keep], t[keep]
        else:
            xyz = np.asarray(points, np.float32).reshape(-1, 3)
            xyz = xyz[np.isfinite(xyz).all(axis=1)]
            t = np.full(len(xyz), float(now))
        newest_t = float(t.max()) if len(t) else -math.inf
        # 2. robot frame, processing square
        xyz = odom_to_robot(xyz, *pose)
        near = (np.abs(xyz[:, 0]) <= p.range_m) & (np.abs(xyz[:, 1]) <= p.range_m)
        xyz, t = xyz[near], t[near]
        z = xyz[:, 2]
        floor = z < p.floor_z_m
        solid = ~floor & (z <= p.max_z_m)
        if p.ignore_own_footprint:
            solid &= ~(
                (np.abs(xyz[:, 0]) <= p.robot_length_m / 2)
                & (np.abs(xyz[:, 1]) <= p.robot_width_m / 2)
            )
        # 3. voxels: a dict of index triple -> the points' indices, in store order
        solid_xyz, solid_t = xyz[solid], t[solid]
        ijk = np.floor(solid_xyz / np.float32(p.voxel_m)).astype(np.int64).tolist()
        members: dict[tuple, list[int]] = {}
        for i, key in enumerate(map(tuple, ijk)):
            members.setdefault(key, []).append(i)
        voxels = sorted(k for k, v in members.items() if len(v) >= p.min_voxel_points)
        z_lo, z_hi = p.corridor_z
        band = {k for k in voxels if (k[2] + 1) * p.voxel_m > z_lo and k[2] * p.voxel_m < z_hi}
        columns = sorted({k[:2] for k in band})
        blocking_xy = np.array([((i + 0.5) * p.voxel_m, (j + 0.5) * p.voxel_m) for i, j in columns],
                               np.float64).astype(np.float32).reshape(-1, 2)
        # 5. corridor and clearance
        speed, turn = motion
        in_place = abs(speed) < 1e-3 and abs(turn) > 1e-3
        reverse = speed < -1e-3
        curvature = 0.0 if abs(speed) < 1e-3 else turn / speed
        planning = self.planning()
        hit_columns = set()
        for (i, j), (x, y) in zip(columns, blocking_xy.astype(np.float64).tolist(), strict=False):
            if in_place:
                inside = x * x + y * y <= planning.turn_radius_m ** 2
                if planning.ignore_own_footprint and abs(x) <= planning.robot_length_m / 2 \
                        and abs(y) <= planning.robot_width_m / 2:
                    inside = False
            else:
                inside = math.isfinite(
                    path_travel([(-x if reverse else x, y)], [curvature], planning)[0, 0]
                )
            if inside:
                hit_columns.add((i, j))
        if not columns:
            clearance = math.inf
        elif in_place:
            clearance = math.inf if spin_clear(blocking_xy, planning) else 0.0
        else:
            xy = blocking_xy * np.array([-1.0, 1.0], np.float32) if reverse else blocking_xy
            clearance = float(path_clearance(xy, [curvature], planning)[0])
        # 4. clusters: cells, 26-neighbourhood, breadth-first; ordered by their smallest cell
        c = p.cluster_cell_voxels
        cell_voxels: dict[tuple, list[tuple]] = {}
        for k in voxels:
            cell_voxels.setdefault((k[0] // c, k[1] // c, k[2] // c), []).append(k)
        component: dict[tuple, int] = {}
        n_components = 0
        for start in sorted(cell_voxels):
            if start in component:
                continue
            component[start] = n_components
            queue = deque([start])
            while queue:
                a = queue.popleft()
                for d in np.ndindex(3, 3, 3):
                    b = (a[0] + d[0] - 1, a[1] + d[1] - 1, a[2] + d[2] - 1)
                    if b in cell_voxels and b not in component:
                        component[b] = n_components
                        queue.append(b)
            n_components += 1
        clusters: dict[tuple, list[tuple]] = {}
        tile = round(p.max_obstacle_extent_m / p.voxel_m) if p.max_obstacle_extent_m > 0 else 0
        by_component: dict[int, list[tuple]] = {}
        for cell, vs in cell_voxels.items():
            by_component.setdefault(component[cell], []).extend(vs)
        for comp, vs in by_component.items():
            extent = max(max(v[a] for v in vs) - min(v[a] for v in vs) + 1 for a in (0, 1))
            for v in vs:
                part = (v[0] // tile, v[1] // tile) if tile >= 1 and extent > tile else (0, 0)
                clusters.setdefault((comp,) + part, []).append(v)
        obstacles = []
        for key in sorted(clusters):
            vs = clusters[key]
            idx = sorted(i for v in vs for i in members[v])
            if len(idx) < p.min_obstacle_points:
                continue
            pts = solid_xyz[idx]
            obstacles.append(dict(
                lo=tuple(pts.min(axis=0).tolist()), hi=tuple(pts.max(axis=0).tolist()),
                centroid=tuple((pts.astype(np.float64).sum(axis=0) / len(idx)).tolist()),
                count=len(idx), last_seen=float(solid_t[idx].max()),
                in_corridor=any(v in band and v[:2] in hit_columns for v in vs)))
        self._match(obstacles, pose, now)
        # 7. occupancy
        res = p.voxel_m
        first = int(math.floor(-p.range_m / res))
        n = int(math.ceil(p.range_m / res)) - first + 1
        grid = np.zeros((n, n), np.uint8)
        cells = [(CELL_FLOOR, (i, j)) for i, j in
                 np.floor(xyz[floor][:, :2] / np.float32(res)).astype(np.int64).tolist()]
        cells += [(CELL_OVERHEAD, k[:2]) for k in voxels if k not in band]
        cells += [(CELL_OBSTACLE, k[:2]) for k in voxels if k in band]
        for value, (i, j) in cells:
            if 0 <= i - first < n and 0 <= j - first < n:
                grid[j - first, i - first] = value
        return dict(obstacles=obstacles, clearance=clearance, blocking_xy=blocking_xy, grid=grid,
                    origin=(first * res, first * res), newest_t=newest_t, n_points=len(xyz),
                    n_voxels=len(voxels))

    def _match(self, obstacles, pose, now):
        p = self.params
        self.tracks = [tr for tr in self.tracks if tr["last_update"] >= now - p.forget_after_s]
        x0, y0, heading = pose
        c, s = math.cos(heading), math.sin(heading)

        def to_odom(x, y):
            return x * c - y * s + x0, x * s + y * c + y0

        for o in obstacles:
            (lx, ly, _), (hx, hy, _) = o["lo"], o["hi"]
            corners = [to_odom(x, y) for x, y in ((lx, ly), (hx, ly), (hx, hy), (lx, hy))]
            o["box"] = (min(q[0] for q in corners), min(q[1] for q in corners),
                        max(q[0] for q in corners), max(q[1] for q in corners))
            o["odom"] = to_odom(o["centroid"][0], o["centroid"][1])
        pairs = []
        for r, o in enumerate(obstacles):
            for k, tr in enumerate(self.tracks):
                gx = max(o["box"][0] - tr["hi"][0], tr["lo"][0] - o["box"][2], 0.0)
                gy = max(o["box"][1] - tr["hi"][1], tr["lo"][1] - o["box"][3], 0.0)
                gap = math.sqrt(gx * gx + gy * gy)
                if gap <= p.match_distance_m:
                    spread = math.dist(o["odom"], tr["centroid"])
                    pairs.append((gap + 1e-3 * spread, r, k))
        claimed = set()
        for _, r, k in sorted(pairs):
            if "id" not in obstacles[r] and k not in claimed:
                obstacles[r]["id"] = self.tracks[k]["id"]
                obstacles[r]["first_seen"] = self.tracks[k]["first_seen"]
                claimed.add(k)
        for o in obstacles:
            if "id" not in o:
                o["id"], o["first_seen"] = self.next_id, float(now)
                self.next_id += 1
        self.tracks = [
            dict(
                id=o["id"],
                centroid=o["odom"],
                lo=o["box"][:2],
                hi=o["box"][2:],
                first_seen=o["first_seen"],
                last_update=float(now),
            )
            for o in obstacles
        ] + [tr for k, tr in enumerate(self.tracks) if k not in claimed]


def assert_matches_reference(result, ref: dict, where=""):
    assert len(result.obstacles) == len(ref["obstacles"]), where
    for o, r in zip(result.obstacles, ref["obstacles"], strict=False):
        assert (o.id, o.lo, o.hi, o.count, o.first_seen, o.last_seen, o.in_corridor) == (
            r["id"],
            r["lo"],
            r["hi"],
            r["count"],
            r["first_seen"],
            r["last_seen"],
            r["in_corridor"],
        ), where
        assert o.centroid == pytest.approx(r["centroid"], rel=1e-12, abs=1e-12), where
    assert result.clearance_m == ref["clearance"], where
    assert result.blocking_xy.dtype == np.float32 and np.array_equal(
        result.blocking_xy, ref["blocking_xy"]
    ), where
    assert (
        np.array_equal(result.occupancy.grid, ref["grid"])
        and result.occupancy.origin_xy == ref["origin"]
    ), where
    assert (result.newest_t, result.n_points, result.n_voxels) == (
        ref["newest_t"],
        ref["n_points"],
        ref["n_voxels"],
    ), where


def assert_same_result(a, b):
    """Bit-for-bit the same PerceptionResult (two code paths of the fast pipeline)."""
    assert a.obstacles == b.obstacles
    assert a.clearance_m == b.clearance_m and np.array_equal(a.blocking_xy, b.blocking_xy)
    assert np.array_equal(a.occupancy.grid, b.occupancy.grid)
    assert np.array_equal(a.corridor.polygon, b.corridor.polygon)
    assert (a.n_points, a.n_voxels, a.newest_t) == (b.n_points, b.n_voxels, b.newest_t)


# -- scenes -------------------------------------------------------------------------------------

def room(n: int, seed: int) -> PointSet:
    """The bench's synthetic room (walls, floor, a table, boxes, the planar ring)."""
    return PointSet(*scene_cloud(n, seed))


def sparse_store(seed: int) -> PointSet:
    """A store like the session's: a few hundred scattered 3D returns over two and a half
    sweeps (the oldest must decay), a planar ring, some noise and a few non-finite points."""
    rng = np.random.default_rng(seed)
    n = 900
    angle = rng.choice(np.linspace(-math.pi, math.pi, 300), n) + rng.normal(0, 0.002, n)
    radius = rng.choice([0.8, 1.5, 2.2, 3.5], n) + rng.normal(0, 0.03, n)
    z = rng.choice([0.02, 0.2, 0.45, 0.9, 1.6], n) + rng.normal(0, 0.02, n)
    xyz = np.column_stack((radius * np.cos(angle), radius * np.sin(angle), z)).astype(np.float32)
    kind = np.where(rng.random(n) < 0.25, KIND_PLANAR, KIND_MIRRORED).astype(np.uint8)
    xyz[kind == KIND_PLANAR, 2] = 0.15
    sweep = rng.integers(3, 6, n).astype(np.uint32)
    t = 10.0 - rng.uniform(0, 7.0, n)
    xyz[rng.choice(n, 5, replace=False), rng.integers(0, 3, 5)] = np.nan
    return PointSet(xyz, t, sweep, kind)


MOTIONS = [(0.0, 0.0), (0.3, 0.0), (0.25, 0.5), (0.2, -1.2), (-0.2, 0.0), (-0.2, 0.4), (0.0, 1.0)]
DRIVE = [(0.0, 0.0, 0.0), (0.15, 0.05, 0.1), (0.3, 0.05, 0.25), (0.45, 0.1, 0.3), (0.6, 0.1, 0.2),
         (0.6, 0.1, -0.4), (0.7, 0.0, -0.6)]


def drive(points, params: PerceptionParams, now0: float = 10.0, step_s: float = 0.4):
    """(fast result, reference result) along DRIVE, one motion per step."""
    fast, ref = Perception(params), Reference(params)
    for k, pose in enumerate(DRIVE):
        now, motion = now0 + step_s * k, MOTIONS[k % len(MOTIONS)]
        yield k, fast.update(points, pose, now, motion), ref.update(points, pose, now, motion)


PARAMS = {
    "default": PerceptionParams(),
    "dense voxels only": PerceptionParams(min_voxel_points=2),
    "touching voxels": PerceptionParams(cluster_cell_voxels=1),
    "never split": PerceptionParams(max_obstacle_extent_m=0),
    "own rig counts": PerceptionParams(ignore_own_footprint=False),
    "loose tracks": PerceptionParams(
        match_distance_m=0.4, max_obstacle_extent_m=0.6, min_obstacle_points=1
    ),
}


# -- tests --------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", list(PARAMS))
@pytest.mark.parametrize("seed", [0, 1])
def test_session_like_store_matches_the_reference_along_a_drive(name, seed):
    store = sparse_store(seed)
    reported = 0
    for k, result, ref in drive(store, PARAMS[name]):
        assert_matches_reference(result, ref, (name, seed, k))
        reported += len(result.obstacles)
    assert reported > 0  # a scene with something in it


@pytest.mark.parametrize("n", [1_000, 3_000])
def test_synthetic_room_matches_the_reference_along_a_drive(n):
    store = room(n, seed=n)
    for k, result, ref in drive(store, PerceptionParams()):
        assert_matches_reference(result, ref, (n, k))
        assert len(result.obstacles) >= 5


def test_ids_carry_over_while_driving_and_match_the_reference():
    store = room(2_000, seed=5)
    ids_seen = []
    for k, result, ref in drive(store, PerceptionParams(), step_s=0.2):
        assert_matches_reference(result, ref, k)
        ids_seen.append({o.id for o in result.obstacles})
    # most obstacles keep their id from one update to the next
    kept = [len(a & b) / max(len(b), 1) for a, b in zip(ids_seen, ids_seen[1:], strict=False)]
    assert min(kept) > 0.5


def test_bare_arrays_and_empty_stores_match_the_reference():
    params = PerceptionParams()
    fast, ref = Perception(params), Reference(params)
    xyz = room(1_500, seed=2).xyz
    for k, points in enumerate([xyz, np.empty((0, 3), np.float32), xyz, PointSet.empty(), xyz]):
        now = 1.0 + 1.5 * k  # 1.5 s steps: tracks survive one empty update, not two
        assert_matches_reference(fast.update(points, (0.1, 0.0, 0.2), now),
                                 ref.update(points, (0.1, 0.0, 0.2), now), k)


PATHS = {
    "small": dict(_RADIX_MIN_POINTS=10 ** 9, _DENSE_MIN_POINTS=10 ** 9, _DENSE_CELLS_PER_CELL=0),
    "radix": dict(_RADIX_MIN_POINTS=0, _DENSE_MIN_POINTS=10 ** 9, _DENSE_CELLS_PER_CELL=0),
    "dense grid": dict(_RADIX_MIN_POINTS=0, _DENSE_MIN_POINTS=0, _DENSE_MAX_CELLS=10 ** 9,
                       _DENSE_CELLS_PER_CELL=10 ** 9),
}


@pytest.mark.parametrize("scene", ["room", "compact", "store"])
def test_every_code_path_gives_the_same_result(scene, monkeypatch):
    if scene == "room":
        points = room(12_000, seed=3)
    elif scene == "compact":  # a small bounding box: one radix pass, a small dense grid
        rng = np.random.default_rng(4)
        points = (rng.random((6_000, 3)) * [1.0, 1.0, 1.0] + [0.4, -0.5, 0.0]).astype(np.float32)
    else:
        points = sparse_store(3)
    results = {}
    for name, knobs in PATHS.items():
        for knob, value in knobs.items():
            monkeypatch.setattr(perception, knob, value)
        for params in (
            PerceptionParams(),
            PerceptionParams(min_voxel_points=2, cluster_cell_voxels=1),
        ):
            fast = Perception(params)
            results.setdefault(name, []).extend(
                fast.update(points, pose, 10.0 + 0.3 * k, MOTIONS[k])
                for k, pose in enumerate(DRIVE[:4])
            )
    for name in ("radix", "dense grid"):
        for a, b in zip(results["small"], results[name], strict=False):
            assert_same_result(a, b)
    assert any(r.obstacles for r in results["small"])


@pytest.mark.parametrize("ignore", [True, False])
def test_one_arc_travel_equals_path_travel(ignore):
    rng = np.random.default_rng(8)
    params = PerceptionParams(ignore_own_footprint=ignore)
    xy = rng.uniform(-2.5, 2.5, (4000, 2))
    xy[:50] = rng.uniform(-0.2, 0.2, (50, 2))  # inside the body
    for k in (0.0, 5e-7, -5e-7, 0.3, -0.3, 1.7, -2.5, 8.0):
        assert np.array_equal(perception._travel(xy, k, params), path_travel(xy, [k], params)[0])


def test_sort_helpers_equal_numpy():
    rng = np.random.default_rng(9)
    for n, bound in ((1, 5), (17, 3), (5000, 1 << 16), (5000, 70_000), (20_000, 1 << 32)):
        values = rng.integers(0, bound, n)
        assert np.array_equal(
            perception._radix_argsort(values, bound), np.argsort(values, kind="stable")
        )
        distinct, inverse, member = perception._unique_inverse(values)
        expected, expected_inverse = np.unique(values, return_inverse=True)
        assert np.array_equal(distinct, expected) and np.array_equal(inverse, expected_inverse)
        assert np.array_equal(values[member], distinct)


def test_component_labels_follow_the_smallest_member():
    rng = np.random.default_rng(10)
    n = 400
    a, b = rng.integers(0, n, 300), rng.integers(0, n, 300)
    labels = perception.connected_components(n, a, b)
    first_of = {}
    for node, label in enumerate(labels.tolist()):
        first_of.setdefault(label, node)
    assert list(first_of) == sorted(first_of) == list(range(len(first_of)))


def test_the_corridor_is_reused_while_the_motion_is_unchanged():
    p = Perception()
    points = room(1_000, seed=1)
    a = p.update(points, (0, 0, 0), 10.0, (0.3, 0.0))
    b = p.update(points, (0, 0, 0), 10.1, (0.3, 0.0))
    c = p.update(points, (0, 0, 0), 10.2, (0.3, 0.3))
    assert b.corridor is a.corridor and c.corridor is not a.corridor
    assert c.corridor.turn_rad_per_m == pytest.approx(1.0)
    with pytest.raises(ValueError):
        a.corridor.polygon[0, 0] = 1.0  # shared between results: read-only
    p.params = PerceptionParams(lookahead_m=0.5)  # new parameters: a new corridor
    d = p.update(points, (0, 0, 0), 10.3, (0.3, 0.3))
    assert d.corridor.length_m == 0.5 and d.params.lookahead_m == 0.5
