"""The firmware model speaks docs/protocol.md: boot, config, sweep, slices, timers, safety."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from simsupport import RobotProbe, synthetic_samples

from backend import protocol as wire
from backend.board import Board
from backend.protocol import ErrorCode, MsgType, ScanConfig, State
from backend.sim import VirtualRobot, load_scene
from backend.sim.firmware_model import FirmwareModel
from backend.sim.servo import FixedMirror, Servo
from backend.sim.sweep import sweep_sequence


@pytest.fixture
def gw():
    return RobotProbe(VirtualRobot(load_scene("demo"), seed=0))


def errors(messages, code):
    return [m for m in messages if isinstance(m, wire.Error) and m.code == code]


def test_boot_messages(gw):
    first = gw.run(0.01)
    assert first[0] == wire.ConfigApplied(0, ScanConfig.DEFAULT, 0)
    assert first[1] == wire.Error(ErrorCode.RESET, 1)


def test_periodic_messages_on_simulated_time(gw):
    gw.run(2.0)
    beats = gw.timed(wire.Heartbeat)
    assert [m.time_ms for _, m in beats] == list(range(200, 2001, 200))
    assert [m.uptime_ms for m in gw.of(wire.Telemetry)] == [500, 1000, 1500, 2000]
    assert [m.time_ms for m in gw.of(wire.Odometry)] == list(range(100, 2001, 100))
    assert gw.decoder.stats.lost_frames == 0 and gw.decoder.stats.bad_frames == 0
    tel = gw.of(wire.Telemetry)[-1]
    assert tel.rotations == pytest.approx(15, abs=1) and 7000 < tel.battery_mv < 8500


def test_slices_follow_the_interlaced_sweep(gw):
    gw.run(6.0)
    slices = gw.of(wire.ScanSlice)
    order = [i for i, _ in sweep_sequence(21, 2)]
    steps = [s.step for s in slices]
    # After the boot rotation the slices walk the bit-reversed order, one rotation each.
    k = steps.index(order[1])
    assert steps[k:k + 25] == (order * 3)[1:26]
    rotations = [s.rotation for s in slices[k:k + 25]]
    assert np.all(np.diff(rotations) == 1)
    for s in slices[k:k + 25]:
        assert s.alpha_cmd_cdeg == 100 * s.step
        assert abs(s.alpha_meas_cdeg - s.alpha_cmd_cdeg) <= 10  # settled within 0.1°
        beta = s.beta_q6() / 64
        assert beta.min() >= -20 - 1 / 16 and beta.max() <= 20 + 1 / 16 and 27 <= s.n_samples <= 32
        assert np.all(np.diff(beta) > 0)
    firsts = [s for s in slices if s.flags & wire.SliceFlag.FIRST_OF_SWEEP]
    assert firsts and all(s.step == 0 for s in firsts)


def test_planar_chunks_cover_the_rest_of_the_rotation(gw):
    gw.run(2.0)
    chunks = [c for c in gw.of(wire.PlanarScan) if c.rotation == 5]
    assert [c.chunk for c in chunks] == list(range(len(chunks)))
    assert [c.flags for c in chunks] == [0] * (len(chunks) - 1) + [wire.PlanarFlag.LAST_CHUNK]
    beta = np.concatenate([c.beta_q6() for c in chunks]) / 64
    assert all(c.n_samples <= 83 for c in chunks)
    assert np.all(np.abs(beta) > 25)  # nothing that hit the mirror
    assert 190 <= beta.size <= 240  # 267 a rotation less the mirror's 50°
    assert beta.min() < -175 and beta.max() > 175


def test_planar_every(gw):
    gw.send(wire.ConfigSet(3, ScanConfig(-2000, 2000, 0, 2000, 100, 20, 2, 3)))
    gw.run(3.0)
    rotations = sorted({c.rotation for c in gw.of(wire.PlanarScan)} - {0})
    assert rotations and all(r % 3 == 0 for r in rotations)
    gw.send(wire.ConfigSet(4, ScanConfig(-2000, 2000, 0, 2000, 100, 20, 2, 0)))
    since = len(gw.log)
    gw.run(1.0)
    assert len(gw.of(wire.PlanarScan, since)) <= 3  # at most the rotation in progress


def test_config_set_is_clamped_echoed_and_restarts_the_sweep(gw):
    gw.run(1.0)
    gw.send(wire.ConfigSet(7, ScanConfig(-4000, 1000, 0, 1049, 100, 20, 1, 1)))
    since = len(gw.log)
    gw.run(2.0)
    applied = gw.of(wire.ConfigApplied, since)
    assert applied[0].config_id == 7
    assert applied[0].config == ScanConfig(-2500, 1000, 0, 1000, 100, 20, 1, 1)
    assert list(applied[0].clamped.names()) == ["beta_min_cdeg", "alpha_max_cdeg"]
    slices = gw.of(wire.ScanSlice, since)
    assert slices[0].step == 0 and slices[0].flags & wire.SliceFlag.FIRST_OF_SWEEP
    assert [s.step for s in slices[:12]] == [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 9]
    beta = np.concatenate([s.beta_q6() for s in slices]) / 64
    q3 = 1 / 16  # offsets travel in 1/8°: rounding moves a sample by up to 1/16°
    assert beta.min() >= -25 - q3 and beta.max() <= 10 + q3 and beta.min() < -23


def test_settle_rule_waits_rotations():
    """settle 1000 ms: a window is used only once 1 s has passed since the command."""
    gw = RobotProbe(VirtualRobot(load_scene("demo"), seed=1))
    gw.send(wire.ConfigSet(1, ScanConfig(-2000, 2000, 0, 2000, 100, 1000, 0, 1)))
    gw.run(6.0)
    slices = gw.timed(wire.ScanSlice)
    times = [t for t, _ in slices]
    assert 4 <= len(slices) <= 6
    assert np.all(np.diff(times) > 1.0)
    assert [m.step for _, m in slices][:3] == [0, 1, 2]


def test_window_over_81_samples_is_split_into_parts():
    mcu = FirmwareModel(Board(), Servo(0.0))
    mcu.receive(wire.encode(wire.ConfigSet(1, ScanConfig(-2500, 2500, 0, 0, 100, 0, 0, 0))), 0.0)
    # 8000 samples/s at 5.5 Hz: ≈ 1455 a rotation, ≈ 202 in the 50° window.
    mcu.run(synthetic_samples(0.0, 1.0, 8000, 5.5), 1.0)
    msgs = wire.decode(mcu.take_output())
    slices = [m for m in msgs if isinstance(m, wire.ScanSlice) and m.rotation == 2]
    assert [s.n_samples for s in slices] == [81, 81, len(slices) and slices[-1].n_samples]
    assert [s.flags & wire.SliceFlag.MORE_PARTS for s in slices] == [2, 2, 0]
    beta = np.concatenate([s.beta_q6() for s in slices])
    assert np.all(np.diff(beta) > 0) and beta.size == pytest.approx(202, abs=2)
    assert all(s.beta_start_q6 == s.beta_q6()[0] for s in slices)


def test_a_window_lost_to_dropped_samples_repeats_its_position():
    """All window samples of one rotation lost (as on the Uno when UART bytes overrun): the
    position is measured again in the next rotation, never skipped (same rule as scan.c)."""
    mcu = FirmwareModel(Board(), Servo(0.0))
    mcu.receive(wire.encode(wire.ConfigSet(1, ScanConfig(-2000, 2000, 0, 500, 100, 0, 0, 0))), 0.0)
    a1 = synthetic_samples(0.0, 2.0, 2000, 7.5)
    angle = a1.angle_q6 / 64.0
    # beta rotations run from A1 angle 180° to 180°: rotation 3's window is near t = 3/7.5 s
    lost = (np.abs(a1.t - 3 / 7.5) < 0.03) & ((angle < 25) | (angle > 335))
    keep = ~lost
    mcu.run(
        type(a1)(
            *(
                getattr(a1, f)[keep]
                for f in ("t", "start_flag", "quality", "angle_q6", "distance_q2")
            )
        ),
        2.0,
    )
    slices = [m for m in wire.decode(mcu.take_output()) if isinstance(m, wire.ScanSlice)]
    rotations = [s.rotation for s in slices]
    assert 3 not in rotations and {2, 4} <= set(rotations)
    steps = [s.step for s in slices]
    assert steps[:8] == [0, 1, 2, 3, 4, 5, 0, 1]   # linear over 6 positions, none skipped


def drive(speed=300, turn=0):
    return wire.Drive(speed, turn, wire.DriveMode.MANUAL)


def test_drive_watchdog_in_simulated_time(gw):
    gw.run(0.1)
    gw.send(drive(200, 0))
    assert gw.robot.firmware.motor_left == gw.robot.firmware.motor_right == 102  # 200/500 × 255
    since = len(gw.log)

    def heartbeat(t):  # heartbeats keep the link alive but never the motors
        if round(t * 100) % 20 == 0:
            gw.send(wire.Heartbeat(int(t * 1000), 0))

    gw.run(0.48, each_step=heartbeat)  # to t = 0.58
    assert gw.robot.firmware.motor_left == 102
    assert gw.robot.firmware.state() & State.MOTORS_ENABLED
    gw.run(0.04, each_step=heartbeat)  # past t = 0.6
    assert gw.robot.firmware.motor_left == gw.robot.firmware.motor_right == 0
    gw.run(1.0, each_step=heartbeat)
    timeouts = [
        (t, m)
        for t, m in gw.log[since:]
        if isinstance(m, wire.Error) and m.code == ErrorCode.DRIVE_TIMEOUT
    ]
    assert len(timeouts) == 1 and timeouts[0][0] == pytest.approx(0.6, abs=0.011)
    assert not gw.robot.firmware.state() & State.LINK_LOST
    assert gw.robot.body.distance_travelled == pytest.approx(0.1, abs=0.02)  # ≈ 0.5 s at 0.2 m/s


def test_drive_limits_and_turning(gw):
    gw.send(wire.Drive(3000, 0, 2))  # clamped to 500 mm/s
    assert gw.robot.firmware.motor_left == 255
    gw.send(wire.Drive(0, 2000, 2))  # 2 rad/s: wheels ∓250 mm/s
    # 127.5: halves away
    assert (gw.robot.firmware.motor_left, gw.robot.firmware.motor_right) == (-128, 128)
    gw.send(wire.Drive(200, 800, 2))  # wheels 100 and 300 mm/s
    assert (gw.robot.firmware.motor_left, gw.robot.firmware.motor_right) == (51, 153)
    gw.send(wire.Drive(400, 2000, 2))  # the outer wheel saturates
    assert (gw.robot.firmware.motor_left, gw.robot.firmware.motor_right) == (77, 255)
    gw.run(0.4, each_step=lambda t: gw.send(wire.Drive(0, 2000, 2)))
    heading = gw.robot.body.pose[2]
    assert 0.6 < heading < 0.8  # ≈ 2 rad/s × 0.4 s less the motors' lag


def test_estop_latches(gw):
    gw.send(drive())
    gw.send(wire.EStop(1))
    fw = gw.robot.firmware
    assert fw.motor_left == 0 and fw.state() & State.ESTOP_LATCHED
    gw.send(drive())
    assert fw.motor_left == 0  # DRIVE ignored while latched
    gw.run(1.0, each_step=lambda t: gw.send(drive()))
    assert fw.motor_left == 0 and gw.robot.body.distance_travelled == 0
    assert gw.of(wire.Heartbeat)[-1].state & State.ESTOP_LATCHED
    assert not errors(gw.of(wire.Error), ErrorCode.DRIVE_TIMEOUT)
    gw.send(wire.EStop(0))
    assert fw.motor_left == 0  # released, but motors wait for a new DRIVE
    gw.send(drive())
    assert fw.motor_left > 0 and not fw.state() & State.ESTOP_LATCHED


def test_request_and_link_lost_bit(gw):
    gw.run(1.5)
    assert gw.of(wire.Heartbeat)[-1].state & State.LINK_LOST  # nothing from the gateway yet
    since = len(gw.log)
    gw.send(wire.Request(MsgType.TELEMETRY), wire.Request(MsgType.CONFIG_APPLIED))
    gw.run(0.01)
    got = [type(m) for _, m in gw.log[since:][:2]]
    assert got == [wire.Telemetry, wire.ConfigApplied]
    gw.run(0.3)
    assert not gw.of(wire.Heartbeat)[-1].state & State.LINK_LOST
    gw.run(1.0)
    assert gw.of(wire.Heartbeat)[-1].state & State.LINK_LOST


def test_bad_and_unknown_frames_get_errors_and_counters(gw):
    gw.run(0.1)
    good = wire.encode(wire.Heartbeat(1, 0))
    corrupt = good[:-1] + bytes([good[-1] ^ 0xFF])
    unknown = wire.raw_frame(0x55, 9, b"\x01\x02")
    robot_type = wire.encode(wire.Telemetry(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    short_drive = wire.raw_frame(MsgType.DRIVE, 10, b"\x01\x02")
    gw.robot.receive(corrupt + unknown + robot_type + short_drive + b"garbage")
    gw.run(0.6)
    errs = gw.of(wire.Error)
    assert [e.detail for e in errors(errs, ErrorCode.UNKNOWN_TYPE)] == [0x55, MsgType.TELEMETRY]
    assert [e.detail for e in errors(errs, ErrorCode.BAD_LENGTH)] == [MsgType.DRIVE]
    assert errors(errs, ErrorCode.BAD_FRAME)[0].detail >= 2  # the corrupt frame and the short DRIVE
    tel = gw.of(wire.Telemetry)[-1]
    assert tel.rx_ok == 2 and tel.rx_bad >= 9


def test_bare_a1_board_sends_only_planar_scans():
    """The rplidar:// configuration: no mirror, no motors — every sample is planar."""
    mcu = FirmwareModel(
        Board.fixed_mirror(None, has_motors=False, has_odometry=False), FixedMirror(0.0)
    )
    mcu.receive(wire.encode(wire.Drive(300, 0, 2)), 0.0)
    assert mcu.motor_left == 0
    mcu.run(synthetic_samples(0.0, 1.0, 2000, 7.5), 1.0)
    msgs = wire.decode(mcu.take_output())
    assert not [m for m in msgs if isinstance(m, wire.ScanSlice)]
    assert not [m for m in msgs if isinstance(m, wire.Odometry)]
    chunks = [m for m in msgs if isinstance(m, wire.PlanarScan) and m.rotation == 3]
    beta = np.concatenate([c.beta_q6() for c in chunks]) / 64
    assert beta.size == pytest.approx(267, abs=2) and np.abs(beta).min() < 1.0
    assert not msgs[-1:] or wire.Heartbeat in {type(m) for m in msgs}


def test_fixed_mirror_board_sends_slices_at_its_angle():
    mcu = FirmwareModel(Board.fixed_mirror(1200, has_motors=False), FixedMirror(12.0))
    mcu.run(synthetic_samples(0.0, 1.0, 2000, 7.5), 1.0)
    msgs = wire.decode(mcu.take_output())
    boot = msgs[0]
    assert (boot.config.alpha_min_cdeg, boot.config.alpha_max_cdeg) == (1200, 1200)
    slices = [m for m in msgs if isinstance(m, wire.ScanSlice)]
    assert len(slices) >= 6
    assert all(s.alpha_cmd_cdeg == s.alpha_meas_cdeg == 1200 and s.step == 0 for s in slices)
    assert all(s.flags & wire.SliceFlag.FIRST_OF_SWEEP for s in slices)


@settings(max_examples=60, deadline=None)
@given(
    angles=st.lists(st.integers(0, 360 * 64 - 1), min_size=1, max_size=600),
    distances=st.lists(st.integers(0, 0xFFFF), min_size=1, max_size=600),
    cuts=st.lists(st.integers(1, 50), min_size=1, max_size=20),
    alpha=st.sampled_from([None, 0, 1000]),
)
def test_any_sample_stream_gives_valid_frames(angles, distances, cuts, alpha):
    """Garbage from a real A1 (any angles, any order, any chunking) never breaks the model."""
    n = min(len(angles), len(distances))
    t = np.linspace(0.0, 2.0, n)
    from backend.sim.lidar import A1Samples

    samples = A1Samples(
        t,
        np.zeros(n, bool),
        np.full(n, 10, np.uint8),
        np.array(angles[:n], np.uint16),
        np.array(distances[:n], np.uint16),
    )
    mcu = FirmwareModel(
        Board.fixed_mirror(alpha, has_motors=False), FixedMirror((alpha or 0) / 100)
    )
    i = 0
    for cut in cuts * 30:
        if i >= n:
            break
        mcu.run(samples[i:i + cut], float(t[min(i + cut, n) - 1]))
        i += cut
    mcu.run(samples[i:], 2.5)
    out = mcu.take_output()
    decoder = wire.Decoder()
    msgs = decoder.feed(out)
    assert (
        decoder.stats.bad_frames == 0
        and decoder.stats.discarded_bytes == 0
        and decoder.pending == 0
    )
    for m in msgs:
        if isinstance(m, (wire.ScanSlice, wire.PlanarScan)):
            assert np.all(np.diff(m.beta_q6()) >= 0)


def _planar_rotation_sizes(msgs) -> dict[int, int]:
    sizes: dict[int, int] = {}
    for m in msgs:
        if isinstance(m, wire.PlanarScan):
            sizes[m.rotation] = sizes.get(m.rotation, 0) + m.n_samples
    return sizes


def test_a_late_sample_after_the_seam_does_not_end_a_rotation():
    """β −179.9°, then a sample of the rotation just ended (+179°), then −179.2°: the late one
    is dropped, not taken as a rise that the next sample's fall would end."""
    mcu = FirmwareModel(
        Board.fixed_mirror(None, has_motors=False, has_odometry=False), FixedMirror(0.0)
    )
    s = synthetic_samples(0.0, 1.0, 2000, 7.5)
    past = s.angle_q6 > 180 * 64  # β = angle here: β < 0 past the A1's 180°
    seams = np.flatnonzero(past[1:] & ~past[:-1]) + 1  # the first sample of each rotation
    s.angle_q6[seams + 1] = 179 * 64  # the second one comes from before the seam
    mcu.run(s, 1.0)
    sizes = _planar_rotation_sizes(wire.decode(mcu.take_output()))
    inner = [sizes[r] for r in sorted(sizes)[1:-1]]
    assert len(inner) >= 5 and min(inner) >= 260, sizes
    assert mcu.samples_out_of_order >= len(inner)


@pytest.mark.parametrize("seed", [2, 3, 9, 12])  # seeds whose seams held late capsule samples
def test_capsule_scan_rotations_are_whole_under_any_read_timing(seed):
    """An emulated A1 in its typical (ultra capsule) mode, read at random times in random
    chunks as a serial port delivers it: every rotation but the first and last holds a whole
    turn (≈ 1060 samples), none the 2–4 a late sample across the seam used to leave."""
    from backend import rplidar
    from backend.sim.lidar import A1Samples
    from backend.sim.rplidar_emu import EmulatedA1

    rng = np.random.default_rng(seed)
    emu = EmulatedA1(load_scene("demo"), seed=seed)
    parser = rplidar.HostParser()
    mcu = FirmwareModel(
        Board.fixed_mirror(None, has_motors=False, has_odometry=False), FixedMirror(0.0)
    )
    pending = bytearray(
        emu.receive(rplidar.request(rplidar.Command.EXPRESS_SCAN, bytes([1, 0, 0, 0, 0])), 0.0)
    )
    t = last = 0.0
    while t < 2.5:
        t += rng.uniform(0.001, 0.03)
        pending += emu.poll(t)
        k = int(rng.integers(1, 300))
        batches = [e for e in parser.feed(bytes(pending[:k])) if isinstance(e, rplidar.ScanSamples)]
        del pending[:k]
        n = sum(len(b) for b in batches)
        if n:
            def cat(name, batches=batches):
                return np.concatenate([getattr(b, name) for b in batches])

            mcu.run(A1Samples(np.linspace(last, t, n + 1)[1:], cat("start_flag"), cat("quality"),
                              cat("angle_q6"), cat("distance_q2")), t)
            last = t
    sizes = _planar_rotation_sizes(wire.decode(mcu.take_output()))
    inner = [sizes[r] for r in sorted(sizes)[1:-1]]
    assert len(inner) >= 12 and min(inner) >= 950, sizes
