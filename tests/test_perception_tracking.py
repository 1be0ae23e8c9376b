"""The vectorised track matcher against the plain greedy loop it replaced.

The reference below is the previous matcher: every cluster × track pair's box gap and centroid
distance in Python floats, the pairs within ``match_distance_m`` sorted by cost (ties: cluster
order, then track order) and taken greedily.  On random boxes — continuous ones and boxes on a
coarse grid, where overlaps (gap 0) and equal costs are common — the new matcher must give the
same ids, first-seen times and surviving tracks.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from backend.perception import PerceptionParams, tracking
from backend.perception.tracking import Tracker, _footprints_to_odom, _greedy_match, _Tracks


def reference_assignment(centroid, lo, hi, tracks: _Tracks, md: float) -> list[int]:
    """Track index each cluster takes (-1: none), by the old loop over all pairs."""
    pairs = []
    for r in range(len(lo)):
        for k in range(len(tracks.ids)):
            gx = max(lo[r, 0] - tracks.hi[k, 0], tracks.lo[k, 0] - hi[r, 0])
            gy = max(lo[r, 1] - tracks.hi[k, 1], tracks.lo[k, 1] - hi[r, 1])
            gx, gy = max(gx, 0.0), max(gy, 0.0)
            gap = math.sqrt(gx * gx + gy * gy)
            if gap <= md:
                dx = centroid[r, 0] - tracks.centroid[k, 0]
                dy = centroid[r, 1] - tracks.centroid[k, 1]
                pairs.append((gap + 1e-3 * math.sqrt(dx * dx + dy * dy), r, k))
    pairs.sort(key=lambda p: p[0])  # stable: equal costs stay in (cluster, track) order
    taken_by = [-1] * len(lo)
    taken = set()
    for _, r, k in pairs:
        if taken_by[r] < 0 and k not in taken:
            taken_by[r] = k
            taken.add(k)
    return taken_by


def random_boxes(rng, n, grid: bool):
    """Robot-frame (centroid, lo, hi) of n boxes (K, 3) in a 4 m square."""
    if grid:  # 5 cm steps: many touching / overlapping boxes and equal costs
        lo = rng.integers(-40, 40, (n, 3)) * 0.05
        size = rng.integers(0, 6, (n, 3)) * 0.05
    else:
        lo = rng.uniform(-2.0, 2.0, (n, 3))
        size = rng.exponential(0.3, (n, 3))
    hi = lo + size
    centroid = lo + size * rng.uniform(0, 1, (n, 3))
    if grid:
        centroid = np.round(centroid / 0.05) * 0.05
    return centroid, lo, hi


def tracker_with_tracks(rng, n, grid, pose, now) -> Tracker:
    """A tracker whose tracks are n random boxes first seen at random times."""
    t = Tracker()
    centroid, lo, hi = random_boxes(rng, n, grid)
    c2, lo2, hi2 = _footprints_to_odom(centroid, lo, hi, pose)
    ids = np.arange(100, 100 + n, dtype=np.int64)
    t.tracks = _Tracks(ids, c2, lo2, hi2, rng.uniform(0, now, n), np.full(n, now - 0.1))
    t.next_id = 100 + n
    return t


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_clusters=st.integers(0, 60),
    n_tracks=st.integers(0, 60),
    grid=st.booleans(),
    md=st.sampled_from([0.0, 0.05, 0.15, 0.5, 2.0]),
    heading=st.sampled_from([0.0, 0.7, -2.1]),
    loop_pairs=st.sampled_from([0, 32, 10**9]),
    matrix_pairs=st.sampled_from([0, 10**9]),
)
def test_match_equals_the_old_greedy_loop(
    seed, n_clusters, n_tracks, grid, md, heading, loop_pairs, matrix_pairs
):
    rng = np.random.default_rng(seed)
    pose, now = (0.3, -0.2, heading), 5.0
    params = PerceptionParams(match_distance_m=md)
    tracker = tracker_with_tracks(rng, n_tracks, grid, pose, now)
    old_tracks = tracker.tracks
    centroid, lo, hi = random_boxes(rng, n_clusters, grid)
    expected = reference_assignment(*_footprints_to_odom(centroid, lo, hi, pose), old_tracks, md)

    saved = tracking._GREEDY_LOOP_PAIRS, tracking._MATRIX_PAIRS
    tracking._GREEDY_LOOP_PAIRS = loop_pairs  # 0: bulk rounds only; 10**9: the loop only
    tracking._MATRIX_PAIRS = matrix_pairs  # 0: the grid screen; 10**9: the matrix screen
    try:
        ids, first_seen = tracker.match(centroid, lo, hi, pose, now, params)
    finally:
        tracking._GREEDY_LOOP_PAIRS, tracking._MATRIX_PAIRS = saved

    fresh = 100 + n_tracks
    for r, k in enumerate(expected):
        if k >= 0:
            assert ids[r] == old_tracks.ids[k] and first_seen[r] == old_tracks.first_seen[k]
        else:
            assert ids[r] >= fresh and first_seen[r] == now
    new_ids = [i for i, k in zip(ids.tolist(), expected, strict=True) if k < 0]
    assert new_ids == list(range(fresh, fresh + len(new_ids)))  # fresh ids in cluster order
    unclaimed = sorted(set(range(n_tracks)) - set(expected))
    assert tracker.tracks.ids.tolist() == ids.tolist() + old_tracks.ids[unclaimed].tolist()


def plain_greedy(rows, cols, cost):
    """Pairs taken cheapest first, equal costs by row, then column."""
    taken_r, taken_c, out = set(), set(), []
    for _, r, c in sorted(zip(cost.tolist(), rows.tolist(), cols.tolist(), strict=True)):
        if r not in taken_r and c not in taken_c:
            taken_r.add(r)
            taken_c.add(c)
            out.append((r, c))
    return sorted(out)


@pytest.mark.parametrize("loop_pairs", [0, 32])
@pytest.mark.parametrize("seed", range(6))
def test_bulk_greedy_equals_the_loop_on_dense_ties_and_chains(seed, loop_pairs, monkeypatch):
    monkeypatch.setattr(tracking, "_GREEDY_LOOP_PAIRS", loop_pairs)
    rng = np.random.default_rng(seed)
    n = 80
    # Dense random pairs with few distinct costs (many ties) …
    rows, cols = rng.integers(0, n, 600), rng.integers(0, n, 600)
    cost = rng.integers(0, 5, 600).astype(float)
    # … and a chain where each pair undercuts the one before (one winner per bulk round).
    chain = np.arange(60)
    rows = np.concatenate((rows, n + chain // 2))
    cols = np.concatenate((cols, n + (chain + 1) // 2))
    cost = np.concatenate((cost, 100.0 - chain))
    won_r, won_c = _greedy_match(rows, cols, cost, 2 * n, 2 * n)
    assert sorted(zip(won_r.tolist(), won_c.tolist(), strict=True)) == plain_greedy(
        rows, cols, cost
    )


def test_a_cluster_keeps_the_id_of_the_track_it_overlaps_as_it_grows():
    tracker, params = Tracker(), PerceptionParams()
    lo, hi = np.array([[1.0, 0.0, 0.0]]), np.array([[1.2, 0.2, 0.3]])
    first, _ = tracker.match((lo + hi) / 2, lo, hi, (0.0, 0.0, 0.0), 1.0, params)
    hi2 = np.array([[1.6, 0.2, 0.3]])  # more of it came into view
    again, seen = tracker.match((lo + hi2) / 2, lo, hi2, (0.0, 0.0, 0.0), 1.1, params)
    assert again.tolist() == first.tolist() and seen.tolist() == [1.0]
