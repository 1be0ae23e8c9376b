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
the exponent is the slope of log(time) over log(points).
"""
from __future__ import annotations

import math

import numpy as np

from .harness import Context, NotAvailable, repeat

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
        legs.append(box_surface(counts["table"] // 16 + 1, (lx - 0.02, ly - 0.02, 0), (lx + 0.02, ly + 0.02, 0.38)))
    parts += [top, *legs]
    for cx, cy, h in ((-1.5, 1.2, 0.3), (-2.0, -1.5, 0.6), (0.8, 2.5, 0.25), (2.8, -2.2, 1.0)):
        parts.append(box_surface(counts["boxes"] // 4 + 1, (cx - 0.2, cy - 0.2, 0), (cx + 0.2, cy + 0.2, h)))
    angle = rng.uniform(0, 2 * math.pi, counts["planar"])
    radius = np.minimum(3.9 / np.maximum(np.abs(np.cos(angle)), np.abs(np.sin(angle))), 3.9)
    parts.append(np.column_stack((radius * np.cos(angle), radius * np.sin(angle), np.full(angle.size, 0.15))))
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
    """(seconds per update, store size) of a session's own store after 8 s of the demo robot."""
    from backend.gateway import Gateway

    with Gateway() as gateway:
        session = gateway.connect("sim://demo", speed="max", start=False)
        session.link.stop_at = 8.0
        session.start()
        if not session.link.wait(60):
            raise NotAvailable("the virtual robot did not finish 8 simulated seconds in 60 s")
        t = session.snapshot(points=False).t
        result = session.update_perception(t)
        return repeat(lambda: session.update_perception(t), repeats, min_time=0.0), result.n_points


def run(ctx: Context) -> None:
    try:
        from backend.perception import Perception
        from backend.points import PointSet
    except ImportError as exc:
        raise NotAvailable(f"backend.perception: {exc}") from None
    r = ctx.result
    sizes = ctx.pick([10_000, 30_000, 100_000, 300_000], [10_000, 30_000, 100_000, 300_000, 1_000_000])
    repeats = ctx.pick(3, 7)
    rows, times = [], []
    try:
        seconds, n_store = session_store_update(repeats * 3)
        ms = r.metric("session_store_update_ms", [s * 1000 for s in seconds], "ms")
        r.note(f"the session's own store after 8 s of the demo robot: {n_store} points, {ms.text()} per update")
    except ImportError as exc:
        r.note(f"session store case not available: {exc}")
    for n in sizes:
        xyz, t, sweep, kind = scene_cloud(n)
        points = PointSet(xyz, t, sweep, kind)
        perception = Perception()
        result = perception.update(points, (0.0, 0.0, 0.0), 10.0)
        if not result.obstacles:
            raise AssertionError(f"perception found no obstacle in the synthetic room of {n} points")
        seconds = repeat(lambda perception=perception, points=points:
                         perception.update(points, (0.0, 0.0, 0.0), 10.0), repeats, min_time=0.0)
        ms = r.metric(f"update_ms_{n // 1000}k", [s * 1000 for s in seconds], "ms")
        times.append(ms.median / 1000)
        rows.append({"points": n, "update (ms)": ms, "ns/point": ms.median * 1e6 / n,
                     "obstacles": len(result.obstacles), "voxels": result.n_voxels})
        ctx.log(f"{n} points: {ms.text()}")
    per_point_10k = times[0] / sizes[0]
    for row, s, n in zip(rows, times, sizes, strict=False):
        row["cost/point vs 10k"] = (s / n) / per_point_10k
    r.table("update time by store size", rows)
    slope = float(np.polyfit(np.log(sizes), np.log(times), 1)[0])
    r.exact("growth_exponent", slope, "")
    r.note(f"time ∝ points^{slope:.2f} (1 = linear) between {sizes[0]} and {sizes[-1]} points")
    at_100k = r.metrics["update_ms_100k"].median
    r.goal("update at 100 k points within one A1 rotation (133 ms)", at_100k, 133.0, False, "ms")
    r.goal("update at 10 k points ≤ the paper's 7.42 ms per scan", r.metrics["update_ms_10k"].median,
           PAPER_PROCESSING_MS, False, "ms")
    if "session_store_update_ms" in r.metrics:
        r.goal("update of the session's store ≤ 2 ms (the latency budget)",
               r.metrics["session_store_update_ms"].median, 2.0, False, "ms")
