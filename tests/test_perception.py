"""Perception on synthetic point sets: clustering, floor, overhangs, corridor, ids, decay."""
from __future__ import annotations

import math

import numpy as np
import pytest

from backend.geometry import to_odom
from backend.perception import (
    CELL_FLOOR,
    CELL_OBSTACLE,
    CELL_OVERHEAD,
    CELL_UNKNOWN,
    Perception,
    PerceptionParams,
    cluster_voxels,
    connected_components,
    neighbour_pairs,
    path_clearance,
    voxel_keys,
)
from backend.points import KIND_MIRRORED, KIND_PLANAR, PointBuffer

RNG = np.random.default_rng(7)


def box_points(lo, hi, n=400, rng=RNG) -> np.ndarray:
    """Points filling an axis-aligned box (robot/odom frame), float32."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return (lo + rng.random((n, 3)) * (hi - lo)).astype(np.float32)


def table(x0=1.0, depth=0.6, half_width=0.4, top=(0.40, 0.45), leg_y=0.6) -> dict[str, np.ndarray]:
    """The paper's low table: top across the path, legs outside a 0.4 m corridor."""
    return {
        "top": box_points((x0, -half_width, top[0]), (x0 + depth, half_width, top[1]), 3000),
        "leg_left": box_points((x0, leg_y, 0.0), (x0 + 0.05, leg_y + 0.05, top[0]), 300),
        "leg_right": box_points((x0, -leg_y - 0.05, 0.0), (x0 + 0.05, -leg_y, top[0]), 300),
    }


def components_by_bfs(n, a, b):
    """Reference labelling: plain breadth-first search."""
    adjacency = [[] for _ in range(n)]
    for i, j in zip(a.tolist(), b.tolist(), strict=False):
        adjacency[i].append(j)
        adjacency[j].append(i)
    label = [-1] * n
    current = 0
    for start in range(n):
        if label[start] >= 0:
            continue
        label[start] = current
        queue = [start]
        while queue:
            node = queue.pop()
            for other in adjacency[node]:
                if label[other] < 0:
                    label[other] = current
                    queue.append(other)
        current += 1
    return np.array(label)


# -- connected components ------------------------------------------------------------------------

@pytest.mark.parametrize("seed", range(8))
def test_connected_components_match_bfs(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 300))
    m = int(rng.integers(0, 2 * n))
    a, b = rng.integers(0, n, m), rng.integers(0, n, m)
    ours = connected_components(n, a, b)
    reference = components_by_bfs(n, a, b)
    # Same partition: labels map one-to-one.
    pairs = set(zip(ours.tolist(), reference.tolist(), strict=False))
    assert len(pairs) == len(set(ours.tolist())) == len(set(reference.tolist()))


def test_connected_components_long_chain_in_reverse_order():
    # A path whose edges point from high to low indices: the worst case for naive propagation.
    n = 2000
    order = np.random.default_rng(1).permutation(n)
    labels = connected_components(n, order[1:], order[:-1])
    assert np.all(labels == 0)


def test_neighbour_pairs_use_26_neighbourhood():
    ijk = np.array([[0, 0, 0], [1, 1, 1], [3, 0, 0], [5, 5, 5], [5, 5, 6]])
    keys = voxel_keys(ijk)
    order = np.argsort(keys)
    a, b = neighbour_pairs(keys[order])
    found = {tuple(sorted((int(order[i]), int(order[j])))) for i, j in zip(a, b, strict=False)}
    assert found == {(0, 1), (3, 4)}


@pytest.mark.parametrize("batch", [True, False])
def test_neighbour_pairs_with_reach_two_match_brute_force(batch, monkeypatch):
    import backend.perception as perception

    if not batch:
        monkeypatch.setattr(perception, "_PAIR_BATCH", 0)  # the one-search-per-offset path
    rng = np.random.default_rng(11)
    ijk = np.unique(rng.integers(-6, 6, (120, 3)), axis=0)
    keys = voxel_keys(ijk)
    order = np.argsort(keys)
    a, b = neighbour_pairs(keys[order], reach=2)
    found = {tuple(sorted((int(order[i]), int(order[j])))) for i, j in zip(a, b, strict=False)}
    chebyshev = np.abs(ijk[:, None, :] - ijk[None, :, :]).max(axis=2)
    expected = {(i, j) for i, j in zip(*np.nonzero(chebyshev <= 2), strict=False) if i < j}
    assert found == expected and len(a) == len(expected)


def test_cluster_cells_bridge_a_one_voxel_gap():
    # Three voxels in a row with one-voxel gaps, and one far away.
    ijk = np.array([[0, 0, 0], [2, 0, 0], [4, 1, 0], [10, 0, 0]])
    touching = cluster_voxels(ijk, 1)
    bridged = cluster_voxels(ijk, 2)
    assert len(set(touching.tolist())) == 4
    assert bridged[0] == bridged[1] == bridged[2] != bridged[3]


# -- obstacles ----------------------------------------------------------------------------------

def test_two_boxes_are_two_obstacles_with_their_bounds():
    p = Perception()
    a = box_points((1.0, -1.0, 0.0), (1.3, -0.7, 0.3))
    b = box_points((1.0, 0.7, 0.0), (1.2, 1.0, 0.5))
    r = p.update(np.vstack((a, b)), (0.0, 0.0, 0.0), now=1.0)
    assert len(r.obstacles) == 2
    by_y = sorted(r.obstacles, key=lambda o: o.centroid[1])
    assert by_y[0].lo[0] == pytest.approx(1.0, abs=0.01) and by_y[0].hi[1] == pytest.approx(
        -0.7, abs=0.01
    )
    assert by_y[1].hi[2] == pytest.approx(0.5, abs=0.01)
    assert by_y[0].lo[2] >= p.params.floor_z_m  # floor band removed from the bounds
    assert sum(o.count for o in r.obstacles) < 800  # the floor part is not counted
    assert all(not o.in_corridor for o in r.obstacles)
    assert math.isinf(r.clearance_m)


def test_a_room_outline_is_a_chain_of_tight_boxes_not_one_room_sized_box():
    """Walls joined at corners are one connected cluster; reported as one box it would cover
    the whole room (and the robot in it)."""
    p = Perception(PerceptionParams(max_obstacle_extent_m=1.0))
    wall_x = box_points((3.0, -2.0, 0.1), (3.05, 2.0, 0.3), 4000)      # ahead, 4 m long
    wall_left = box_points((-1.0, 2.0, 0.1), (3.05, 2.05, 0.3), 4000)  # joined at the corner
    r = p.update(np.vstack((wall_x, wall_left)), (0.0, 0.0, 0.0), now=1.0)
    assert len(r.obstacles) >= 8
    for o in r.obstacles:
        assert o.hi[0] - o.lo[0] <= 1.0 + 1e-6 and o.hi[1] - o.lo[1] <= 1.0 + 1e-6
        # every box hugs a wall: it is thin in one direction
        assert min(o.hi[0] - o.lo[0], o.hi[1] - o.lo[1]) < 0.1
    assert sum(o.count for o in r.obstacles) == 8000
    unsplit = Perception(PerceptionParams(max_obstacle_extent_m=0)).update(
        np.vstack((wall_x, wall_left)), (0.0, 0.0, 0.0), now=1.0)
    assert len(unsplit.obstacles) == 1  # what the split prevents


def test_an_obstacle_smaller_than_the_split_size_is_never_cut():
    p = Perception(PerceptionParams(max_obstacle_extent_m=1.0))
    parts = table(x0=0.95, depth=0.6, half_width=0.4)   # straddles the 1 m grid line
    r = p.update(parts["top"], (0.0, 0.0, 0.0), now=1.0)
    assert len(r.obstacles) == 1 and r.obstacles[0].count == 3000


def test_floor_is_never_an_obstacle_but_is_drawn():
    p = Perception()
    floor = box_points((0.5, -1.0, -0.01), (2.0, 1.0, 0.03), 4000)
    r = p.update(floor, (0.0, 0.0, 0.0), now=0.0)
    assert r.obstacles == ()
    assert math.isinf(r.clearance_m)
    grid = r.occupancy
    cell = grid.cell_of(1.0, 0.0)
    assert grid.grid[cell] == CELL_FLOOR
    assert grid.grid[grid.cell_of(-1.0, 0.0)] == CELL_UNKNOWN


def test_floor_band_is_configurable():
    bump = box_points((1.0, -0.1, 0.0), (1.1, 0.1, 0.08), 300)
    low = Perception(PerceptionParams(floor_z_m=0.05)).update(bump, (0, 0, 0), 0.0)
    high = Perception(PerceptionParams(floor_z_m=0.10)).update(bump, (0, 0, 0), 0.0)
    assert len(low.obstacles) == 1 and np.isfinite(low.clearance_m)
    assert high.obstacles == () and math.isinf(high.clearance_m)


def test_table_top_in_the_path_is_an_obstacle_though_the_floor_is_free():
    parts = table()
    r = Perception().update(np.vstack(list(parts.values())), (0.0, 0.0, 0.0), now=0.0)
    # Front at 0.175 m + half a voxel of caution: the top's near face at 1.0 m.
    assert r.clearance_m == pytest.approx(1.0 - 0.175, abs=0.03)
    top = max(r.obstacles, key=lambda o: o.count)
    assert top.in_corridor
    assert top.lo[2] == pytest.approx(0.40, abs=0.01)
    # Legs touch the top's corners only if they are within a voxel; here they are separate.
    legs = [o for o in r.obstacles if o is not top]
    assert len(legs) == 2 and not any(o.in_corridor for o in legs)
    assert r.occupancy.grid[r.occupancy.cell_of(1.3, 0.0)] == CELL_OBSTACLE


def test_planar_view_of_the_table_sees_only_the_legs():
    # What a planar LIDAR at 0.15 m gets: the legs' cross-sections, nothing in the path.
    parts = table()
    legs = np.vstack((parts["leg_left"], parts["leg_right"]))
    planar = legs[np.abs(legs[:, 2] - 0.15) < 0.02]
    planar[:, 2] = 0.15
    r = Perception().update(planar, (0.0, 0.0, 0.0), now=0.0)
    assert len(r.obstacles) == 2
    assert math.isinf(r.clearance_m)


def test_top_above_the_robot_is_overhead_not_blocking():
    shelf = box_points((1.0, -0.4, 0.70), (1.6, 0.4, 0.75), 2000)
    r = Perception().update(shelf, (0.0, 0.0, 0.0), now=0.0)
    assert len(r.obstacles) == 1 and not r.obstacles[0].in_corridor
    assert math.isinf(r.clearance_m)
    assert r.occupancy.grid[r.occupancy.cell_of(1.3, 0.0)] == CELL_OVERHEAD


def test_sparse_voxels_are_noise_when_asked():
    speck = np.array([[1.0, 0.0, 0.2]], np.float32)
    solid = box_points((1.5, -0.1, 0.1), (1.6, 0.1, 0.3), 500)
    r = Perception(PerceptionParams(min_voxel_points=2)).update(
        np.vstack((speck, solid)), (0, 0, 0), 0.0
    )
    assert r.clearance_m == pytest.approx(1.5 - 0.175, abs=0.03)
    r1 = Perception().update(np.vstack((speck, solid)), (0, 0, 0), 0.0)
    assert r1.clearance_m < 1.0  # a single point blocks when every voxel counts


def test_points_are_brought_into_the_current_robot_frame():
    # Robot at (2, 1) facing +y: a box at odom (2, 2.5) is 1.5 m straight ahead.
    box_odom = box_points((1.9, 2.5, 0.1), (2.1, 2.7, 0.3), 500)
    r = Perception().update(box_odom, (2.0, 1.0, math.pi / 2), now=0.0)
    assert len(r.obstacles) == 1
    o = r.obstacles[0]
    assert o.lo[0] == pytest.approx(1.5, abs=0.01)
    assert o.centroid[1] == pytest.approx(0.0, abs=0.02)
    assert o.in_corridor and r.clearance_m == pytest.approx(1.5 - 0.175, abs=0.03)
    assert r.pose == (2.0, 1.0, pytest.approx(math.pi / 2))


# -- ids, first/last seen ---------------------------------------------------------------------

def test_ids_are_stable_while_the_robot_drives_past():
    p = Perception()
    box_a = box_points((1.5, 0.5, 0.0), (1.8, 0.8, 0.3))
    box_b = box_points((2.5, -0.8, 0.0), (2.8, -0.5, 0.3))
    world = np.vstack((box_a, box_b))
    first = p.update(world, (0.0, 0.0, 0.0), now=1.0)
    ids = {round(o.centroid[1]): o.id for o in first.obstacles}
    for step in range(1, 6):
        x = 0.2 * step
        r = p.update(world, (x, 0.0, 0.05 * step), now=1.0 + 0.1 * step)
        assert len(r.obstacles) == 2
        for o in r.obstacles:
            odom = to_odom(np.array([o.centroid], np.float32), x, 0.0, 0.05 * step)[0]
            assert o.id == ids[round(float(odom[1]))]
            assert o.first_seen == 1.0
    # A new box gets a new id; the old ones keep theirs.
    box_c = box_points((3.0, 0.0, 0.0), (3.2, 0.2, 0.3))
    r = p.update(np.vstack((world, box_c)), (1.0, 0.0, 0.25), now=2.0)
    assert sorted(o.id for o in r.obstacles) == sorted(list(ids.values()) + [3])
    assert r.obstacle(3).first_seen == 2.0


def test_forgotten_ids_are_never_reused():
    p = Perception(PerceptionParams(forget_after_s=0.5))
    box = box_points((1.0, -0.1, 0.0), (1.2, 0.1, 0.3))
    assert p.update(box, (0, 0, 0), now=0.0).obstacles[0].id == 1
    assert p.update(np.empty((0, 3), np.float32), (0, 0, 0), now=1.0).obstacles == ()
    assert p.update(box, (0, 0, 0), now=1.1).obstacles[0].id == 2


def test_last_seen_is_the_newest_point_time():
    buf = PointBuffer(10_000)
    box = box_points((1.0, -0.1, 0.1), (1.2, 0.1, 0.3))
    buf.append(box[:200], t=1.0)
    buf.append(box[200:], t=1.5)
    r = Perception().update(buf.snapshot(), (0, 0, 0), now=1.6)
    assert r.obstacles[0].last_seen == 1.5 and r.obstacles[0].count == 400


# -- decay ----------------------------------------------------------------------------------------

def test_points_decay_by_age():
    buf = PointBuffer(10_000)
    buf.append(box_points((1.0, -0.1, 0.1), (1.2, 0.1, 0.3)), t=0.0, kind=KIND_PLANAR)
    buf.append(box_points((2.0, -0.1, 0.1), (2.2, 0.1, 0.3)), t=3.0, kind=KIND_PLANAR)
    p = Perception(PerceptionParams(max_age_s=2.0))
    r = p.update(buf.snapshot(), (0, 0, 0), now=3.5)
    assert len(r.obstacles) == 1 and r.obstacles[0].lo[0] == pytest.approx(2.0, abs=0.01)


def test_mirrored_points_decay_by_sweep_planar_do_not():
    buf = PointBuffer(10_000)
    buf.append(box_points((1.0, -0.1, 0.3), (1.2, 0.1, 0.4)), t=1.0, sweep=5, kind=KIND_MIRRORED)
    buf.append(box_points((1.0, 1.0, 0.1), (1.2, 1.2, 0.2)), t=1.0, sweep=5, kind=KIND_PLANAR)
    buf.append(box_points((2.0, -0.1, 0.3), (2.2, 0.1, 0.4)), t=1.2, sweep=6, kind=KIND_MIRRORED)
    buf.append(box_points((3.0, -0.1, 0.3), (3.2, 0.1, 0.4)), t=1.4, sweep=7, kind=KIND_MIRRORED)
    p = Perception(PerceptionParams(keep_sweeps=2, max_age_s=10.0))
    r = p.update(buf.snapshot(), (0, 0, 0), now=1.5)
    xs = sorted(round(o.lo[0], 1) for o in r.obstacles)
    assert xs == [1.0, 2.0, 3.0]  # sweep 5's mirrored box is gone; its planar one stays
    assert all(o.lo[2] < 0.2 for o in r.obstacles if round(o.lo[0], 1) == 1.0)


# -- corridor -------------------------------------------------------------------------------------

def test_corridor_follows_the_turn():
    params = PerceptionParams()
    radius = 1.0
    # A post on the left arc of radius 1 m, a quarter turn ahead.
    angle = math.pi / 4
    post_xy = (radius * math.sin(angle), radius * (1 - math.cos(angle)))
    post = box_points(
        (post_xy[0] - 0.02, post_xy[1] - 0.02, 0.1),
        (post_xy[0] + 0.02, post_xy[1] + 0.02, 0.3),
        200,
    )
    p = Perception(params)
    turning = p.update(post, (0, 0, 0), now=0.0, motion=(0.2, 0.2 / radius))
    straight = p.update(post, (0, 0, 0), now=0.1, motion=(0.2, 0.0))
    assert np.isfinite(turning.clearance_m)
    assert turning.clearance_m == pytest.approx(radius * angle - params.front_m, abs=0.08)
    assert turning.obstacles[0].in_corridor
    assert math.isinf(straight.clearance_m)
    # The polygon bends the same way: its far end is to the left.
    assert turning.corridor.polygon[:, 1].max() > 0.4
    assert turning.corridor.turn_rad_per_m == pytest.approx(1.0)


def test_corridor_length_and_height_band():
    params = PerceptionParams(lookahead_m=1.0)
    far = box_points((1.5, -0.1, 0.1), (1.7, 0.1, 0.3))
    r = Perception(params).update(far, (0, 0, 0), now=0.0, motion=(0.3, 0.0))
    assert math.isinf(r.clearance_m)  # beyond the look-ahead
    assert r.corridor.length_m == 1.0
    assert r.corridor.z_min == params.floor_z_m and r.corridor.z_max == pytest.approx(0.55)
    poly = r.corridor.polygon
    assert poly.dtype == np.float32 and poly.shape[1] == 2
    assert poly[:, 0].max() == pytest.approx(params.front_m + 1.0, abs=1e-5)
    assert np.abs(poly[:, 1]).max() == pytest.approx(params.half_width_m, abs=1e-5)


def test_reverse_and_turn_on_the_spot():
    behind = box_points((-0.8, -0.1, 0.1), (-0.6, 0.1, 0.3))
    beside = box_points((0.0, 0.2, 0.1), (0.05, 0.25, 0.3))
    p = Perception()
    fwd = p.update(behind, (0, 0, 0), now=0.0, motion=(0.2, 0.0))
    rev = p.update(behind, (0, 0, 0), now=0.1, motion=(-0.2, 0.0))
    assert math.isinf(fwd.clearance_m)
    assert rev.clearance_m == pytest.approx(0.6 - 0.175, abs=0.03)
    assert rev.corridor.polygon[:, 0].min() < -1.0
    spin = p.update(beside, (0, 0, 0), now=0.2, motion=(0.0, 1.0))
    assert spin.corridor.in_place and spin.clearance_m == 0.0
    assert not spin.spin_clear()
    assert p.update(behind, (0, 0, 0), now=0.3, motion=(0.0, 1.0)).spin_clear()


def test_path_clearance_over_a_fan_of_arcs():
    params = PerceptionParams()
    wall_ahead = np.stack((np.full(41, 1.0), np.linspace(-0.2, 0.2, 41)), axis=1)
    free = path_clearance(wall_ahead, [-2.5, 0.0, 2.5], params)
    assert free[1] == pytest.approx(1.0 - params.front_m)
    # Tight arcs leave the narrow wall aside (or meet it later): never sooner than straight.
    assert free[0] >= free[1] and free[2] >= free[1]
    assert np.all(np.isinf(path_clearance(np.empty((0, 2)), [0.0, 1.0], params)))


def test_planar_scan_and_mirrored_points_share_the_store():
    buf = PointBuffer(10_000)
    # A wall seen only by the planar scan, behind the robot; a box seen only by the mirror.
    wall = np.stack((np.full(200, -1.0), np.linspace(-1, 1, 200), np.full(200, 0.15)), axis=1)
    buf.append(wall, t=1.0, sweep=0, kind=KIND_PLANAR)
    buf.append(box_points((1.0, -0.1, 0.3), (1.2, 0.1, 0.4)), t=1.0, sweep=0, kind=KIND_MIRRORED)
    r = Perception().update(buf.snapshot(), (0, 0, 0), now=1.0)
    wall_parts = [o for o in r.obstacles if o.hi[0] < -0.9]     # 2 m of wall: split at 1 m
    boxes = [o for o in r.obstacles if o.lo[0] > 0.9]
    # (a lone edge point in a third piece falls under min_obstacle_points; it still blocks)
    assert len(wall_parts) == 2 and sum(o.count for o in wall_parts) >= 198
    assert len(boxes) == 1 and boxes[0].lo[2] >= 0.29
    assert r.occupancy.grid[r.occupancy.cell_of(-1.0, 0.5)] == CELL_OBSTACLE


def test_large_store_is_processed_whole():
    n = 300_000
    rng = np.random.default_rng(3)
    side = rng.integers(0, 4, n)
    u, z = rng.uniform(-3.0, 3.0, n), rng.uniform(0.0, 1.0, n)
    x = np.where(side == 0, 3.0, np.where(side == 1, -3.0, u))
    y = np.where(side == 2, 3.0, np.where(side == 3, -3.0, u))
    room = np.stack((x, y, z), axis=1).astype(np.float32)
    r = Perception().update(room, (0, 0, 0), now=0.0)
    # four walls meeting in the corners are one component, reported as ~1 m pieces
    assert len(r.obstacles) >= 20
    assert all(max(o.hi[0] - o.lo[0], o.hi[1] - o.lo[1]) <= 1.0 + 1e-6 for o in r.obstacles)
    assert sum(o.count for o in r.obstacles) == int(np.count_nonzero(z >= 0.05))
    assert r.n_points == n


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="voxel_m"):
        PerceptionParams(voxel_m=0)
    with pytest.raises(ValueError, match="keep_sweeps"):
        PerceptionParams(keep_sweeps=0)


def test_non_finite_points_are_dropped():
    box = box_points((1.0, -0.1, 0.1), (1.2, 0.1, 0.3), 200)
    bad = np.array([[np.nan, 0, 0.2], [1.0, np.inf, 0.2], [1.0, 0.0, np.nan]], np.float32)
    r = Perception().update(np.vstack((box, bad)), (0, 0, 0), now=0.0)
    assert r.n_points == 200 and len(r.obstacles) == 1 and r.obstacles[0].count == 200
