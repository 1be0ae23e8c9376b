"""The display-only parts of a PerceptionResult (the obstacle objects, the occupancy grid) are
built when first read: reading them late, never, twice, or from a copy gives what an
immediate read gives."""
from __future__ import annotations

import copy
import dataclasses
import pickle

import numpy as np

from backend.perception import Obstacle, Occupancy, Perception


def scene(shift: float) -> np.ndarray:
    """Two boxes and some floor, moving towards the robot by ``shift`` (odometry frame); the
    same points for the same shift."""
    rng = np.random.default_rng(round(shift * 1000))
    parts = [
        (1.0 - shift, -0.3, 0.0, 1.3 - shift, 0.0, 0.4, 300),
        (2.0 - shift, 0.5, 0.0, 2.2 - shift, 0.9, 0.8, 300),
        (0.3, -1.0, 0.0, 3.0, 1.0, 0.02, 400),
    ]
    return np.concatenate([
        (np.array(lo) + rng.random((n, 3)) * (np.array(hi) - np.array(lo))).astype(np.float32)
        for *lo_hi, n in parts for lo, hi in [(lo_hi[:3], lo_hi[3:])]])


def snapshot(result):
    """Every public field, read now, as plain comparable values."""
    occ = result.occupancy
    return (tuple(dataclasses.astuple(o) for o in result.obstacles), result.clearance_m,
            occ.grid.tobytes(), occ.grid.shape, occ.origin_xy, occ.resolution_m,
            result.blocking_xy.tobytes(), result.n_points, result.n_voxels, result.pose)


def test_results_read_late_or_never_equal_results_read_at_once():
    eager, lazy = Perception(), Perception()
    kept, expected = [], []
    for i in range(12):
        points = scene(0.05 * i)
        pose, now, motion = (0.03 * i, 0.0, 0.01 * i), 1.0 + 0.1 * i, (0.2, 0.1 * (i % 3))
        expected.append(snapshot(eager.update(points, pose, now, motion)))
        kept.append(lazy.update(points, pose, now, motion))  # not read yet
    assert all(snapshot(r) == e for r, e in zip(kept, expected, strict=False))
    assert len({o.id for r in kept for o in r.obstacles}) >= 2  # the tracking was exercised


def test_forced_fields_have_their_types_and_are_computed_once():
    result = Perception().update(scene(0.0), (0.0, 0.0, 0.0), 1.0)
    assert type(result.obstacles) is tuple and all(type(o) is Obstacle for o in result.obstacles)
    assert result.obstacles and result.obstacles is result.obstacles
    assert type(result.occupancy) is Occupancy and result.occupancy is result.occupancy


def test_unread_results_copy_pickle_and_replace_as_values():
    reference = snapshot(Perception().update(scene(0.0), (0.0, 0.0, 0.0), 1.0))
    for make in (lambda r: pickle.loads(pickle.dumps(r)), copy.deepcopy, copy.copy,
                 dataclasses.replace):
        result = Perception().update(scene(0.0), (0.0, 0.0, 0.0), 1.0)
        other = make(result)
        assert type(other.obstacles) is tuple and type(other.occupancy) is Occupancy
        assert snapshot(other) == reference
    # dataclass equality reads (forces) the fields of both sides
    a = Perception().update(scene(0.0), (0.0, 0.0, 0.0), 1.0)
    b = Perception().update(scene(0.0), (0.0, 0.0, 0.0), 1.0)
    assert a.obstacles == b.obstacles and snapshot(a) == snapshot(b)


def test_the_verdict_comes_before_the_clustering_and_the_results_do_not_change():
    plain, early = Perception(), Perception()
    seen_at_verdict = []

    def on_verdict(result):
        # The corridor part is there; the clustering has not run (no track ids handed out yet
        # for this update), so the arbiter gets its input ≈ 70 % of an update sooner.
        seen_at_verdict.append((result.clearance_m, result.blocking_xy.copy(), early._next_id))

    for i in range(10):
        points = scene(0.05 * i)
        pose, now, motion = (0.03 * i, 0.0, 0.01 * i), 1.0 + 0.1 * i, (0.2, 0.1 * (i % 3))
        expected = snapshot(plain.update(points, pose, now, motion))
        ids_before = early._next_id
        got = early.update(points, pose, now, motion, verdict=on_verdict)
        clearance, blocking, next_id = seen_at_verdict[-1]
        assert next_id == ids_before and clearance == got.clearance_m
        assert np.array_equal(blocking, got.blocking_xy)
        assert snapshot(got) == expected  # obstacles and tracks exactly as without the callback
    assert early._next_id > 2  # new tracks were made along the way


def test_reading_obstacles_from_another_thread_during_the_verdict_runs_the_clustering_once():
    import threading

    plain, early = Perception(), Perception()
    for i in range(6):
        points = scene(0.05 * i)
        pose, now = (0.03 * i, 0.0, 0.0), 1.0 + 0.1 * i
        expected = snapshot(plain.update(points, pose, now))
        read = {}

        def on_verdict(result, read=read):
            # A GUI thread reads the obstacles while the link thread is still in the update:
            # it waits for (or does) the clustering; the link thread must not do it again.
            reader = threading.Thread(target=lambda: read.update(obstacles=result.obstacles))
            reader.start()
            reader.join(5)

        got = early.update(points, pose, now, verdict=on_verdict)
        assert read["obstacles"] == got.obstacles
        assert snapshot(got) == expected  # tracks updated once: ids as in the plain run
