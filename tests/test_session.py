"""RobotSession: decoding, reconstruction, state, counters, periodic output, events.

Most tests drive the session's sink methods directly with a link whose clock the test sets,
so timing is exact and nothing sleeps; one test runs it end to end over a real pty.
"""
import math

import numpy as np
import pytest
from linksupport import Pty, read_available, wait_for

from backend import protocol as p
from backend.control import Mode
from backend.geometry import Mount, to_odom
from backend.links import Link, LinkState, open_link
from backend.points import KIND_MIRRORED
from backend.session import SILENCE_LOST_S, SILENT_PERCEPTION_PERIOD_S, RobotSession


class HandLink(Link):
    """A link the test drives by hand: set `.t`, call the session's sink methods."""

    def __init__(self, uri="hand://robot", mount=None):
        super().__init__(uri)
        self.t = 0.0
        self.mount = mount
        self.sent = bytearray()

    def clock(self):
        return self.t

    def write(self, data):
        self.sent += data

    def take_sent(self):
        msgs = p.decode(bytes(self.sent))
        self.sent.clear()
        return msgs


def robot_frames(messages, first_seq=0):
    enc = p.Encoder(first_seq)
    return b"".join(enc.encode(m) for m in messages)


def make_slice(alpha_cdeg=1000, beta_deg=(-10, -5, 0, 5, 10), dist_mm=(1000, 0, 1200, 1500, 2000),
               flags=0, step=0, rotation=0):
    beta_q6 = np.round(np.asarray(beta_deg, float) * 64).astype(int)
    return p.ScanSlice.from_samples(
        rotation, step, flags, alpha_cdeg, alpha_cdeg, beta_q6, np.asarray(dist_mm)
    )


def connected_session(mount=None, **kw):
    link = HandLink(mount=mount)
    session = RobotSession(link, **kw)
    session.on_link_state(LinkState.CONNECTED, "by hand")
    return link, session


def feed(session, link, data, t):
    link.t = t
    session.on_bytes(data, t)


def test_slice_reconstructs_with_mount_and_pose():
    mount = Mount(mirror_offset=0.06, height=0.2, yaw=0.1, x=0.05)
    link, s = connected_session(mount=mount)
    sl = make_slice()
    feed(s, link, robot_frames([p.Odometry(100, 1500, -250, 785), sl]), t=1.0)
    pts = s.points.snapshot()
    assert len(pts) == 4  # the no-return (0 mm) sample is dropped
    beta = sl.beta_q6()[sl.distance_mm() > 0] / 64.0
    dist = sl.distance_mm()[sl.distance_mm() > 0] / 1000.0
    expected = to_odom(
        mount.points_from_samples(math.radians(10.0), np.radians(beta), dist), 1.5, -0.25, 0.785
    )
    np.testing.assert_allclose(pts.xyz, expected, atol=1e-5)
    assert np.all(pts.kind == KIND_MIRRORED) and np.all(pts.t == 1.0)
    st = s.stats()
    assert (st.slices, st.samples, st.points, st.frames) == (1, 5, 4, 2)
    assert st.bytes_per_sample_wire == pytest.approx((18 + 3 * 5) / 5)


def test_session_uses_the_links_mount():
    mount = Mount(mirror_offset=0.09)
    link, s = connected_session(mount=mount)
    assert s.mount is mount


def test_counters_for_loss_garbage_and_corruption():
    link, s = connected_session()
    frames = [p.encode(make_slice(), seq) for seq in range(6)]
    corrupt = bytearray(frames[3])
    corrupt[12] ^= 0x40
    # 2, 4 never sent
    stream = frames[0] + b"\x00garbage\xff" * 3 + frames[1] + bytes(corrupt) + frames[5]
    feed(s, link, stream, t=0.5)
    st = s.stats()
    assert st.frames == 3 and st.slices == 3
    assert st.frames_lost == 3          # seq 2, 3 (corrupt) and 4
    assert st.frames_corrupt >= 1
    assert st.discarded_bytes >= 27
    assert st.bytes_received == len(stream)


def test_sweep_time_sweeps_and_rates():
    link, s = connected_session()
    t = 0.0
    for rotation in range(30):
        flags = p.SliceFlag.FIRST_OF_SWEEP if rotation % 10 == 0 else 0
        t = rotation * 0.125
        feed(
            s,
            link,
            robot_frames([make_slice(flags=flags, rotation=rotation)], first_seq=rotation),
            t=t,
        )
    st = s.stats()
    assert st.sweeps == 3 and st.sweep_time_s == pytest.approx(1.25)
    assert st.slices_per_s == pytest.approx(8.0, rel=0.1)
    assert st.samples_per_s == pytest.approx(40.0, rel=0.1)
    assert set(s.points.snapshot().sweep) == {1, 2, 3}
    assert st.latency_ms_p50 > 0 and st.latency_ms_p99 >= st.latency_ms_p50


def test_requests_config_on_connect_and_heartbeats_every_200ms():
    link, s = connected_session()
    assert link.take_sent() == [p.Request(p.MsgType.CONFIG_APPLIED)]
    for i in range(101):  # 0 … 1.0 s in 10 ms ticks
        link.t = i * 0.01
        s.on_tick(link.t)
    sent = link.take_sent()
    assert [m.time_ms for m in sent if isinstance(m, p.Heartbeat)] == [0, 200, 400, 600, 800, 1000]
    assert not any(isinstance(m, p.Drive) for m in sent)  # never driven → no DRIVE at all


def tick_range(s, link, start, end):
    out = []
    for i in range(round(start * 100), round(end * 100)):
        link.t = i / 100
        s.on_tick(link.t)
        out += [(link.t, m) for m in link.take_sent() if isinstance(m, p.Drive)]
    return out


def no_ramps(s, hold_s=None):
    """Let the arbiter pass setpoints through exactly (its limits' ramps off) and, with hold_s,
    keep one manual setpoint fresh that long (its stale-input stop is tested in test_control)."""
    s.arbiter.set_limits(max_accel_mm_s2=1e6, max_decel_mm_s2=1e6, max_turn_accel_mrad_s2=1e6)
    if hold_s is not None:
        s.arbiter.manual_timeout_s = hold_s


def test_drive_at_20hz_then_zero_tail():
    link, s = connected_session()
    no_ramps(s, hold_s=2.0)
    link.take_sent()
    s.drive(300, -150)
    moving = tick_range(s, link, 0.0, 1.0)
    assert len(moving) == 20 and all(m == p.Drive(300, -150, p.DriveMode.MANUAL) for _, m in moving)
    s.arbiter.stop(link.t)  # → IDLE: zeros for 0.5 s, then nothing (MANUAL keeps sending zeros)
    tail = tick_range(s, link, 1.0, 2.0)
    assert tail and all(m.speed_mm_s == 0 and m.turn_mrad_s == 0 for _, m in tail)
    assert tail[-1][0] <= 1.0 + 0.5 + 0.011 and 9 <= len(tail) <= 12


def test_estop_refuses_drive():
    link, s = connected_session()
    no_ramps(s)
    link.take_sent()
    events = []
    s.events.subscribe(events.append)
    s.estop(True)
    s.drive(200, 0)
    assert link.take_sent() == [p.EStop(1)]
    assert not any(m.speed_mm_s for _, m in tick_range(s, link, 0.0, 0.3))
    assert any("refused" in e.text for e in events) and s.snapshot(points=False).estop_engaged
    s.estop(False)
    s.drive(200, 0)
    assert tick_range(s, link, 0.3, 0.4)[0][1].speed_mm_s == 200


def test_config_pending_applied_and_clamped_event():
    link, s = connected_session()
    link.take_sent()
    events = []
    s.events.subscribe(events.append)
    wanted = p.ScanConfig(-3000, 3000, 0, 2000, 100, 20, 2, 1)
    cid = s.set_config(wanted)
    assert link.take_sent() == [p.ConfigSet(cid, wanted)]
    assert s.config_state().pending == {cid: wanted}
    applied = p.ScanConfig(-2500, 2500, 0, 2000, 100, 20, 2, 1)
    feed(s, link, robot_frames([p.ConfigApplied(cid, applied, 0b11)]), t=0.2)
    state = s.config_state()
    assert state.pending == {} and state.applied == applied and state.applied_id == cid
    assert state.clamped.names() == ("beta_min_cdeg", "beta_max_cdeg")
    assert state.requested == wanted  # what the answer answers, kept by the session
    clamp = [e for e in events if e.kind == "config" and "clamped" in e.text]
    assert len(clamp) == 1 and clamp[0].data["clamped"] == ["beta_min_cdeg", "beta_max_cdeg"]
    assert s.set_config(wanted) == cid + 1


def test_silence_means_lost_and_frames_bring_it_back():
    link, s = connected_session()
    feed(s, link, robot_frames([p.Heartbeat(0, 0)]), t=0.1)
    for i in range(10, 200):
        link.t = i / 100
        s.on_tick(link.t)
    snap = s.snapshot(points=False)
    assert snap.link_state is LinkState.LOST and snap.since_last_frame_s == pytest.approx(1.89)
    assert "no frame" in snap.link_detail
    feed(s, link, robot_frames([p.Heartbeat(2000, 0)], first_seq=1), t=2.0)
    assert s.link_state is LinkState.CONNECTED
    texts = [e.text for e in s.events.recent("link")]
    assert any("no frame from the robot" in x for x in texts) and "robot frames again" in texts


def test_a_silent_robot_costs_one_perception_update_a_second_until_it_talks_again():
    link, s = connected_session()
    runs = []
    original = s.update_perception
    s.update_perception = lambda t: runs.append(t) or original(t)
    feed(s, link, robot_frames([make_slice(), p.Heartbeat(0, 0)]), t=0.1)
    for i in range(10, 601):   # 6 s of link clock in 10 ms ticks, nothing after t = 0.1
        link.t = i / 100
        s.on_tick(link.t)
    lost_at = 0.1 + SILENCE_LOST_S
    before = [t for t in runs if t < lost_at]
    after = [t for t in runs if t > lost_at + 0.2]
    assert len(before) >= 10                      # the 10 Hz floor while the link is up
    assert 3 <= len(after) <= 5, after  # ~1 Hz while it is lost (4.3 s of it)
    assert all(
        b - a >= SILENT_PERCEPTION_PERIOD_S - 0.011 for a, b in zip(after, after[1:], strict=False)
    )
    runs.clear()
    feed(s, link, robot_frames([p.Heartbeat(6000, 0)], first_seq=2), t=6.01)
    for i in range(602, 631):
        link.t = i / 100
        s.on_tick(link.t)
    assert len(runs) >= 2 and runs[0] <= 6.01 + s.perception_period_s + 0.011, runs


def test_planar_chunks_make_one_latest_scan():
    link, s = connected_session()
    betas = np.arange(30 * 64, 150 * 64, 64)           # 120 samples over 120°: two chunks
    dist = np.full(len(betas), 2000)
    dist[5] = 0
    chunks = [p.PlanarScan.from_samples(7, 0, 0, betas[:60], dist[:60]),
              p.PlanarScan.from_samples(7, 1, p.PlanarFlag.LAST_CHUNK, betas[60:], dist[60:])]
    feed(s, link, robot_frames(chunks[:1]), t=0.3)
    assert s.planar.get() is None
    feed(s, link, robot_frames(chunks[1:], first_seq=1), t=0.35)
    scan = s.planar.get()
    assert scan.rotation == 7 and len(scan.xyz) == 119
    r = np.hypot(scan.xyz[:, 0], scan.xyz[:, 1])
    np.testing.assert_allclose(r, 2.0, atol=2e-3)   # rig at the robot centre, 2 m all round
    assert s.stats().planar_points == 119 and s.stats().planar_scans == 1


def test_robot_errors_and_state_become_events():
    link, s = connected_session()
    s.arbiter.take_manual(link.clock())  # driving: the robot's watchdog stopping it is a fault
    feed(
        s,
        link,
        robot_frames(
            [
                p.Error(p.ErrorCode.DRIVE_TIMEOUT, 0),
                p.Error(p.ErrorCode.RESET, 4),
                p.Error(p.ErrorCode.LIDAR_TIMEOUT, 0),
                p.Heartbeat(5, p.State.ESTOP_LATCHED | p.State.LINK_LOST),
            ]
        ),
        t=1.0,
    )
    texts = [(e.kind, e.text) for e in s.events.recent()]
    assert ("error", "robot stopped its motors: no DRIVE for 500 ms while driving") in texts
    assert ("info", "robot booted (MCUSR 0x04)") in texts
    assert ("error", "robot error LIDAR_TIMEOUT (detail 0)") in texts
    assert ("mode", "robot e-stop latched") in texts
    assert ("link", "robot reports: gateway link lost") in texts
    assert s.stats().robot_errors == 2  # the RESET is an info event, not an error
    assert [t["to"] for t in s.arbiter.transitions] == ["MANUAL", "IDLE", "ESTOP"]


def test_a_normal_stop_is_no_error():
    """After MANUAL → IDLE the terminal stops sending DRIVE and the robot's watchdog releases
    the motors: that is an info event and no robot error."""
    link, s = connected_session()
    feed(s, link, robot_frames([p.Error(p.ErrorCode.DRIVE_TIMEOUT, 0)]), t=1.0)
    kinds = {e.text: e.kind for e in s.events.recent()}
    assert kinds["robot released its motors (no DRIVE while stopped)"] == "info"
    assert s.stats().robot_errors == 0 and s.arbiter.mode is Mode.IDLE


def test_failing_subscriber_does_not_break_the_session():
    link, s = connected_session()
    s.events.subscribe(lambda e: 1 / 0)
    got = []
    s.events.subscribe(got.append)
    feed(s, link, robot_frames([p.Error(p.ErrorCode.LIDAR_TIMEOUT, 0), make_slice()]), t=1.0)
    assert got and s.stats().slices == 1 and s.events.subscriber_failures >= 1


def test_two_sessions_are_independent():
    (la, a), (lb, b) = connected_session(), connected_session(mount=Mount(mirror_offset=0.08))
    feed(a, la, robot_frames([make_slice()] * 3), t=1.0)
    feed(
        b,
        lb,
        b"\x00" * 50 + robot_frames([p.Odometry(0, 1000, 0, 0), make_slice(alpha_cdeg=500)]),
        t=2.0,
    )
    a.drive(100, 0)
    sa, sb = a.stats(), b.stats()
    assert (sa.slices, sa.points, sa.discarded_bytes, sa.frames) == (1 * 3, 12, 0, 3)
    assert (sb.slices, sb.points, sb.discarded_bytes, sb.frames) == (1, 4, 50, 2)
    assert a.snapshot().mode.value == "MANUAL" and b.snapshot().mode.value == "IDLE"
    assert a.snapshot().pose == (0.0, 0.0, 0.0) and b.snapshot().pose == (1.0, 0.0, 0.0)
    assert not np.allclose(a.points.snapshot().xyz[:4], b.points.snapshot().xyz)


def test_points_stay_bounded():
    link, s = connected_session(capacity=1000)
    for i in range(400):
        feed(s, link, p.encode(make_slice(), i % 256), t=i * 0.1)
    assert len(s.points) == 1000 and s.stats().points == 1600


def test_end_to_end_over_a_pty_with_garbage(tmp_path):
    pty = Pty(tmp_path / "port")
    link = open_link(f"serial://{pty.link_path}")
    session = RobotSession(link)
    session.start()
    try:
        wait_for(lambda: link.state is LinkState.CONNECTED, what="connected")
        # the session asks for the config on connect, and heartbeats every 200 ms
        uplink = read_available(pty.master, timeout=1.0, want=40)
        heard = p.decode(uplink)
        assert heard[0] == p.Request(p.MsgType.CONFIG_APPLIED)
        assert any(isinstance(m, p.Heartbeat) for m in heard)
        frames = robot_frames([make_slice(flags=p.SliceFlag.FIRST_OF_SWEEP)] + [make_slice()] * 9)
        cut = len(frames) // 2 + 7  # inside the sixth frame
        pty.write(frames[:cut] + bytes(range(256)) + frames[cut:])
        pty.write(robot_frames([make_slice()], first_seq=10))
        wait_for(lambda: session.stats().slices >= 10, what="frames decoded")
        st = session.stats()
        # the frame the burst cut is corrupt and lost, the burst itself discarded …
        assert st.frames_corrupt >= 1 and st.frames_lost == 1 and st.discarded_bytes >= 200
        assert st.slices == 10 and len(session.points) == 40      # … and the stream goes on
        assert session.link_state is LinkState.CONNECTED
    finally:
        session.stop()
        pty.close()


def test_capture_failure_is_an_event_not_a_crash():
    link, s = connected_session()
    s.start_capture("/dev/full")
    events = []
    s.events.subscribe(events.append)
    for i in range(200):
        feed(s, link, p.encode(make_slice(), i % 256), t=i * 0.01)
    assert s.stats().slices == 200
    errors = [e.text for e in events if e.kind == "error"]
    assert len(errors) == 1 and "capture /dev/full stopped" in errors[0]
    s.stop_capture()


def test_unacknowledged_config_is_resent_then_reported():
    """A CONFIG_SET lost on the link is retransmitted with the same id, then given up loudly."""
    link, s = connected_session()
    link.take_sent()
    events = []
    s.events.subscribe(events.append)
    wanted = p.ScanConfig(-1500, 1500, 0, 1000, 100, 20, 0, 1)
    cid = s.set_config(wanted)
    assert link.take_sent() == [p.ConfigSet(cid, wanted)]
    sent_at = []
    for i in range(1, 400):                      # 4 s of ticks, the robot never answers
        link.t = i / 100
        s.on_tick(link.t)
        sent_at += [link.t for m in link.take_sent() if isinstance(m, p.ConfigSet)]
    # 3 retries about 0.5 s apart after the first send
    assert len(sent_at) == 3 and sent_at[0] == pytest.approx(0.5, abs=0.011)
    assert np.diff(sent_at) == pytest.approx([0.5, 0.5], abs=0.011)
    assert s.config_state().pending == {}
    given_up = [e for e in events if e.kind == "error" and "did not acknowledge" in e.text]
    assert len(given_up) == 1 and given_up[0].data["config_id"] == cid


def test_acknowledged_config_is_not_resent():
    link, s = connected_session()
    cid = s.set_config(p.ScanConfig.DEFAULT)
    feed(s, link, robot_frames([p.ConfigApplied(cid, p.ScanConfig.DEFAULT, 0)]), t=0.1)
    link.take_sent()
    for i in range(11, 200):
        link.t = i / 100
        s.on_tick(link.t)
    assert not any(isinstance(m, p.ConfigSet) for m in link.take_sent())


def test_robot_reboot_clears_points_in_the_old_odometry_frame():
    link, s = connected_session()
    feed(s, link, robot_frames([p.Odometry(100, 2000, 500, 300), make_slice()]), t=1.0)
    assert len(s.points) == 4
    events = []
    s.events.subscribe(events.append)
    feed(
        s, link, robot_frames([p.Error(p.ErrorCode.RESET, 0x01), make_slice()], first_seq=2), t=2.0
    )
    pts = s.points.snapshot()
    # only the slice after the boot is kept, reconstructed at the restarted (zero) pose
    assert len(pts) == 4 and np.all(pts.t == 2.0)
    expected = s.mount.points_from_samples(math.radians(10.0), np.radians([-10, 0, 5, 10]),
                                           np.array([1.0, 1.2, 1.5, 2.0]))
    np.testing.assert_allclose(pts.xyz, expected, atol=1e-3)
    assert any("rebooted" in e.text for e in events)


def test_config_report_that_changes_nothing_is_not_logged_twice():
    link, s = connected_session()
    events = []
    s.events.subscribe(events.append)
    boot = p.ConfigApplied(0, p.ScanConfig.DEFAULT, 0)
    feed(s, link, robot_frames([boot]), t=0.1)
    feed(s, link, robot_frames([boot], first_seq=1), t=0.2)   # the answer to REQUEST
    assert [e.text for e in events if e.kind == "config"] == ["robot runs config 0"]


def test_set_mount_drops_old_points_and_places_new_ones_with_the_new_rig():
    link, s = connected_session(mount=Mount())
    feed(s, link, robot_frames([make_slice()]), t=1.0)
    upright = s.points.snapshot().xyz.copy()
    assert np.all(upright[:, 2] > Mount().height)           # fan up: above the LIDAR
    s.set_mount(Mount(upside_down=True))
    s.on_tick(1.05)                                          # the link thread switches
    assert len(s.points) == 0 and s.mount.upside_down
    feed(s, link, robot_frames([make_slice()], first_seq=1), t=1.1)
    flipped = s.points.snapshot().xyz
    assert len(flipped) == 4 and np.all(flipped[:, 2] < Mount().height)  # fan down


def test_obstacle_verdict_follows_a_slice_at_once_not_at_the_next_tick():
    link, s = connected_session()
    feed(
        s,
        link,
        robot_frames([make_slice(alpha_cdeg=500, dist_mm=(800, 800, 800, 800, 800))]),
        t=1.003,
    )
    result = s.snapshot(points=False).perception
    assert result is not None and result.t == 1.003       # no on_tick has run
    assert result.obstacles and s.stats().verdict_ms_p50 > 0
    # rate-limited: a second slice 10 ms later does not run perception again …
    feed(s, link, robot_frames([make_slice()], first_seq=1), t=1.013)
    assert s.snapshot(points=False).perception.t == 1.003
    # … but the next tick past the 50 ms gap or 100 ms floor does
    link.t = 1.104
    s.on_tick(1.104)
    assert s.snapshot(points=False).perception.t == 1.104


def test_the_arbiter_sees_the_verdict_before_the_clustering_runs():
    link, s = connected_session()
    seen = []
    cluster = s.perception._obstacles

    def spying(*args, **kwargs):  # when the clustering starts, what would the arbiter read?
        seen.append(s.snapshot(points=False).perception)
        return cluster(*args, **kwargs)
    s.perception._obstacles = spying
    feed(
        s,
        link,
        robot_frames([make_slice(alpha_cdeg=500, dist_mm=(800, 800, 800, 800, 800))]),
        t=1.003,
    )
    latest = s.snapshot(points=False).perception
    assert len(seen) == 1 and seen[0] is latest and latest.t == 1.003  # published first …
    assert latest.obstacles and s.stats().perception_updates == 1     # … boxes settled after
