"""Obstacle extraction time per update vs point count (10 k … 1 M points): how the cost grows.

`backend.perception.Perception.update` on synthetic scene-like clouds: a room of 8 × 8 m
with 2 m walls, floor returns, a table (top at 0.40 m on four legs — the paper's case), a
few boxes and the planar ring at LIDAR height, all inside the 4 m processing square, with
1 cm noise, point times within the last 3 s and sweep numbers of the newest two sweeps (so
decay keeps them all).  The tracker is kept between repeats, as in a session.

The session's own store is small — two sweeps of the default config plus one planar
rotation: after 8 s of the demo robot ≈ 950 points, ≈ 380 of them in the processing square
(the latency benchmark's pty session holds ≈ 1.3–3 k) — so 10 k is already a long or dense
history; 1 M is stress.  At that size an update is a few hundred NumPy calls on small arrays:
their fixed cost, not the point count, is what the session-store figure measures.
Baseline: the per-point cost at 10 k, so the table shows whether the cost grows linearly;
the exponent is the slope of log(time) over log(points) from 10 k up.

Sparse stores (400 … 5 k points of the same room) come first in the table: there the points
spread over many small clusters, and the cost is per cluster and per NumPy call, not per
point.  The track matcher is timed on its own at 5 k points (236 clusters, as many tracks)
against the plain loop it replaced (every pair's gap, the close pairs sorted and taken
greedily in Python), both on the same captured inputs, interleaved; both must give the same
ids.  The session-store case also reports when the verdict (clearance, blocking columns:
what the arbiter reads) is published within the update.
"""
from __future__ import annotations

import math
import time
from functools import partial
from typing import Any

import numpy as np

from .measure import Context, NotAvailable, paired, repeat

PAPER_PROCESSING_MS = 7.42


def scene_cloud(n: int, seed: int = 0):
    """(xyz float32 (n, 3), t float64, sweep uint32, kind uint8) of a room with a table."""
    rng = np.random.default_rng(seed)
    parts = []

    def box_surface(count, lo, hi):
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        p = rng.uniform(lo, hi, (count, 3))
        face = rng.integers(0, 6, count)
        axis, side = face % 3, face // 3
        p[np.arange(count), axis] = np.where(side == 0, lo[axis], hi[axis])
        return p

    shares = {"floor": 0.30, "walls": 0.35, "table": 0.12, "boxes": 0.13, "planar": 0.10}
    counts = {k: int(n * v) for k, v in shares.items()}
    counts["floor"] += n - sum(counts.values())
    floor = rng.uniform([-3.9, -3.9, 0.0], [3.9, 3.9, 0.02], (counts["floor"], 3))
    parts.append(floor)
    side = rng.integers(0, 4, counts["walls"])
    u = rng.uniform(-3.9, 3.9, counts["walls"])
    z = rng.uniform(0.0, 2.0, counts["walls"])
    wx = np.where(side < 2, np.where(side == 0, 3.9, -3.9), u)
    wy = np.where(side < 2, u, np.where(side == 2, 3.9, -3.9))
    parts.append(np.column_stack((wx, wy, z)))
    top = rng.uniform([1.0, -0.5, 0.38], [2.0, 0.5, 0.40], (counts["table"] * 3 // 4, 3))
    legs = []
    for lx, ly in ((1.05, -0.45), (1.95, -0.45), (1.05, 0.45), (1.95, 0.45)):
        legs.append(
            box_surface(
                counts["table"] // 16 + 1, (lx - 0.02, ly - 0.02, 0), (lx + 0.02, ly + 0.02, 0.38)
            )
        )
    parts += [top, *legs]
    for cx, cy, h in ((-1.5, 1.2, 0.3), (-2.0, -1.5, 0.6), (0.8, 2.5, 0.25), (2.8, -2.2, 1.0)):
        parts.append(
            box_surface(counts["boxes"] // 4 + 1, (cx - 0.2, cy - 0.2, 0), (cx + 0.2, cy + 0.2, h))
        )
    angle = rng.uniform(0, 2 * math.pi, counts["planar"])
    radius = np.minimum(3.9 / np.maximum(np.abs(np.cos(angle)), np.abs(np.sin(angle))), 3.9)
    parts.append(
        np.column_stack((radius * np.cos(angle), radius * np.sin(angle), np.full(angle.size, 0.15)))
    )
    xyz = np.concatenate(parts)[:n]
    xyz += rng.normal(0, 0.01, xyz.shape)
    xyz = xyz.astype(np.float32)
    m = len(xyz)
    kind = np.zeros(m, np.uint8)
    kind[-counts["planar"]:] = 1
    t = 10.0 - rng.uniform(0, 3.0, m)
    sweep = rng.integers(99, 101, m).astype(np.uint32)
    return xyz, t, sweep, kind


def session_store_update(repeats: int):
    """(seconds per update, seconds to the verdict, store size) of a session's own store after
    8 s of the demo robot."""
    from backend.gateway import Gateway

    with Gateway() as gateway:
        session = gateway.connect("sim://demo", speed="max", start=False)
        session.link.stop_at = 8.0
        session.start()
        if not session.link.wait(60):
            raise NotAvailable("the virtual robot did not finish 8 simulated seconds in 60 s")
        t = session.snapshot(points=False).t
        result = session.update_perception(t)
        seconds = repeat(lambda: session.update_perception(t), repeats, min_time=0.0)
        to_verdict = []
        for _ in range(repeats):
            start = time.perf_counter()
            session.update_perception(t)
            # stamped by the verdict
            to_verdict.append(session.perception_cadence.verdict_published - start)
        return seconds, to_verdict, result.n_points


def plain_match(centroid, lo, hi, tracks, md: float) -> list[int]:
    """Track index per cluster (-1: none): the matcher perception had before, a Python loop
    over the close pairs (the baseline of the matcher figure)."""
    t_lo, t_hi = tracks.lo, tracks.hi
    gx = np.maximum(lo[:, None, 0] - t_hi[None, :, 0], t_lo[None, :, 0] - hi[:, None, 0])
    rows, cols = np.nonzero(gx <= md * (1 + 1e-9) + 1e-12)
    gx = np.maximum(gx[rows, cols], 0.0)
    gy = np.maximum(np.maximum(lo[rows, 1] - t_hi[cols, 1], t_lo[cols, 1] - hi[rows, 1]), 0.0)
    gap = np.sqrt(gx * gx + gy * gy)
    close = gap <= md
    rows, cols, gap = rows[close], cols[close], gap[close]
    dx = centroid[rows, 0] - tracks.centroid[cols, 0]
    dy = centroid[rows, 1] - tracks.centroid[cols, 1]
    by_cost = (gap + 1e-3 * np.sqrt(dx * dx + dy * dy)).argsort(kind="stable")
    taken_by, taken = [-1] * len(lo), [False] * len(tracks.ids)
    for r, k in zip(rows[by_cost].tolist(), cols[by_cost].tolist(), strict=True):
        if taken_by[r] < 0 and not taken[k]:
            taken_by[r] = k
            taken[k] = True
    return taken_by


def matcher_case(points, repeats: int):
    """(bulk seconds, plain-loop seconds, clusters) of matching one update's clusters to the
    tracks at steady state: the close pairs and the greedy assignment, from the same
    odometry-frame boxes for both (the part the loop was; the tracks' bookkeeping is common)."""
    from backend.perception import Perception
    from backend.perception.tracking import _close_pairs, _footprints_to_odom, _greedy_match

    perception = Perception()
    perception.update(points, (0.0, 0.0, 0.0), 10.0)
    tracker = perception._tracker
    captured: dict[str, Any] = {}
    bulk_match = tracker.match

    def capture(*args):
        captured["args"], captured["tracks"] = args, tracker.tracks
        return bulk_match(*args)

    # One update's inputs, then the instance's own method again.
    tracker.match = capture  # type: ignore[method-assign]
    perception.update(points, (0.0, 0.0, 0.0), 10.0)
    del tracker.match
    centroid, lo, hi, pose, _, params = captured["args"]
    tracks, md = captured["tracks"], params.match_distance_m
    c, lo2, hi2 = _footprints_to_odom(centroid, lo, hi, pose)

    def bulk():
        rows, cols, gap, ordered = _close_pairs(lo2, hi2, tracks.lo, tracks.hi, md)
        dx = c[rows, 0] - tracks.centroid[cols, 0]
        dy = c[rows, 1] - tracks.centroid[cols, 1]
        cost = gap + 1e-3 * np.sqrt(dx * dx + dy * dy)
        return _greedy_match(rows, cols, cost, len(c), len(tracks.ids), ordered)

    def plain():
        return plain_match(c, lo2, hi2, tracks, md)

    won_r, won_c = bulk()
    expected = plain()
    got = [-1] * len(centroid)
    for r, k in zip(won_r.tolist(), won_c.tolist(), strict=True):
        got[r] = k
    if got != expected:
        raise AssertionError("the bulk track matcher and the plain loop disagree")
    fast, slow = paired(bulk, plain, repeats)
    return fast, slow, len(centroid)


def size_label(n: int) -> str:
    return f"{n // 1000}k" if n >= 1000 and n % 1000 == 0 else str(n)


def run(ctx: Context) -> None:
    try:
        from backend.perception import Perception
        from backend.points import PointSet
    except ImportError as exc:
        raise NotAvailable(f"backend.perception: {exc}") from None
    r = ctx.result
    sparse = ctx.pick([400, 2_000, 5_000], [400, 1_000, 2_000, 5_000])
    dense = [10_000, 30_000, 100_000, 300_000] + ctx.pick([], [1_000_000])
    sizes = sparse + dense
    repeats = ctx.pick(3, 7)
    rows, times = [], []
    try:
        seconds, to_verdict, n_store = session_store_update(repeats * 3)
        ms = r.metric("session_store_update_ms", [s * 1000 for s in seconds], "ms")
        verdict = r.metric("session_store_verdict_ms", [s * 1000 for s in to_verdict], "ms")
        r.note(f"the session's own store after 8 s of the demo robot: {n_store} points, "
               f"{ms.text()} per update, verdict published {verdict.text()} after it starts")
    except ImportError as exc:
        r.note(f"session store case not available: {exc}")
    for n in sizes:
        xyz, t, sweep, kind = scene_cloud(n)
        points = PointSet(xyz, t, sweep, kind)
        perception = Perception()
        result = perception.update(points, (0.0, 0.0, 0.0), 10.0)
        if not result.obstacles:
            raise AssertionError(
                f"perception found no obstacle in the synthetic room of {n} points"
            )
        seconds = repeat(partial(perception.update, points, (0.0, 0.0, 0.0), 10.0), repeats,
                         min_time=0.0)
        ms = r.metric(f"update_ms_{size_label(n)}", [s * 1000 for s in seconds], "ms")
        times.append(ms.median / 1000)
        rows.append({"points": n, "update (ms)": ms, "ns/point": ms.median * 1e6 / n,
                     "obstacles": len(result.obstacles), "voxels": result.n_voxels})
        ctx.log(f"{n} points: {ms.text()}")
    k10 = sizes.index(10_000)
    per_point_10k = times[k10] / sizes[k10]
    for row, s, n in zip(rows, times, sizes, strict=True):
        row["cost/point vs 10k"] = (s / n) / per_point_10k
    r.table("update time by store size", rows)
    slope = float(np.polyfit(np.log(sizes[k10:]), np.log(times[k10:]), 1)[0])
    r.exact("growth_exponent", slope, "")
    r.note(f"time ∝ points^{slope:.2f} (1 = linear) between {sizes[k10]} and {sizes[-1]} points")
    at_100k = r.metrics["update_ms_100k"].median
    r.goal("update at 100 k points within one A1 rotation (133 ms)", at_100k, 133.0, False, "ms")
    r.goal(
        "update at 10 k points ≤ the paper's 7.42 ms per scan",
        r.metrics["update_ms_10k"].median,
        PAPER_PROCESSING_MS,
        False,
        "ms",
    )
    if "session_store_update_ms" in r.metrics:
        r.goal("update of the session's store ≤ 2 ms (the latency budget)",
               r.metrics["session_store_update_ms"].median, 2.0, False, "ms")
    if "session_store_verdict_ms" in r.metrics:
        r.goal("session's store: verdict ≤ 1 ms after the update starts (slice → verdict ≤ 1 ms)",
               r.metrics["session_store_verdict_ms"].median, 1.0, False, "ms")
    matcher_figures(ctx, PointSet)


def matcher_figures(ctx: Context, point_set) -> None:
    """The track matcher at 5 k points against the plain loop (same inputs, interleaved)."""
    r = ctx.result
    xyz, t, sweep, kind = scene_cloud(5_000)
    try:
        fast, slow, n_clusters = matcher_case(point_set(xyz, t, sweep, kind), ctx.pick(5, 15))
    except (ImportError, AttributeError) as exc:  # code before the bulk matcher
        r.note(f"track matcher case not available: {exc}")
        return
    bulk = r.metric("match_ms_5k", [s * 1000 for s in fast], "ms")
    loop = r.metric("match_plain_loop_ms_5k", [s * 1000 for s in slow], "ms")
    ratio = r.metric("match_speedup_5k", [b / a for a, b in zip(fast, slow, strict=True)], "×")
    share = bulk.median / r.metrics["update_ms_5k"].median
    r.note(f"track match at 5 k points ({n_clusters} clusters and tracks): {bulk.text()}; the "
           f"plain loop {loop.text()}: {ratio.text()} (same ids); {share:.0%} of the update")
