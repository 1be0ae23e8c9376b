"""One suite of protocol behaviour (docs/protocol.md §3-§4), run against both robots:

* ``sim://`` — the virtual robot (backend/sim, the firmware *model*), and
* ``avr://`` — the real firmware ELF on simavr with the same world model around it,

through the same Link interface (`open_link`), by a small scripted gateway. Both run unpaced
(`speed=max`) on their own simulated clock, and the script acts from the link's tick, so every
run is deterministic. Expected values come from the protocol document, not from either
implementation, so neither can drift from it — or from the other — unnoticed.

The downlink to the real firmware is SoftwareSerial at 115200 baud, which (like on a real
Uno) occasionally corrupts a byte; the script therefore repeats what a real gateway would
repeat (CONFIG_SET until acknowledged, DRIVE at 10 Hz, HEARTBEAT at 5 Hz).
"""
from __future__ import annotations

import pytest
from avrsupport import firmware_elf  # noqa: F401  (fixture)
from linksupport import LinkScript

from backend import protocol as wire
from backend.protocol import ErrorCode, ScanConfig, State


@pytest.fixture(params=["sim", "avr"])
def robot_uri(request):
    if request.param == "sim":
        return "sim://demo?seed=1"
    elf = request.getfixturevalue("firmware_elf")
    return f"avr://{elf}?seed=1"


def send_config_until_acked(
    gw: LinkScript, t: float, config_id: int, cfg: ScanConfig, tries: int = 20
):
    """CONFIG_SET at t, repeated every 0.15 s until its CONFIG_APPLIED comes back."""
    request = wire.ConfigSet(config_id, cfg)
    for k in range(tries):
        gw.at_call(t + 0.15 * k, lambda g: None if acks(g, config_id) else request)


def acks(gw: LinkScript, config_id: int) -> list[wire.ConfigApplied]:
    return [m for m in gw.of(wire.ConfigApplied) if m.config_id == config_id]


# ------------------------------------------------------------------------------- boot

def test_boot_reports_reset_and_the_default_config(robot_uri):
    gw = LinkScript(robot_uri)
    gw.heartbeats(0.2, 1.0)
    gw.run(1.0)
    boot = acks(gw, 0)
    assert boot, "no CONFIG_APPLIED at boot"
    assert (
        boot[0].config == ScanConfig(-2000, 2000, 0, 2000, 100, 20, 2, 1) and boot[0].clamped == 0
    )
    assert [m.code for m in gw.of(wire.Error)][:1] == [ErrorCode.RESET]
    assert gw.of(wire.Heartbeat) and gw.of(wire.ScanSlice) and gw.of(wire.PlanarScan)


# ------------------------------------------------------------------------------- config

# (requested, applied, clamped bits) — the rules of docs/protocol.md §3 worked by hand.
CONFIG_CASES = [
    pytest.param(
        ScanConfig(-9000, 9000, -500, 4000, 240, 5000, 9, 3),
        ScanConfig(-2500, 2500, 0, 3000, 200, 1000, 0, 3),
        0b0111_1111,
        id="everything-out-of-range",
    ),
    pytest.param(
        ScanConfig(1500, -1500, 1234, 260, 100, 20, 2, 1),
        ScanConfig(-1500, 1500, 300, 1200, 100, 20, 2, 1),
        0b0000_1111,
        id="swapped-and-rounded",
    ),
    pytest.param(
        ScanConfig(-1000, 1000, 500, 1500, 40, 0, 1, 0),
        ScanConfig(-1000, 1000, 500, 1500, 100, 0, 1, 0),
        0b0001_0000,
        id="step-at-least-one-degree",
    ),
    pytest.param(
        ScanConfig(-1000, 1200, 500, 1500, 200, 0, 1, 0),
        ScanConfig(-1000, 1200, 500, 1500, 200, 0, 1, 0),
        0,
        id="valid-as-is",
    ),
]


@pytest.mark.parametrize("requested, applied, clamped", CONFIG_CASES)
def test_config_is_clamped_and_acknowledged(robot_uri, requested, applied, clamped):
    gw = LinkScript(robot_uri)
    gw.heartbeats(0.2, 3.0)
    send_config_until_acked(gw, 0.3, 42, requested)
    # later, REQUEST CONFIG_APPLIED re-reports the applied block under the same id
    gw.every(2.2, 2.8, 0.1, lambda t: wire.Request(wire.MsgType.CONFIG_APPLIED))
    gw.run(3.0)
    got = [(t, m) for t, m in gw.timed(wire.ConfigApplied) if m.config_id == 42]
    assert got, "CONFIG_SET never acknowledged"
    assert got[0][0] < 2.2, "acknowledged only after the REQUESTs"
    assert all(m.config == applied and m.clamped == clamped for _, m in got), got[0]
    assert any(t >= 2.2 for t, _ in got), "REQUEST CONFIG_APPLIED not answered"


# ------------------------------------------------------------------------------- sweep orders

# N = 4 positions (alpha 0…300 step 100): one period of each order, with its sweep starts.
SWEEP_PERIODS = {
    0: [(0, True), (1, False), (2, False), (3, False)],
    # a sweep starts at each end
    1: [(0, True), (1, False), (2, False), (3, True), (2, False), (1, False)],
    2: [(0, True), (2, False), (1, False), (3, False)],  # bit-reversed k = 0, 1, 2, 3 (B = 2)
}


@pytest.mark.parametrize("order", [0, 1, 2], ids=["linear", "back-and-forth", "interlaced"])
def test_sweep_follows_its_order_one_rotation_per_step(robot_uri, order):
    gw = LinkScript(robot_uri)
    cfg = ScanConfig(-1000, 1000, 0, 300, 100, 20, order, 0)
    # No other downlink traffic: this is the sweep logic itself. (With a live gateway the
    # firmware loses LIDAR bytes for every frame it receives; how its sweep copes with that is
    # test_firmware_loop's business.)
    send_config_until_acked(gw, 0.3, 7, cfg)
    gw.run(4.5)
    (t_ack, _), = [(t, m) for t, m in gw.timed(wire.ConfigApplied) if m.config_id == 7]
    slices = [m for t, m in gw.timed(wire.ScanSlice) if t > t_ack]
    # one entry per rotation (a wide window may come in parts)
    seen, last_rotation = [], None
    for s in slices:
        if s.rotation != last_rotation:
            seen.append((s.step, bool(s.flags & wire.SliceFlag.FIRST_OF_SWEEP)))
            last_rotation = s.rotation
        assert s.alpha_cmd_cdeg == 100 * s.step
    assert len(seen) >= 12, seen
    period = SWEEP_PERIODS[order]
    expected = [period[i % len(period)] for i in range(len(seen))]
    assert seen == expected
    # consecutive rotations: no position is skipped or repeated with settle 20 ms at 7.5 Hz
    rotations = [s.rotation for s in slices]
    assert all((b - a) % 65536 in (0, 1) for a, b in zip(rotations, rotations[1:], strict=False))


def test_sweep_order_holds_with_a_live_gateway(robot_uri):
    """The same interlaced sweep while the gateway heartbeats at 5 Hz (on the firmware every
    frame it receives costs LIDAR bytes: its UART overruns while the soft UART receives).
    A rotation whose window lost all its samples is measured again, never skipped."""
    gw = LinkScript(robot_uri)
    gw.heartbeats(0.2, 4.5)
    send_config_until_acked(gw, 0.3, 7, ScanConfig(-1000, 1000, 0, 300, 100, 20, 2, 0))
    gw.run(4.5)
    t_ack = next(t for t, m in gw.timed(wire.ConfigApplied) if m.config_id == 7)
    slices = [m for t, m in gw.timed(wire.ScanSlice) if t > t_ack]
    steps = [s.step for s in slices]
    assert len(steps) >= 24
    assert steps == [(0, 2, 1, 3)[i % 4] for i in range(len(steps))]
    # a rotation may go by without a slice (its window lost), but rarely and never two in a row
    rotations = [s.rotation for s in slices]
    gaps = [(b - a) % 65536 for a, b in zip(rotations, rotations[1:], strict=False)]
    assert set(gaps) <= {1, 2} and gaps.count(2) <= 2


def test_new_config_restarts_the_sweep(robot_uri):
    gw = LinkScript(robot_uri)
    gw.heartbeats(0.2, 4.0)
    cfg = ScanConfig(-1000, 1000, 0, 700, 100, 20, 0, 0)
    send_config_until_acked(gw, 0.3, 1, cfg)
    second = wire.ConfigSet(2, cfg)

    def mid_sweep(g):  # once the first config is in force and the sweep is half way
        last = g.of(wire.ScanSlice)[-1:]
        return second if acks(g, 1) and not acks(g, 2) and last and 3 <= last[0].step <= 5 else None
    for k in range(60):
        gw.at_call(0.6 + 0.05 * k, mid_sweep)
    gw.run(4.0)
    t2 = next(t for t, m in gw.timed(wire.ConfigApplied) if m.config_id == 2)
    before = [m for t, m in gw.timed(wire.ScanSlice) if t < t2]
    assert before and before[-1].step != 0  # it really was mid-sweep
    after = [m for t, m in gw.timed(wire.ScanSlice) if t > t2]
    assert after and after[0].step == 0 and after[0].flags & wire.SliceFlag.FIRST_OF_SWEEP


# ------------------------------------------------------------------------------- periodic frames

def test_heartbeat_telemetry_and_odometry_cadence(robot_uri):
    gw = LinkScript(robot_uri)
    gw.heartbeats(0.2, 4.0)
    gw.run(4.0)
    for cls, field, period in ((wire.Heartbeat, "time_ms", 200), (wire.Telemetry, "uptime_ms", 500),
                               (wire.Odometry, "time_ms", 100)):
        stamps = [getattr(m, field) for m in gw.of(cls)]
        assert len(stamps) >= 4000 // period - 2, cls.__name__
        gaps = [b - a for a, b in zip(stamps, stamps[1:], strict=False)]
        assert all(period - 25 <= g <= period + 25 for g in gaps), (cls.__name__, gaps)
        assert abs(sum(gaps) / len(gaps) - period) < 5, cls.__name__
    # the battery through A0 (firmware) or the model (virtual robot): the same 8.1 V pack
    assert all(7950 < m.battery_mv < 8150 for m in gw.of(wire.Telemetry))
    # robot clock stamps agree with the link clock (both are simulated time since boot)
    t, hb = gw.timed(wire.Heartbeat)[-1]
    assert abs(hb.time_ms / 1000 - t) < 0.05


# ------------------------------------------------------------------------------- drive and watchdog

# PWM of the documented mapping (firmware facts): v = speed ± turn·track/2000, pwm = v·255/500.
# Wheel speeds that are multiples of 100 mm/s give whole PWM values (no rounding question).
DRIVE_SPEED, DRIVE_TURN = 200, 800
PWM_LEFT = (DRIVE_SPEED - DRIVE_TURN * 250 // 2000) * 255 // 500   # 100 mm/s → 51
PWM_RIGHT = (DRIVE_SPEED + DRIVE_TURN * 250 // 2000) * 255 // 500  # 300 mm/s → 153


def drive_script(gw: LinkScript, start: float, stop: float) -> float:
    """DRIVE at 10 Hz from start to before stop; returns the time of the last one."""
    return gw.every(
        start, stop, 0.1, lambda t: wire.Drive(DRIVE_SPEED, DRIVE_TURN, wire.DriveMode.MANUAL)
    )


def test_drive_moves_the_motors_by_the_documented_mapping(robot_uri):
    gw = LinkScript(robot_uri)
    gw.heartbeats(0.2, 2.0)
    drive_script(gw, 0.5, 2.0)
    gw.run(2.0)
    moving = gw.of(wire.Telemetry, 1.0, 2.0)
    assert moving and all((m.motor_left, m.motor_right) == (PWM_LEFT, PWM_RIGHT) for m in moving), (
        moving
    )
    # odometry turns at (300 − 100 mm/s) / 250 mm = 0.8 rad/s for the 1.5 s of driving
    # (the virtual robot measures its body, the firmware dead-reckons its commands)
    odo = gw.of(wire.Odometry)[-1]
    assert 0.9 < odo.heading_mrad / 1000 < 1.3, odo


def test_drive_watchdog_stops_motors_once_and_heartbeat_does_not_hold_them(robot_uri):
    gw = LinkScript(robot_uri)
    gw.heartbeats(0.2, 3.6)             # the link stays alive throughout
    last = drive_script(gw, 0.6, 1.6)
    gw.run(3.6)
    during = gw.of(wire.Telemetry, 1.0, last)
    assert during and all(m.motor_left > 0 and m.motor_right > m.motor_left for m in during)
    assert all(m.state & State.MOTORS_ENABLED for m in gw.of(wire.Heartbeat, 1.0, last))
    timeouts = gw.errors(ErrorCode.DRIVE_TIMEOUT)
    assert len(timeouts) == 1, timeouts
    t_err = timeouts[0][0]
    # 500 ms after the last DRIVE that arrived (one lost to a corrupted byte would make it earlier)
    assert last + 0.35 <= t_err <= last + 0.5 + 0.06, (last, t_err)
    after = gw.of(wire.Telemetry, t_err + 0.01)
    assert after and all(m.motor_left == 0 and m.motor_right == 0 for m in after)
    assert not any(m.state & State.MOTORS_ENABLED for m in gw.of(wire.Heartbeat, t_err + 0.01))


def test_estop_latches_motors_off_and_ignores_drive_until_released(robot_uri):
    gw = LinkScript(robot_uri)
    gw.heartbeats(0.2, 4.0)
    drive_script(gw, 0.5, 4.0)
    for k in range(3):
        gw.at(1.5 + 0.1 * k, wire.EStop(1))
        gw.at(2.8 + 0.1 * k, wire.EStop(0))
    gw.run(4.0)
    assert any(m.motor_left > 0 for m in gw.of(wire.Telemetry, 0.8, 1.5))
    latched = gw.of(wire.Heartbeat, 1.8, 2.8)
    assert latched and all(m.state & State.ESTOP_LATCHED for m in latched)
    assert all(m.motor_left == 0 and m.motor_right == 0 for m in gw.of(wire.Telemetry, 1.8, 2.8))
    released = gw.of(wire.Telemetry, 3.3, 4.0)
    assert released and all(m.motor_left > 0 for m in released)
    assert not any(m.state & State.ESTOP_LATCHED for m in gw.of(wire.Heartbeat, 3.3))


# ------------------------------------------------------------------------------- link loss

def test_gateway_link_lost_after_one_second_of_silence(robot_uri):
    gw = LinkScript(robot_uri)
    # 20 Hz so that a frame lost on the real firmware's SoftwareSerial cannot shift the edges
    gw.every(0.2, 0.7, 0.05, lambda t: wire.Heartbeat(int(t * 1000), 0))  # last frame at 0.65 s
    gw.every(2.2, 3.0, 0.05, lambda t: wire.Heartbeat(int(t * 1000), 0))
    gw.run(3.0)
    assert not any(m.state & State.LINK_LOST for m in gw.of(wire.Heartbeat, 0.3, 1.45))
    assert all(m.state & State.LINK_LOST for m in gw.of(wire.Heartbeat, 1.7, 2.2))
    assert not any(m.state & State.LINK_LOST for m in gw.of(wire.Heartbeat, 2.5))


# ------------------------------------------------------------------------------- malformed input

def _bad_frames() -> list[bytes]:
    good = wire.encode(wire.Drive(300, 0, wire.DriveMode.MANUAL), seq=9)
    bad_crc = good[:-1] + bytes([good[-1] ^ 0xFF])
    reserved = bytearray(good)
    reserved[2] |= 0x02                               # a reserved flag bit (CRC recomputed below)
    crc = wire.crc16_mcrf4xx(bytes(reserved[2:-2]))
    reserved[-2:] = crc.to_bytes(2, "little")
    def frame(msg_type: int, payload: bytes) -> bytes:
        body = bytes([0x10, msg_type, 1, len(payload)]) + payload
        return b"MS" + body + wire.crc16_mcrf4xx(body).to_bytes(2, "little")
    unknown = frame(0x7E, b"\x01\x02")
    short_drive = frame(int(wire.MsgType.DRIVE), b"\x2c\x01\x00")  # 3 of DRIVE's 5 bytes
    garbage = bytes((i * 37 + 11) % 256 for i in range(40)).replace(b"MS", b"M_")
    return [garbage, bad_crc, bytes(reserved), unknown, short_drive, b"\x4d\x4d\x53"]


def test_malformed_commands_are_counted_and_nothing_moves(robot_uri):
    gw = LinkScript(robot_uri)
    gw.heartbeats(0.2, 3.0)
    # each piece on its own and five times over: on the real firmware's SoftwareSerial a
    # frame may also be corrupted in transit
    for k, chunk in enumerate(_bad_frames() * 5):
        gw.at_raw(1.0 + 0.03 * k, chunk)
    send_config_until_acked(gw, 1.8, 77, ScanConfig(-1000, 1000, 0, 1000, 100, 20, 0, 1))
    gw.run(3.0)
    # still alive and answering, nothing moved, the bad input was counted and reported
    assert len(gw.of(wire.Heartbeat, 2.0, 3.0)) >= 4
    assert acks(gw, 77)
    assert all(m.motor_left == 0 and m.motor_right == 0 for m in gw.of(wire.Telemetry))
    assert not gw.errors(ErrorCode.DRIVE_TIMEOUT)  # no DRIVE was ever in force
    assert max(m.rx_bad for m in gw.of(wire.Telemetry, 1.2)) > 0
    codes = {m.code for m in gw.of(wire.Error, 1.0)}
    assert ErrorCode.UNKNOWN_TYPE in codes and ErrorCode.BAD_FRAME in codes, codes
