"""RobotSession for a fleet: the ingest path's shortcuts give the same points as the plain path,
and perception runs where a verdict is needed. Driven by hand with a set clock: nothing sleeps."""
import numpy as np
import pytest
from test_session import HandLink, feed, robot_frames

from backend import protocol as p
from backend.geometry import Mount, to_odom
from backend.links import LinkState
from backend.session import RobotSession


def connected_session(mount=None, **kw):
    link = HandLink(mount=mount)
    session = RobotSession(link, **kw)
    session.on_link_state(LinkState.CONNECTED, "by hand")
    return link, session


def _chunk_points(mount, chunk, pose):
    """What a chunk alone gives: its samples, no-returns dropped, to the odometry frame at pose."""
    d = chunk.distance_mm()
    hit = d > 0
    beta = chunk.beta_q6()[hit].astype(np.float32) * np.float32(np.pi / (180 * 64))
    xyz = mount.planar_from_samples(beta, d[hit].astype(np.float32) * np.float32(0.001))
    return to_odom(xyz, *pose)


def test_planar_rotation_is_built_once_yet_each_chunk_keeps_its_own_pose():
    mount = Mount(x=0.05, y=-0.02, height=0.2)
    link, s = connected_session(mount=mount)
    betas = np.arange(30 * 64, 210 * 64, 64)     # 180 samples: three chunks of 60
    dist = 1500 + (np.arange(len(betas)) * 7) % 900
    dist[[3, 70, 150]] = 0                        # no-returns in every chunk
    chunks = [
        p.PlanarScan.from_samples(
            4,
            k,
            p.PlanarFlag.LAST_CHUNK if k == 2 else 0,
            betas[60 * k : 60 * k + 60],
            dist[60 * k : 60 * k + 60],
        )
        for k in range(3)
    ]
    poses = [(0.0, 0.0, 0.0), (0.25, -0.1, 0.3), (0.25, -0.1, 0.3)]
    seq = 0
    for k, chunk in enumerate(chunks):
        x, y, h = poses[k]
        odo = p.Odometry(k * 100, round(x * 1000), round(y * 1000), round(h * 1000))
        feed(s, link, robot_frames([odo, chunk], first_seq=seq), t=0.1 * (k + 1))
        seq += 2
        if k < 2:
            assert s.planar.get() is None            # nothing published before the last chunk
    scan = s.planar.get()
    expected = np.concatenate(
        [_chunk_points(mount, c, pose) for c, pose in zip(chunks, poses, strict=False)]
    )
    assert scan.rotation == 4 and scan.t == 0.1
    assert np.array_equal(scan.xyz, expected)        # bit for bit what chunk-by-chunk gives
    assert s.stats().planar_scans == 1 and s.stats().planar_points == 177


def test_an_unfinished_rotation_is_published_when_the_next_begins_and_dropped_on_a_boot():
    link, s = connected_session()
    betas = np.arange(40 * 64, 100 * 64, 64)
    dist = np.full(len(betas), 1000)
    feed(s, link, robot_frames([p.PlanarScan.from_samples(1, 0, 0, betas, dist)]), t=0.1)
    feed(
        s, link, robot_frames([p.PlanarScan.from_samples(2, 0, 0, betas, dist)], first_seq=1), t=0.2
    )
    scan = s.planar.get()
    assert scan.rotation == 1 and len(scan.xyz) == 60
    assert s.stats().planar_scans == 0                # not a complete (last-flagged) rotation
    # a boot drops the half-collected rotation 2: rotation 3's last chunk is published alone
    feed(s, link, robot_frames([p.Error(p.ErrorCode.RESET, 0)], first_seq=2), t=0.3)
    assert s.planar.get() is None
    feed(
        s,
        link,
        robot_frames(
            [p.PlanarScan.from_samples(2, 1, p.PlanarFlag.LAST_CHUNK, betas[:10], dist[:10])],
            first_seq=3,
        ),
        t=0.4,
    )
    assert len(s.planar.get().xyz) == 10


# -- ticks on demand: on_tick says when it next has something due -----------------------------

def test_on_tick_returns_the_next_deadline_of_its_timers():
    link, s = connected_session()
    # drive (50 ms) before perception (100 ms), heartbeat (200 ms)
    assert s.on_tick(0.0) == pytest.approx(0.05)
    # drive and perception floor both at 0.1
    assert s.on_tick(0.05) == pytest.approx(0.1)
    link.t = 0.07
    s.set_config(p.ScanConfig(-3000, 3000, 0, 2000, 100, 20, 2, 1))   # the retry is due at 0.57
    assert s.on_tick(0.1) == pytest.approx(0.15)
    for t in (0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5):
        assert s.on_tick(t) == pytest.approx(t + 0.05)
    assert [type(m).__name__ for m in link.take_sent()].count("ConfigSet") == 1
    # the retry comes before the next drive
    assert s.on_tick(0.55) == pytest.approx(0.57)
    s.on_tick(0.57)
    assert [type(m).__name__ for m in link.take_sent()].count("ConfigSet") == 1  # resent


class CountingSession(RobotSession):
    def _bench_init(self):
        self.update_times = []

    def update_perception(self, t):
        self.update_times.append(t)
        return super().update_perception(t)


def _slice_every(s, link, times, seq0=0):
    for k, t in enumerate(times):
        feed(
            s,
            link,
            robot_frames(
                [
                    p.ScanSlice.from_samples(
                        k & 0xFFFF, 0, 0, 1000, 1000, np.array([0, 64]), np.array([1500, 1600])
                    )
                ],
                first_seq=seq0 + k,
            ),
            t=t,
        )
        s.on_tick(t)


def test_perception_on_demand_follows_auto_mode_and_viewers():
    link = HandLink()
    s = CountingSession(link, perception_idle_period_s=1.0, name="robot-a")
    s._bench_init()
    s.on_link_state(LinkState.CONNECTED, "by hand")
    assert not s.perception_needed
    times = [round(0.1 * k, 3) for k in range(1, 31)]          # a slice batch every 100 ms for 3 s
    _slice_every(s, link, times)
    idle_updates = len(s.update_times)
    assert 2 <= idle_updates <= 4                               # the 1 s floor only, not 30 batches
    assert s.stats().perception_updates == idle_updates         # what a fleet monitor counts
    s.arbiter.engage_auto(3.0)
    assert s.perception_needed
    s.on_tick(3.0)
    assert s.update_times[-1] == 3.0                            # AUTO gets a verdict at once
    before = len(s.update_times)
    _slice_every(s, link, [round(3.0 + 0.1 * k, 3) for k in range(1, 11)], seq0=30)
    # every batch (≥ 50 ms apart) in AUTO
    assert len(s.update_times) - before >= 10
    s.arbiter.stop(4.0)
    assert not s.perception_needed
    release = s.want_perception()                               # a viewer opens the obstacles panel
    assert s.perception_needed
    release()
    release()                                                   # releasing twice counts once
    assert not s.perception_needed and s.perception_cadence.viewers == 0


def test_without_an_idle_period_perception_is_always_at_full_rate():
    link = HandLink()
    s = CountingSession(link)
    s._bench_init()
    s.on_link_state(LinkState.CONNECTED, "by hand")
    _slice_every(s, link, [round(0.1 * k, 3) for k in range(1, 21)])
    # the terminal's behaviour, unchanged
    assert s.perception_needed and len(s.update_times) >= 20
    assert s.stats().perception_updates == len(s.update_times)
