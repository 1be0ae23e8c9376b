"""The real firmware ELF in the loop: simavr runs it as an ATmega328P (firmware/sim/avrsim.c)
and the Python world model plays everything around the chip (backend/links/avr.py).

Most tests drive `FirmwareRig` directly — the chip, its pins and the world in lockstep, no
threads — with a small gateway that encodes commands and decodes what the UART sends. The
first group checks the harness itself on its own test sketch (firmware/sim/testsketch).
Everything is simulated time; the tests run unpaced.
"""
from __future__ import annotations

import json
import math
import signal
import subprocess

import numpy as np
import pytest
from scenesupport import distance_to_solids, to_world

from backend import protocol as wire
from backend.links import LinkError, open_link
from backend.links.avr import (
    HARNESS,
    AvrHarness,
    FirmwareRig,
    HarnessError,
    LidarRequest,
    MotorDuty,
    PinLevels,
    ServoPulse,
    UartTx,
    pwm_from_duty,
)
from backend.protocol import ErrorCode, ScanConfig, State
from backend.sim import load_scene

# ------------------------------------------------------------------------ the harness on its sketch


def test_harness_carries_every_channel_of_the_sketch(sketch_elf):
    with AvrHarness(sketch_elf, watchdog_s=60) as h:
        h.run_for(0.05)
        # D2 bit-banged commands (spaced, so the sketch's SoftwareSerial sees them one by one)
        events = []
        for cmd in (b"eH", b"ei", b"l\x80", b"r\x40", b"d\x0f", b"s\x32"):
            h.soft_rx(cmd)
            events += h.run_for(0.004)
        events += h.run_for(0.1)
        # UART RX → the sketch copies it to D3, which the harness decodes
        h.uart_rx(bytes(range(64)), h.cycle)
        echoed = b"".join(e.data for e in h.run_for(0.02) if isinstance(e, LidarRequest))
        h.set_adc(0, 1234)
        h.soft_rx(b"a_")
        printed = b"".join(e.data for e in h.run_for(0.02) if isinstance(e, UartTx))
        done = h.done
    assert b"".join(e.data for e in events if isinstance(e, UartTx)) == b"Hi"
    assert echoed == bytes(range(64))
    assert printed == b"252\r\n"                      # 1234 mV · 1023 / 5000
    pins = [e for e in events if isinstance(e, PinLevels)][-1]
    assert all(pins.pin(p) for p in (4, 7, 8, 13))
    duty = [e for e in events if isinstance(e, MotorDuty)][-1]
    assert pwm_from_duty(duty.left) == 0x80 and pwm_from_duty(duty.right) == 0x40
    widths = [e.width_us for e in events if isinstance(e, ServoPulse)]
    assert widths and all(abs(w - 1200) < 0.5 for w in widths[-4:])   # 1000 + 4·0x32 µs
    periods = np.diff([e.cycle for e in events if isinstance(e, ServoPulse)])
    assert np.all(np.abs(periods - 320_000) <= 16)                       # 50 Hz
    assert done.d2_sent == 14 and done.rx_handed == 64 and done.rx_overrun == 0


def test_d2_is_driven_against_port_writes_and_the_pull_up(sketch_elf):
    # SoftwareSerial enables D2's pull-up; the sketch now writes PORTD on every loop pass. The
    # level the harness drives must win, as the HC-05's driver does on a real pin.
    with AvrHarness(sketch_elf, watchdog_s=60) as h:
        h.run_for(0.05)
        h.soft_rx(b"t\x01")
        h.run_for(0.01)
        echoed = b""
        for x in range(0, 256, 8):
            h.soft_rx(bytes([ord("e"), x]))
            echoed += b"".join(e.data for e in h.run_for(0.003) if isinstance(e, UartTx))
        toggles = [e for e in h.run_for(0.01) if isinstance(e, PinLevels)]
    assert len(toggles) > 20                        # D4 really is being written all the time
    assert echoed == bytes(range(0, 256, 8))


def test_harness_watchdog_ends_a_stuck_run(sketch_elf):
    h = AvrHarness(sketch_elf, speed=1.0, watchdog_s=1)   # real time: 30 s cannot finish in 1 s
    try:
        with pytest.raises(HarnessError, match="watchdog"):
            h.run_for(30.0)
    finally:
        h.close()


def test_a_stopped_mcu_is_a_one_line_harness_error(sketch_elf, tmp_path):
    src = tmp_path / "stop.c"   # sleeps with interrupts off: nothing can ever wake it
    src.write_text("#include <avr/interrupt.h>\n#include <avr/sleep.h>\n"
                   "int main(void) { cli(); sleep_enable(); sleep_cpu(); for (;;) ; }\n")
    elf = tmp_path / "stop.elf"
    subprocess.run(
        ["avr-gcc", "-mmcu=atmega328p", "-Os", "-o", str(elf), str(src)], check=True, timeout=60
    )
    h = AvrHarness(elf, watchdog_s=30)
    try:
        with pytest.raises(HarnessError, match="MCU stopped") as exc:
            h.run_for(0.1)
        assert "\n" not in str(exc.value)
    finally:
        h.close()
    assert h._proc.returncode == 2


@pytest.mark.parametrize("how", ["eof", "sigterm"])
def test_harness_exits_cleanly(sketch_elf, how):
    proc = subprocess.Popen([str(HARNESS), "-w", "30", str(sketch_elf)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    try:
        assert proc.stdout.read(3)[:1] == b"H"
        if how == "eof":
            proc.stdin.close()
        else:
            proc.send_signal(signal.SIGTERM)
            # a long run, interrupted
            proc.stdin.write(b"R\x08\x00" + (10**9).to_bytes(8, "little"))
            proc.stdin.flush()
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for f in (proc.stdin, proc.stdout):
            try:
                f.close()
            except OSError:
                pass


@pytest.mark.parametrize(
    "name, content, what",
    [
        ("nothing.elf", None, "not found"),
        ("text.elf", b"not an elf at all\n", "not an AVR ELF"),
        (
            "x86.elf",
            b"\x7fELF\x02\x01\x01" + bytes(11) + (62).to_bytes(2, "little") + bytes(40),
            "not an AVR ELF",
        ),
    ],
)
def test_bad_elf_is_one_line_link_error(tmp_path, name, content, what):
    if content is not None:
        (tmp_path / name).write_bytes(content)
    with pytest.raises(LinkError) as exc:
        open_link(f"avr://{tmp_path}/{name}")
    assert what in str(exc.value) and "\n" not in str(exc.value)


# ----------------------------------------------------------------------------- the firmware

class Bench:
    """The firmware rig with a test-side gateway: send() encodes, run() steps and decodes."""

    def __init__(self, elf, seed: int = 1, scene: str = "demo", a1_byte_loss: float = 0.0):
        self.rig = FirmwareRig(elf, load_scene(scene), seed=seed, a1_byte_loss=a1_byte_loss)
        self.encoder = wire.Encoder()
        self.decoder = wire.Decoder()
        self.log: list[tuple[float, object]] = []

    def send(self, *messages) -> None:
        self.rig.downlink(b"".join(self.encoder.encode(m) for m in messages))

    def run(self, seconds: float, every=None) -> None:
        """Step `seconds`; every(t) is called before each 5 ms step and may send."""
        for _ in range(int(round(seconds / 0.005))):
            if every is not None:
                every(self.rig.time)
            out = self.rig.step()
            self.log += [(self.rig.time, m) for m in self.decoder.feed(out)]

    def of(self, cls, t0: float = 0.0, t1: float = math.inf) -> list:
        return [m for t, m in self.log if isinstance(m, cls) and t0 <= t < t1]

    def timed(self, cls) -> list:
        return [(t, m) for t, m in self.log if isinstance(m, cls)]

    def configure(
        self, config_id: int, cfg: ScanConfig, timeout: float = 3.0
    ) -> tuple[float, wire.ConfigApplied]:
        """CONFIG_SET, repeated every 0.15 s until acknowledged (a frame may be corrupted on the
        SoftwareSerial downlink, as on a real Uno); returns (time, CONFIG_APPLIED)."""
        for _ in range(int(timeout / 0.15)):
            self.send(wire.ConfigSet(config_id, cfg))
            self.run(0.15)
            got = [(t, m) for t, m in self.timed(wire.ConfigApplied) if m.config_id == config_id]
            if got:
                return got[0]
        raise AssertionError(f"CONFIG_SET {config_id} never acknowledged")

    def heartbeat_every(self, period: float = 0.2):
        state = {"next": 0.0}

        def tick(t):
            if t >= state["next"]:
                self.send(wire.Heartbeat(int(t * 1000), 0))
                state["next"] = t + period
        return tick

    def close(self) -> None:
        self.rig.close()


@pytest.fixture
def bench(firmware_elf):
    b = Bench(firmware_elf)
    yield b
    b.close()




def test_headless_run_on_the_avr_link(firmware_elf, tmp_path):
    """`mirrorscan --headless --link avr://…` end to end: a real session, its report, its points."""
    from app.main import main
    report, points = tmp_path / "r.json", tmp_path / "p.npy"
    rc = main(["--headless", "--link", f"avr://{firmware_elf}?speed=max&seed=2", "--duration", "6",
               "--report", str(report), "--points", str(points)])
    assert rc == 0
    r = json.loads(report.read_text())
    assert r["frames"] > 200 and r["slices"] > 30 and r["planar_scans"] > 30
    assert r["frames_lost"] == 0 and r["frames_corrupt"] == 0 and r["discarded_bytes"] == 0
    assert r["config_applied"]["beta_min_cdeg"] == -2000 and r["duration_s"] == pytest.approx(
        6.0, abs=0.02
    )
    assert len(np.load(points)) == r["points_kept"] > 500   # the virtual robot gives ≈ 700 here


def _points(bench: Bench, t0: float = 0.0) -> np.ndarray:
    """World points of every slice and planar scan after t0 (the robot stands at its start)."""
    mount, start = bench.rig.mount, bench.rig.scene.robot.start
    cdeg, q6 = math.pi / 18000, math.pi / (180 * 64)
    parts = []
    for m in bench.of(wire.ScanSlice, t0):
        d = m.distance_mm()
        hit = d > 0
        alpha = np.full(hit.sum(), m.alpha_meas_cdeg * cdeg)
        parts.append(mount.points_from_samples(alpha, m.beta_q6()[hit] * q6, d[hit] / 1000.0))
    for m in bench.of(wire.PlanarScan, t0):
        d = m.distance_mm()
        hit = d > 0
        parts.append(mount.planar_from_samples(m.beta_q6()[hit] * q6, d[hit] / 1000.0))
    return to_world(np.concatenate(parts), start)


def test_frames_decode_and_reconstruct_the_demo_scene(bench):
    bench.run(6.0)   # the boot configuration; nothing on the downlink
    assert bench.decoder.stats.frames > 200
    assert (
        bench.decoder.stats.bad_frames
        == bench.decoder.stats.discarded_bytes
        == bench.decoder.stats.lost_frames
        == 0
    )
    assert len(bench.of(wire.ScanSlice)) > 40 and len(bench.of(wire.PlanarScan)) > 40
    scene = bench.rig.scene
    world = _points(bench)
    assert len(world) > 1000
    assert np.percentile(distance_to_solids(world, scene), 99) < 0.08
    top = next(b for b in scene.boxes if b.name == "table top")
    on_top = (
        (np.abs(world[:, 0] - top.center[0]) < top.size[0] / 2)
        & (np.abs(world[:, 1] - top.center[1]) < top.size[1] / 2)
        & (np.abs(world[:, 2] - top.z[0]) < 0.05)
    )
    assert on_top.sum() > 10   # the low table's top, which the planar scan cannot see


# Sample betas come back as beta_start + an offset in 1/8°: up to 1/16° off, plus q6 rounding.
BETA_TOL_DEG = 1 / 16 + 1 / 64


@pytest.fixture
def lossy_bench(firmware_elf):
    """A bench whose A1 line loses a byte in 0.5 % of the samples: the gateway's traffic no
    longer costs A1 bytes (docs/security.md "Line errors"), so the resync is provoked here."""
    b = Bench(firmware_elf, a1_byte_loss=0.005)
    yield b
    b.close()


def test_slices_hold_only_window_samples_while_the_gateway_talks(lossy_bench):
    """Regression (fixed in 92d4916): after a LIDAR resync one garbage sample could set the
    window phase — β in the window while the rotation was before it put every later sample of
    the rotation into the slice (βs from −140°, wrong 3D points)."""
    bench = lossy_bench
    bench.run(6.0, every=bench.heartbeat_every(0.2))   # an ordinary 5 Hz gateway heartbeat
    assert bench.of(wire.Telemetry)[-1].lidar_bytes_lost > 0
    slices = bench.of(wire.ScanSlice)
    assert slices
    for s in slices:   # boot window: beta ±20°
        beta = s.beta_q6() / 64.0
        assert beta.min() >= -20.0 - BETA_TOL_DEG and beta.max() <= 20.0 + BETA_TOL_DEG, (
            s.rotation,
            beta.min(),
            beta.max(),
        )


def test_boot_talks_to_the_a1_and_reports_battery(bench):
    bench.run(1.2, every=bench.heartbeat_every())
    rig = bench.rig
    assert rig.motoctl and rig.a1.scanning_since is not None   # D4 high, SCAN answered
    assert 0x20 in [cmd for _, cmd in rig.a1.requests]          # SCAN went out on D3
    tel = bench.of(wire.Telemetry)
    assert tel and tel[-1].rotations >= 6
    # A0 = V_bat / 3 through the ADC (5 V / 1023 · 3 ≈ 15 mV a count); the pack model ≈ 8.1 V
    assert all(abs(m.battery_mv - 8100) < 60 for m in tel)


def test_window_change_is_applied_acknowledged_clamped_and_obeyed(bench):
    bench.run(0.3, every=bench.heartbeat_every())
    # alpha_max beyond the servo's limit
    requested = ScanConfig(-900, 900, 500, 4000, 500, 20, 0, 0)
    t_ack, ack = bench.configure(9, requested)
    assert ack.config == ScanConfig(-900, 900, 500, 3000, 500, 20, 0, 0)
    assert ack.clamped == 1 << 3                                 # alpha_max only
    # quiet downlink: see test_slices_hold_only_window_samples_while_the_gateway_talks
    bench.run(2.5)
    slices = [m for t, m in bench.timed(wire.ScanSlice) if t > t_ack + 0.2]
    assert len(slices) > 10
    for s in slices:
        beta = s.beta_q6() / 64.0
        assert beta.min() >= -9.0 - BETA_TOL_DEG and beta.max() <= 9.0 + BETA_TOL_DEG
        assert s.alpha_cmd_cdeg in (500, 1000, 1500, 2000, 2500, 3000)
    # the servo really goes there: D9 pulses of 1050 … 1300 µs only
    widths = {round(w) for t, w in bench.rig.record.servo_pulses if t > t_ack + 0.2}
    assert widths <= {1050, 1100, 1150, 1200, 1250, 1300} and len(widths) == 6


def _plateaus(pulses, t0):
    """Consecutive distinct D9 pulse widths (µs, rounded) after t0."""
    out = []
    for t, w in pulses:
        if t > t0 and (not out or out[-1] != round(w)):
            out.append(round(w))
    return out


def test_interlaced_order_is_what_the_servo_does(bench):
    bench.run(0.3, every=bench.heartbeat_every())
    t_ack, _ = bench.configure(5, ScanConfig(-1000, 1000, 0, 700, 100, 20, 2, 0))  # N = 8, B = 3
    # quiet downlink: see test_sweep_skips_no_position_while_the_a1_loses_bytes
    bench.run(3.2)
    plateaus = _plateaus(bench.rig.record.servo_pulses, t_ack)
    order = [0, 4, 2, 6, 1, 5, 3, 7]  # bit-reversed 0…7
    expected = [1000 + 10 * order[i % 8] for i in range(len(plateaus))]
    assert len(plateaus) >= 16 and plateaus == expected
    # and the slices say the same: measured tilt = the pulse it drives
    slices = [m for t, m in bench.timed(wire.ScanSlice) if t > t_ack]
    assert [s.step for s in slices[:8]] == order
    assert all(s.alpha_meas_cdeg == s.alpha_cmd_cdeg for s in slices)


def test_drive_moves_the_motor_pins_and_the_body(bench):
    start = bench.rig.body.pose
    drive = {"msg": wire.Drive(200, 800, wire.DriveMode.MANUAL), "next": 0.0}

    def tick(t):
        if t >= drive["next"]:
            bench.send(drive["msg"])
            drive["next"] = t + 0.1
    bench.run(1.5, every=tick)
    assert bench.rig.pwm_left == 51 and bench.rig.pwm_right == 153   # 100 and 300 mm/s of 500
    drive["msg"] = wire.Drive(-300, 0, wire.DriveMode.MANUAL)
    bench.run(1.0, every=tick)
    assert bench.rig.pwm_left == -153 and bench.rig.pwm_right == -153  # DIR pins low = reverse
    x, y, heading = bench.rig.body.pose
    assert heading - start[2] > 0.5           # it turned left (right wheel faster) …
    assert math.hypot(x - start[0], y - start[1]) > 0.05   # … and moved


def test_motors_off_within_500_ms_of_the_last_drive(bench):
    # every DRIVE has its own speed, so the PWM on the pins tells which one arrived last (a
    # DRIVE can be corrupted on the SoftwareSerial downlink, like on a real Uno)
    sent = {}  # pwm → time sent

    def tick(t):
        k = len(sent)
        if t < 1.5 and (not sent or t >= max(sent.values()) + 0.1):
            speed = 300 + 10 * k
            bench.send(wire.Drive(speed, 0, wire.DriveMode.MANUAL))
            sent[speed * 255 // 500] = t
    bench.run(2.5, every=tick)
    motor = bench.rig.record.motor
    off = next(t for t, left, right in motor if left == 0 and right == 0 and t > 0.2)
    last_pwm = [left for t, left, right in motor if t < off and left == right and left in sent][-1]
    t_last = sent[last_pwm]
    assert last_pwm >= 153 + 5 * 5        # most DRIVEs got through (≥ 6 of 15)
    # measured on the pins in simulated time: off 500 ms after the last DRIVE that arrived
    # (+ its 13 bytes on the wire, + the 1 ms PWM window)
    assert 0.49 < off - t_last <= 0.5 + 0.0012 + 0.002 + 0.005, off - t_last
    timeouts = [t for t, m in bench.timed(wire.Error) if m.code == ErrorCode.DRIVE_TIMEOUT]
    assert len(timeouts) == 1 and abs(timeouts[0] - off) < 0.05   # the ERROR queues behind slices


def test_garbage_on_the_command_line_neither_crashes_nor_moves(bench):
    rng = np.random.default_rng(7)
    junk = rng.integers(0, 256, 3000, dtype=np.uint8).tobytes()
    state = {"i": 0}

    def tick(t):
        if state["i"] < len(junk) and t > 0.2:
            bench.rig.downlink(junk[state["i"]:state["i"] + 40])
            state["i"] += 40
    bench.run(3.0, every=tick)
    assert state["i"] >= len(junk)
    assert bench.rig.record.motor == [] and bench.rig.pwm_left == bench.rig.pwm_right == 0
    # alive throughout: heartbeats every 200 ms to the end, no reboot (no second ERROR RESET)
    beats = [t for t, _ in bench.timed(wire.Heartbeat)]
    assert beats[-1] > 2.75 and np.max(np.diff(beats)) < 0.3
    assert [m.code for m in bench.of(wire.Error)].count(ErrorCode.RESET) == 1
    assert bench.of(wire.Telemetry)[-1].rx_bad > 500
    # and it still takes a real command afterwards
    bench.configure(3, ScanConfig(-1000, 1000, 0, 1000, 100, 20, 0, 1))


def test_a_downlink_flood_costs_no_lidar_bytes(bench):
    # a gateway flooding the downlink: the soft UART holds interrupts off for each byte it
    # clocks in, but the A1's RX ISR (short, interrupts off) runs in the gaps between them,
    # so the UART (2 bytes + shift register) never overruns. Before the RX ISR stopped
    # letting interrupts in (docs/security.md "Line errors"), INT0 stretched it over several
    # downlink bytes with its own interrupt masked: 700 overruns in these 2 s.
    bench.run(1.0, every=bench.heartbeat_every())
    before = bench.of(wire.Telemetry)[-1]
    flood = bench.heartbeat_every(0.01)
    bench.run(2.0, every=flood)
    bench.run(1.0, every=bench.heartbeat_every())
    after = bench.of(wire.Telemetry)[-1]
    assert bench.rig.counters.rx_overrun == 0
    assert after.lidar_bytes_lost == before.lidar_bytes_lost
    # not fatal: scanning went on all the time and still goes on
    assert after.rotations - before.rotations >= 20
    late = bench.of(wire.ScanSlice, 3.5)
    assert late and bench.of(wire.PlanarScan, 3.5)
    assert all(m.state & State.SWEEPING for m in bench.of(wire.Heartbeat, 3.5))


def test_lidar_bytes_lost_on_the_line_are_counted(lossy_bench):
    lossy_bench.run(3.0, every=lossy_bench.heartbeat_every())
    tel = lossy_bench.of(wire.Telemetry)
    assert tel[-1].lidar_bytes_lost > tel[1].lidar_bytes_lost > 0
    assert tel[-1].rotations - tel[1].rotations >= 10   # not fatal: 7.5 rotations a second


def test_sweep_skips_no_position_while_the_a1_loses_bytes(lossy_bench):
    """Regression (mostly fixed in 92d4916): a garbage sample with β past the window made the
    firmware 'use' an empty window, advance the sweep and skip the position."""
    bench = lossy_bench
    bench.run(6.0, every=bench.heartbeat_every(0.2))   # an ordinary 5 Hz gateway heartbeat
    assert bench.of(wire.Telemetry)[-1].lidar_bytes_lost > 0
    slices = bench.of(wire.ScanSlice)
    # default config: interlaced over 21 positions; no rotation without its slice
    # (settle 20 ms never makes the firmware wait at 7.5 Hz) and no position skipped
    rotations = [s.rotation for s in slices]
    assert all((b - a) % 65536 == 1 for a, b in zip(rotations, rotations[1:], strict=False))
    order = [i for i in (int(f"{k:05b}"[::-1], 2) for k in range(32)) if i < 21]
    steps = [s.step for s in slices]
    assert steps == [order[i % 21] for i in range(len(steps))]


def test_a_vanished_harness_closes_the_link_with_one_line(firmware_elf):
    from linksupport import CollectingSink, wait_for
    link = open_link(f"avr://{firmware_elf}?speed=max")
    sink = CollectingSink()
    link.start(sink)
    try:
        wait_for(lambda: link.clock() > 0.5, timeout=60, what="the firmware to run")
        link.rig.harness._proc.kill()           # the simulator dies under the link
        assert link.wait(timeout=10)
        state, detail = sink.states[-1]
        assert state.value == "closed" and "avrsim exited" in detail and "\n" not in detail
        assert sink.data.startswith(b"MS")       # it had been delivering frames
    finally:
        link.close()


def test_same_seed_same_bytes(firmware_elf):
    """Chip and world run on one simulated clock with seeded noise: a run is reproducible
    byte for byte (what makes a failure found here debuggable)."""
    def run(seed):
        b = Bench(firmware_elf, seed=seed)
        out = bytearray()
        try:
            for i in range(300):   # 1.5 s, with a heartbeat every 200 ms
                if i % 40 == 0:
                    b.send(wire.Heartbeat(i * 5, 0))
                out += b.rig.step()
        finally:
            b.close()
        return bytes(out)
    first = run(4)
    assert len(first) > 5000 and run(4) == first and run(5) != first
