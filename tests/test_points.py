"""Point storage: ring-buffer order and bounds, filters, dropping, thread safety, latest scan."""

import threading

import numpy as np
import pytest

from backend.points import KIND_MIRRORED, KIND_PLANAR, PointBuffer


def rows(values):
    """Points whose three coordinates all equal the given values (so order is easy to check)."""
    v = np.asarray(values, np.float32)
    return np.repeat(v[:, None], 3, axis=1)


def test_append_and_snapshot_keep_order_and_attributes():
    buf = PointBuffer(10)
    buf.append(rows([1, 2, 3]), t=np.array([0.1, 0.2, 0.3]), sweep=4, kind=KIND_MIRRORED)
    buf.append(rows([4]), t=0.4, sweep=5, kind=KIND_PLANAR)
    snap = buf.snapshot()
    assert len(buf) == len(snap) == 4
    np.testing.assert_array_equal(snap.xyz[:, 0], [1, 2, 3, 4])
    np.testing.assert_array_equal(snap.t, [0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(snap.sweep, [4, 4, 4, 5])
    np.testing.assert_array_equal(snap.kind, [0, 0, 0, 1])
    assert (snap.xyz.dtype, snap.t.dtype, snap.sweep.dtype, snap.kind.dtype) == (
        np.float32, np.float64, np.uint32, np.uint8)


def test_wrap_around_keeps_the_newest_in_order():
    buf = PointBuffer(5)
    for start in range(0, 12, 3):  # 4 batches of 3 → 12 points through a ring of 5
        values = np.arange(start, start + 3)
        buf.append(rows(values), t=values.astype(float))
    snap = buf.snapshot()
    assert len(buf) == 5
    np.testing.assert_array_equal(snap.t, [7, 8, 9, 10, 11])
    np.testing.assert_array_equal(snap.xyz[:, 2], [7, 8, 9, 10, 11])


def test_batch_larger_than_capacity_keeps_its_tail():
    buf = PointBuffer(4)
    buf.append(rows([100]), t=0.0)
    values = np.arange(10)
    buf.append(rows(values), t=values.astype(float), sweep=values)
    snap = buf.snapshot()
    np.testing.assert_array_equal(snap.t, [6, 7, 8, 9])
    np.testing.assert_array_equal(snap.sweep, [6, 7, 8, 9])


def test_memory_stays_bounded():
    buf = PointBuffer(1000)
    arrays_before = [buf._xyz, buf._t, buf._sweep, buf._kind]
    for i in range(200):
        buf.append(np.zeros((37, 3)), t=float(i))
    assert len(buf) == 1000
    assert [buf._xyz, buf._t, buf._sweep, buf._kind] == arrays_before  # same preallocated arrays
    assert buf._xyz.shape == (1000, 3)


def test_snapshot_is_a_copy():
    buf = PointBuffer(4)
    buf.append(rows([1, 2]), t=0.0)
    snap = buf.snapshot()
    snap.xyz[:] = -1
    assert buf.snapshot().xyz[0, 0] == 1


def test_max_age_and_kind_filters():
    buf = PointBuffer(100)
    t = np.arange(10, dtype=float)
    buf.append(rows(t), t=t, kind=np.where(t % 2 == 0, KIND_MIRRORED, KIND_PLANAR))
    np.testing.assert_array_equal(buf.snapshot(max_age=2.5).t, [7, 8, 9])  # relative to newest
    np.testing.assert_array_equal(buf.snapshot(max_age=2.0, now=5.0).t, [3, 4, 5, 6, 7, 8, 9])
    np.testing.assert_array_equal(buf.snapshot(kind=KIND_PLANAR).t, [1, 3, 5, 7, 9])
    np.testing.assert_array_equal(buf.snapshot(max_age=4, kind=KIND_MIRRORED).t, [6, 8])
    assert len(PointBuffer(3).snapshot(max_age=1.0)) == 0


def test_drop_older_than_across_the_wrap():
    buf = PointBuffer(6)
    buf.append(rows(range(4)), t=np.arange(4.0))
    buf.append(rows(range(4, 8)), t=np.arange(4.0, 8.0))  # wraps: stored 2..7
    assert buf.drop_older_than(5.0) == 3
    np.testing.assert_array_equal(buf.snapshot().t, [5, 6, 7])
    assert buf.drop_older_than(100.0) == 3
    assert len(buf) == 0
    buf.append(rows([9]), t=9.0)  # still usable afterwards
    np.testing.assert_array_equal(buf.snapshot().t, [9])


def test_clear_and_bad_capacity():
    buf = PointBuffer(3)
    buf.append(rows([1, 2]), t=1.0)
    buf.clear()
    assert len(buf) == 0 and len(buf.snapshot()) == 0
    with pytest.raises(ValueError):
        PointBuffer(0)


def test_concurrent_append_and_snapshot_never_tear():
    """One thread appends batches whose every field encodes the batch number; another snapshots.
    Every snapshot must have equal-length arrays, rows whose fields agree, and time in order."""
    buf = PointBuffer(997)  # prime, so batches straddle the wrap at changing places
    batches = 3000
    done = threading.Event()
    problems = []

    def writer():
        for i in range(batches):
            n = 1 + i % 50
            buf.append(np.full((n, 3), i, np.float32), t=float(i), sweep=i, kind=i % 2)
        done.set()

    def reader():
        for _ in range(100_000):  # bounded; normally ends when the writer does
            snap = buf.snapshot()
            lengths = {len(snap.xyz), len(snap.t), len(snap.sweep), len(snap.kind)}
            if len(lengths) != 1 or len(snap) > buf.capacity:
                problems.append(f"lengths {lengths}")
            elif len(snap) and not (
                np.all(snap.xyz == snap.t[:, None]) and np.all(snap.sweep == snap.t)
                and np.all(snap.kind == snap.sweep % 2) and np.all(np.diff(snap.t) >= 0)
            ):
                problems.append("torn rows")
            if problems or done.is_set():
                return

    threads = [threading.Thread(target=writer), threading.Thread(target=reader)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=30)
    assert not any(th.is_alive() for th in threads)
    assert problems == []
    assert len(buf) == buf.capacity
    assert buf.snapshot().t[-1] == batches - 1


def test_snapshot_max_points_strides_the_age_window_under_the_lock():
    buf = PointBuffer(1000)
    t = np.arange(1500, dtype=float)                      # wraps: points 500 … 1499 kept
    xyz = np.stack((t, np.zeros_like(t), np.zeros_like(t)), axis=1).astype(np.float32)
    buf.append(xyz, t, sweep=0, kind=0)
    full = buf.snapshot(max_age=399.5, now=1499.0)        # t ≥ 1099.5 → 400 points
    assert len(full) == 400 and full.t[0] == 1100 and full.t[-1] == 1499
    few = buf.snapshot(max_age=399.5, now=1499.0, max_points=100)
    assert len(few) == 100 and few.t[-1] == 1499           # the newest is always kept
    assert few.strided_from == 400 and few.represented == 400 and full.represented == 400
    assert np.all(np.diff(few.t) == 4) and few.t[0] >= 1100  # evenly strided, inside the window
    np.testing.assert_array_equal(few.xyz[:, 0], few.t)   # rows stay together
    assert len(buf.snapshot(max_points=10_000)) == 1000   # under the budget: everything
    ones = buf.snapshot(max_points=1)
    assert len(ones) == 1 and ones.t[0] == 1499


def test_scalar_and_array_columns_store_the_same_across_wraps_and_overflow():
    # append() writes scalar t / sweep / kind as fills: the same store as the broadcast arrays,
    # through the ring's wrap and a batch larger than the capacity
    rng = np.random.default_rng(3)
    scalar, arrays = PointBuffer(50), PointBuffer(50)
    for k, n in enumerate((7, 30, 20, 1, 64, 13, 49, 50, 3)):
        xyz = rng.normal(size=(n, 3)).astype(np.float32)
        t, sweep, kind = 0.5 * k, k + 1, k % 2
        scalar.append(xyz, t, sweep=sweep, kind=kind)
        arrays.append(
            xyz, np.full(n, t), sweep=np.full(n, sweep, np.uint32), kind=np.full(n, kind, np.uint8)
        )
        a, b = scalar.snapshot(), arrays.snapshot()
        assert len(a) == len(b) == min(50, len(a))
        for name in ("xyz", "t", "sweep", "kind"):
            x, y = getattr(a, name), getattr(b, name)
            assert x.dtype == y.dtype and np.array_equal(x, y), (k, name)
        assert a.t[-1] == t and a.sweep[-1] == sweep and a.kind[-1] == kind


def test_snapshot_then_equals_concatenating_the_two_sets():
    # snapshot(then=extra) is snapshot() followed by appending extra, column by column and
    # dtype for dtype, through the ring's wrap, with an age window and a kind filter
    from backend.points import PointSet
    rng = np.random.default_rng(8)
    buf = PointBuffer(40)
    extra = PointSet(rng.normal(size=(6, 3)).astype(np.float32), np.full(6, 2.5),
                     np.full(6, 9, np.uint32), np.full(6, KIND_PLANAR, np.uint8))
    for k in range(9):
        buf.append(
            rng.normal(size=(11, 3)).astype(np.float32), 0.5 * k, sweep=k, kind=KIND_MIRRORED
        )
        for kwargs in (
            {},
            {"max_age": 1.2, "now": 0.5 * k},
            {"kind": KIND_PLANAR},
            {"max_age": 0.0, "now": 99.0},
        ):
            got = buf.snapshot(then=extra, **kwargs)
            plain = buf.snapshot(**{a: v for a, v in kwargs.items() if a != "kind"})
            want = PointSet(
                *(
                    np.concatenate((getattr(plain, f), getattr(extra, f)))
                    for f in ("xyz", "t", "sweep", "kind")
                )
            )
            if "kind" in kwargs:
                want = want.select(want.kind == kwargs["kind"])
            for f in ("xyz", "t", "sweep", "kind"):
                assert getattr(got, f).dtype == getattr(want, f).dtype
                assert np.array_equal(getattr(got, f), getattr(want, f)), (k, kwargs, f)
        assert not np.shares_memory(buf.snapshot(max_age=0.0, now=99.0, then=extra).xyz, extra.xyz)
