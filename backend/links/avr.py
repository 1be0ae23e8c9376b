"""avr:// — the real firmware ELF on simavr, with the Python world model as its physics.

``avr://firmware/build/mirrorscan.elf?speed=0&scene=demo&seed=1`` (path relative to the
repository or absolute); ``key=<64 hex digits>`` (and ``epoch=N``) programs the robot's EEPROM
with a link key before it boots (docs/security.md). The link starts
``firmware/sim/build/avrsim`` (built with ``make -C firmware/sim`` if missing), which runs the
ELF as an ATmega328P and reports what its pins do; this module plays everything around the
chip, in lockstep on simulated time (docs/firmware-in-the-loop.md):

* the A1 (UART RX, D3 requests, D4 motor) — backend.sim's LIDAR model sampling the scene with
  the mirror tilt measured from the D9 pulse widths;
* the robot body — moved by the motor outputs measured on D5…D8;
* the HC-05 — UART TX bytes go to the session, session writes are bit-banged into D2;
* the battery — a voltage on A0 through the board's divider.

Layers, each usable alone (the tests drive the first two directly):
``AvrHarness`` (the process and its channel codec) → ``FirmwareRig`` (the world around the
chip: ``A1Device``, the A1 model, servo, body, battery, stepped in lockstep) → ``AvrLink``
(the Link contract: thread, pacing, clock).
"""
from __future__ import annotations

import os
import shutil
import struct
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from backend import rplidar
from backend.board import (  # the board facts of firmware/mirrorscan/src/board.h
    BATTERY_DIVIDER,
    F_CPU,
    LINK_BAUD,
    MAX_SPEED_MM_S,
    SERVO_US_AT_ALPHA0,
    SERVO_US_PER_DEG,
    SERVO_US_VALID,
)
from backend.board import MOTOR_PWM_MAX as PWM_MAX
from backend.security import parse_key_options, robot_eeprom
from backend.sim.body import Body
from backend.sim.lidar import A1Model
from backend.sim.servo import Servo

from .base import Link, LinkError, LinkState, Pacer, WriteQueue

REPO_ROOT = Path(__file__).resolve().parents[2]
SIM_DIR = REPO_ROOT / "firmware" / "sim"
HARNESS = SIM_DIR / "build" / "avrsim"
CHANNEL_VERSION = 1


class HarnessError(LinkError):
    """The harness process failed (crashed MCU, watchdog, vanished process); one line."""


# ----------------------------------------------------------------------------- events

@dataclass(frozen=True)
class UartTx:        # 'T': bytes the MCU sent on its UART (to the HC-05)
    cycle: int
    data: bytes


@dataclass(frozen=True)
class LidarRequest:  # 'L': bytes decoded from D3 (the MCU's requests to the A1)
    cycle: int
    data: bytes


@dataclass(frozen=True)
class ServoPulse:    # 'P': one pulse on D9
    cycle: int
    width_cycles: int

    @property
    def width_us(self) -> float:
        return self.width_cycles * 1e6 / F_CPU


@dataclass(frozen=True)
class MotorDuty:     # 'M': PWM duty on D5 (left) and D6 (right), 0..1
    cycle: int
    left: float
    right: float


@dataclass(frozen=True)
class PinLevels:     # 'G': output levels of ports B and D
    cycle: int
    portb: int
    portd: int

    def pin(self, arduino_pin: int) -> bool:
        if arduino_pin < 8:
            return bool(self.portd >> arduino_pin & 1)
        return bool(self.portb >> (arduino_pin - 8) & 1)


@dataclass(frozen=True)
class RunDone:       # 'D': the run reached its cycle
    cycle: int
    rx_handed: int
    rx_overrun: int
    d3_framing_errors: int
    d2_sent: int


Event = UartTx | LidarRequest | ServoPulse | MotorDuty | PinLevels


def _parse_event(kind: int, p: bytes):
    if kind == ord("T"):
        return UartTx(int.from_bytes(p[:8], "little"), p[8:])
    if kind == ord("L"):
        return LidarRequest(int.from_bytes(p[:8], "little"), p[8:])
    if kind == ord("P"):
        return ServoPulse(*struct.unpack("<QI", p))
    if kind == ord("M"):
        c, left, right = struct.unpack("<QHH", p)
        return MotorDuty(c, left / 65535.0, right / 65535.0)
    if kind == ord("G"):
        return PinLevels(*struct.unpack("<QBB", p))
    if kind == ord("D"):
        return RunDone(*struct.unpack("<QIIII", p))
    return None


# ----------------------------------------------------------------------------- harness process

EM_AVR = 83  # ELF e_machine of Atmel AVR


def check_elf(path: Path) -> Path:
    """`path` if it is an AVR ELF file; LinkError (one line) otherwise."""
    try:
        with open(path, "rb") as f:
            head = f.read(20)
    except FileNotFoundError:
        raise LinkError(
            f"firmware ELF not found: {path} (build it with: make -C firmware)"
        ) from None
    except OSError as exc:
        raise LinkError(f"cannot read firmware {path}: {exc.strerror or exc}") from None
    if len(head) < 20 or head[:4] != b"\x7fELF" or int.from_bytes(head[18:20], "little") != EM_AVR:
        raise LinkError(f"not an AVR ELF file: {path}")
    return path


def build_harness(timeout: float = 120.0) -> Path:
    """Build firmware/sim/build/avrsim if it is missing or older than its source."""
    src = SIM_DIR / "avrsim.c"
    if HARNESS.exists() and HARNESS.stat().st_mtime >= src.stat().st_mtime:
        return HARNESS
    if shutil.which("make") is None or shutil.which("gcc") is None:
        raise LinkError("avr:// needs make and gcc to build the simavr harness")
    if not Path("/usr/include/simavr/sim_avr.h").exists():
        raise LinkError("avr:// needs simavr (Debian: apt install simavr libsimavr-dev libelf-dev)")
    try:
        r = subprocess.run(
            ["make", "-C", str(SIM_DIR), "harness"], capture_output=True, text=True, timeout=timeout
        )
    except subprocess.TimeoutExpired:
        raise LinkError("building the simavr harness timed out") from None
    if r.returncode != 0 or not HARNESS.exists():
        last = (r.stderr.strip().splitlines() or ["no output"])[-1]
        raise LinkError(f"building the simavr harness failed: {last}")
    return HARNESS


class AvrHarness:
    """One avrsim process and its channel. Not thread-safe: one caller drives it.

    `watchdog_s` bounds, in wall-clock seconds, both the wait for the next command and one
    run: the process ends by itself if its driver vanishes or a run cannot finish.

    ``run_until(cycle)`` returns the events of that run in cycle order and leaves the
    counters of the last ``RunDone`` in ``self.done``.
    """

    def __init__(self, elf: str | os.PathLike, *, speed: float = 0.0, watchdog_s: float = 120.0,
                 pwm_window: int = 16384):
        elf = check_elf(Path(elf))
        exe = build_harness()
        self._stderr = tempfile.TemporaryFile()
        args = [
            str(exe),
            "-s",
            f"{speed:g}",
            "-w",
            str(max(0, int(watchdog_s))),
            "-W",
            str(pwm_window),
            str(elf),
        ]
        self._proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                      stderr=self._stderr, bufsize=0)
        assert self._proc.stdin is not None and self._proc.stdout is not None  # both PIPE
        self._stdin, self._stdout = self._proc.stdin, self._proc.stdout
        self._rbuf = bytearray()
        self._wbuf = bytearray()
        self.cycle = 0
        self.done: RunDone | None = None
        try:
            kind, p = self._read_frame()
        except HarnessError:
            self.close()
            raise
        if kind != ord("H") or len(p) != 5 or p[4] != CHANNEL_VERSION:
            self.close()
            raise HarnessError(f"avrsim did not start properly: {self._stderr_tail()}")
        self.frequency = int.from_bytes(p[:4], "little")

    # -- commands
    def _send(self, kind: str, payload: bytes = b"") -> None:
        if len(payload) > 0xFFFF:
            raise ValueError("command payload too long")
        self._send_raw(struct.pack("<BH", ord(kind), len(payload)) + payload)

    def _send_raw(self, frames: bytes) -> None:
        """Queue already framed commands (e.g. a batch built with NumPy); they go out with the
        next run command, in one write."""
        self._wbuf += frames

    def _flush(self) -> None:
        view = memoryview(bytes(self._wbuf))
        self._wbuf.clear()
        try:
            while view:
                n = self._stdin.write(view)
                view = view[n:]
        except (BrokenPipeError, ValueError, OSError):
            raise HarnessError(f"avrsim exited: {self._exit_reason()}") from None

    def uart_rx(self, data: bytes, start_cycle: int = 0) -> None:
        """Put bytes on the MCU's UART RX line, starting no earlier than `start_cycle`."""
        for i in range(0, len(data), 60000):
            self._send("U", struct.pack("<Q", start_cycle) + data[i:i + 60000])

    def uart_rx_records(self, start_cycles: np.ndarray, records: np.ndarray) -> None:
        """Many equal-sized records (rows of `records`, uint8), each on the line no earlier than
        its own start cycle — e.g. A1 samples at their measurement times. One 'U' command per
        record, built in one go."""
        n, size = records.shape
        cmd = np.zeros(
            n, dtype=[("kind", "u1"), ("len", "<u2"), ("start", "<u8"), ("data", "u1", size)]
        )
        cmd["kind"] = ord("U")
        cmd["len"] = 8 + size
        cmd["start"] = start_cycles
        cmd["data"] = records
        self._send_raw(cmd.tobytes())

    def soft_rx(self, data: bytes) -> None:
        """Bit-bang bytes into D2 (SoftwareSerial RX) as soon as the line is free."""
        for i in range(0, len(data), 60000):
            self._send("S", data[i:i + 60000])

    def set_adc(self, channel: int, millivolts: float) -> None:
        mv = int(round(min(max(millivolts, 0.0), 5000.0)))
        self._send("A", struct.pack("<BH", channel, mv))

    def eeprom_write(self, addr: int, data: bytes) -> None:
        """Write the MCU's EEPROM (as a programmer would); it survives `reset`."""
        self._send("W", struct.pack("<H", addr) + bytes(data))

    def reset(self) -> None:
        """Reset the MCU (RAM and registers lost, EEPROM kept), with the next command."""
        self._send("X")

    def memory(self) -> tuple[int, bytes]:
        """(the lowest stack pointer seen since start, the EEPROM's 1024 bytes); the SRAM
        (2048 bytes from 0x100) is left in ``self.sram``."""
        self._send("I")
        self._flush()
        while True:
            kind, p = self._read_frame()
            if kind == ord("E"):
                raise HarnessError(f"avrsim: {p.decode(errors='replace')}")
            if kind == ord("I"):
                lowest_sp, n = struct.unpack_from("<HH", p)
                (m,) = struct.unpack_from("<H", p, 4 + n)
                self.sram = p[6 + n:6 + n + m]
                return lowest_sp, p[4:4 + n]

    def run_until(self, cycle: int) -> list:
        self._send("R", struct.pack("<Q", int(cycle)))
        self._flush()
        events: list[Event] = []
        while True:
            kind, p = self._read_frame()
            if kind == ord("E"):
                raise HarnessError(f"avrsim: {p.decode(errors='replace')}")
            ev = _parse_event(kind, p)
            if isinstance(ev, RunDone):
                self.done = ev
                self.cycle = ev.cycle
                return events
            if ev is not None:
                events.append(ev)

    def run_for(self, seconds: float) -> list:
        return self.run_until(self.cycle + int(round(seconds * self.frequency)))

    @property
    def time(self) -> float:
        """Simulated seconds since the MCU's reset."""
        return self.cycle / self.frequency

    # -- channel input
    def _read_frame(self) -> tuple[int, bytes]:
        while len(self._rbuf) < 3 or len(self._rbuf) < 3 + int.from_bytes(
            self._rbuf[1:3], "little"
        ):
            chunk = self._stdout.read(65536)
            if not chunk:
                raise HarnessError(f"avrsim exited: {self._exit_reason()}")
            self._rbuf += chunk
        n = int.from_bytes(self._rbuf[1:3], "little")
        kind, p = self._rbuf[0], bytes(self._rbuf[3:3 + n])
        del self._rbuf[:3 + n]
        return kind, p

    def _stderr_tail(self) -> str:
        try:
            self._stderr.seek(0)
            lines = self._stderr.read().decode(errors="replace").strip().splitlines()
        except (OSError, ValueError):
            lines = []
        return lines[-1] if lines else "no message"

    def _exit_reason(self) -> str:
        try:
            rc = self._proc.wait(timeout=2)
        except subprocess.TimeoutExpired:
            return "not responding"
        return f"exit code {rc} ({self._stderr_tail()})"

    def close(self) -> None:
        p = self._proc
        if p.poll() is None:
            try:
                self._wbuf.clear()
                self._send("Q")
                self._flush()
                self._stdin.close()
            except (HarnessError, OSError):
                pass
            try:
                p.wait(timeout=2)
            except subprocess.TimeoutExpired:
                p.terminate()
                try:
                    p.wait(timeout=2)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        for f in (p.stdout, p.stdin):
            try:
                if f:
                    f.close()
            except OSError:
                pass
        self._stderr.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ----------------------------------------------------------------------------- the A1's behaviour

A1_RESPONSE_LATENCY_S = 0.0005  # request → first response byte
A1_BOOT_S = 0.003               # RESET → banner
A1_BANNER = b"RP LIDAR System.\r\nFirmware Ver 1.29 - rtm, HW Ver 7\r\nModel: 18\r\n"


class A1Device:
    """What an RPLIDAR A1 does with the requests it hears (Slamtec protocol, docs/rplidar.md).

    `hear(data, t)` feeds request bytes; it returns (t_start, bytes) responses to put on the
    A1's TX line. `scanning_since` is the time from which scan samples flow (None: idle).
    """

    def __init__(self):
        self._parser = rplidar.DeviceParser()
        self.scanning_since: float | None = None
        self.requests: list[tuple[float, int]] = []  # (t, command), for tests and telemetry

    def hear(self, data: bytes, t: float) -> list[tuple[float, bytes]]:
        rp = rplidar
        out: list[tuple[float, bytes]] = []
        at = t + A1_RESPONSE_LATENCY_S
        for req in self._parser.feed(data):
            self.requests.append((t, req.cmd))
            if req.cmd in (rp.Command.SCAN, rp.Command.FORCE_SCAN, rp.Command.EXPRESS_SCAN):
                # Express scan is answered as a standard scan: the firmware uses SCAN only.
                out.append((at, rp.SCAN_DESCRIPTOR))
                self.scanning_since = at + len(rp.SCAN_DESCRIPTOR) * 10 / LINK_BAUD
            elif req.cmd == rp.Command.STOP:
                self.scanning_since = None
            elif req.cmd == rp.Command.RESET:
                self.scanning_since = None
                out.append((t + A1_BOOT_S, A1_BANNER))
            elif req.cmd == rp.Command.GET_INFO:
                info = rp.DeviceInfo(model=0x18, firmware_minor=29, firmware_major=1, hardware=7,
                                     serial=bytes(range(16)))
                out.append((at, rp.INFO_DESCRIPTOR + rp.encode_info(info)))
            elif req.cmd == rp.Command.GET_HEALTH:
                out.append(
                    (
                        at,
                        rp.HEALTH_DESCRIPTOR
                        + rp.encode_health(rp.DeviceHealth(rp.HealthStatus.GOOD)),
                    )
                )
            elif req.cmd == rp.Command.GET_SAMPLERATE:
                out.append(
                    (at, rp.SAMPLERATE_DESCRIPTOR + rp.encode_samplerate(rp.SampleRate(500, 125)))
                )
        return out


# --------------------------------------------------------------------- the world around the chip

STEP_S = 0.005          # lockstep interval: the A1 answers within one step
MOTOR_PIN_LEFT_DIR = 7
MOTOR_PIN_RIGHT_DIR = 8
MOTOCTL_PIN = 4


def pwm_from_duty(duty: float) -> int:
    """analogWrite value from a measured duty: Timer0 fast PWM is high for OCR+1 of 256 ticks;
    0 and 255 are plain LOW / HIGH."""
    if duty <= 0.5 / 256:
        return 0
    if duty >= 1.0 - 0.5 / 256:
        return PWM_MAX
    return max(0, min(PWM_MAX, int(round(duty * 256)) - 1))


def alpha_deg_from_pulse(width_us: float) -> float:
    return (width_us - SERVO_US_AT_ALPHA0) / SERVO_US_PER_DEG


def battery_mv(t: float, load: float) -> float:
    """The pack the virtual robot models (backend/sim/robot.py): 8.1 V, −1 mV per 30 s,
    sagging by 150 mV at full motor load."""
    return 8100.0 - t / 30.0 - 150.0 * load


@dataclass
class PinRecord:
    """What the world measured on the chip's pins (for tests and the docs)."""

    servo_pulses: list = field(default_factory=list)  # (t, width_us) of every D9 pulse
    motor: list = field(default_factory=list)         # (t, pwm_left, pwm_right) on change, signed
    motoctl: list = field(default_factory=list)       # (t, level) of D4 on change
    keep: int = 20000                                  # entries kept per list

    def add(self, lst: list, item) -> None:
        lst.append(item)
        if len(lst) > self.keep:
            del lst[: len(lst) - self.keep]


class FirmwareRig:
    """The firmware on simavr inside the Python world: scene, A1, servo, body, battery.

    `step(dt)` advances both in lockstep and returns the bytes the MCU sent to the HC-05;
    `downlink(data)` queues bytes the HC-05 delivers to D2. Single-threaded (the link's thread).
    """

    def __init__(self, elf, scene, seed: int = 0, *, watchdog_s: float = 60.0,
                 eeprom: bytes | None = None, a1_byte_loss: float = 0.0):
        self.scene = scene.copy()
        # the share of A1 samples whose first byte is lost on the line (tests of the resync)
        self.a1_byte_loss = a1_byte_loss
        self.mount = self.scene.mount
        self._events = sorted(self.scene.events, key=lambda e: e.t)
        rng_lidar, _rng_servo, rng_mcu = (
            np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3)
        )
        self._rng = rng_mcu
        self.lidar = A1Model(self.scene.lidar, rng_lidar)
        self.a1 = A1Device()
        self.servo = Servo(0.0)
        # PWM 255 drives a wheel at MAX_SPEED_MM_S (board.h), the speed the firmware
        # dead-reckons with
        self.body = Body(self.scene, wheel_max_mm_s=MAX_SPEED_MM_S)
        self.record = PinRecord()
        self.pwm_left = self.pwm_right = 0
        self._duty = (0.0, 0.0)
        self._dir = (False, False)
        self.motoctl = False
        self._battery_sent: int | None = None
        self._pending_a1: list[tuple[float, bytes]] = []
        self._uplink = bytearray()
        self.harness = AvrHarness(elf, speed=0, watchdog_s=watchdog_s)
        if eeprom:  # programmed before the MCU runs (a key, a boot counter)
            self.harness.eeprom_write(0, eeprom)
            self.harness.reset()

    @property
    def time(self) -> float:
        return self.harness.time

    @property
    def counters(self) -> RunDone | None:
        """Harness counters: UART RX bytes handed over / lost to overrun, D3 framing errors, D2
        bytes."""
        return self.harness.done

    def downlink(self, data: bytes) -> None:
        if data:
            self.harness.soft_rx(data)

    def step(self, dt: float = STEP_S) -> bytes:
        h, F = self.harness, self.harness.frequency
        t0, t1 = h.time, h.time + dt
        while self._events and self._events[0].t <= t1:
            self.scene.apply_event(self._events.pop(0))
        self.body.step(t0, dt, self.pwm_left, self.pwm_right)
        for at, data in self._pending_a1:
            h.uart_rx(data, int(at * F))
        self._pending_a1.clear()
        self._queue_samples(t1)
        load = (abs(self.pwm_left) + abs(self.pwm_right)) / (2 * PWM_MAX)
        mv = battery_mv(t1, load) + 3.0 * self._rng.standard_normal()
        pin_mv = round(mv / BATTERY_DIVIDER)
        if pin_mv != self._battery_sent:
            h.set_adc(0, pin_mv)
            self._battery_sent = pin_mv
        for ev in h.run_until(int(round(t1 * F))):
            self._handle(ev, F)
        out = bytes(self._uplink)
        self._uplink.clear()
        return out

    def _queue_samples(self, t_end: float) -> None:
        """The A1's samples measured before t_end, each on the line at its own time."""
        since = self.a1.scanning_since
        if since is None or not self.motoctl:
            self.lidar.timing(t_end)  # it spins (or not); nothing is sent
            return
        s = self.lidar.advance(t_end, self.scene, self.mount, self.body.pose, self.servo.angle_at)
        keep = s.t >= since
        if not keep.any():
            return
        s = s[keep]
        raw = np.frombuffer(
            rplidar.encode_samples(s.start_flag, s.quality, s.angle_q6, s.distance_q2),
            dtype=np.uint8,
        ).reshape(-1, rplidar.SAMPLE_LEN)
        self._send_a1(np.round(s.t * self.harness.frequency).astype(np.uint64), raw)

    def _send_a1(self, cycles: np.ndarray, raw: np.ndarray) -> None:
        if not self.a1_byte_loss:
            self.harness.uart_rx_records(cycles, raw)
            return
        start = 0
        for i in np.flatnonzero(self._rng.random(len(raw)) < self.a1_byte_loss).tolist():
            if i > start:
                self.harness.uart_rx_records(cycles[start:i], raw[start:i])
            self.harness.uart_rx_records(cycles[i:i + 1], raw[i:i + 1, 1:])
            start = i + 1
        if start < len(raw):
            self.harness.uart_rx_records(cycles[start:], raw[start:])

    def _handle(self, ev, F: int) -> None:
        if isinstance(ev, UartTx):
            self._uplink += ev.data
        elif isinstance(ev, LidarRequest):
            self._pending_a1 += self.a1.hear(ev.data, ev.cycle / F)
        elif isinstance(ev, ServoPulse):
            t = (ev.cycle + ev.width_cycles) / F
            us = ev.width_us
            self.record.add(self.record.servo_pulses, (t, us))
            if SERVO_US_VALID[0] <= us <= SERVO_US_VALID[1]:
                self.servo.command(alpha_deg_from_pulse(us), max(t, self.servo.command_time))
        elif isinstance(ev, MotorDuty):
            self._duty = (ev.left, ev.right)
            self._update_motors(ev.cycle / F)
        elif isinstance(ev, PinLevels):
            self._dir = (ev.pin(MOTOR_PIN_LEFT_DIR), ev.pin(MOTOR_PIN_RIGHT_DIR))
            self._update_motors(ev.cycle / F)
            motoctl = ev.pin(MOTOCTL_PIN)
            if motoctl != self.motoctl:
                self.motoctl = motoctl
                self.record.add(self.record.motoctl, (ev.cycle / F, motoctl))

    def _update_motors(self, t: float) -> None:
        left = pwm_from_duty(self._duty[0]) * (1 if self._dir[0] else -1)
        right = pwm_from_duty(self._duty[1]) * (1 if self._dir[1] else -1)
        if (left, right) != (self.pwm_left, self.pwm_right):
            self.pwm_left, self.pwm_right = left, right
            self.record.add(self.record.motor, (t, left, right))

    def close(self) -> None:
        self.harness.close()


# ----------------------------------------------------------------------------- the link

def resolve_elf(uri_path: str) -> Path:
    """`firmware/build/mirrorscan.elf` (relative to the repository) or an absolute path."""
    p = Path(uri_path)
    if not p.is_absolute():
        p = REPO_ROOT / uri_path
    return p


class AvrLink(Link):
    """avr://PATH.elf?speed=1&scene=demo&seed=0 — see the module docstring."""

    scheme = "avr"

    def __init__(
        self,
        uri: str,
        elf: Path,
        scene,
        seed: int = 0,
        speed: float = 1.0,
        step_s: float = STEP_S,
        eeprom: bytes | None = None,
    ):
        super().__init__(uri)
        self.eeprom = eeprom
        self.elf = elf
        self.scene = scene
        self.seed = seed
        self.mount = scene.mount
        self.step_s = step_s
        self._pacer = Pacer(speed)
        self._downlink = WriteQueue()
        self._t = 0.0
        self.rig: FirmwareRig | None = None

    @classmethod
    def from_uri(cls, uri, parts, options) -> AvrLink:
        from .sim import load_scene_option, parse_int, parse_speed
        path = (parts.netloc + parts.path) or "firmware/build/mirrorscan.elf"
        elf = check_elf(resolve_elf(path))
        seed = parse_int("seed", options.get("seed", 0))
        speed = parse_speed(options.get("speed", 1))
        scene = load_scene_option(options.get("scene") or "demo")
        key, epoch = parse_key_options(options)
        eeprom = None if key is None else robot_eeprom(key, epoch)
        return cls(uri, elf, scene, seed=seed, speed=speed, eeprom=eeprom)

    @property
    def speed(self) -> float:
        return self._pacer.speed

    def clock(self) -> float:
        return self._t

    def write(self, data: bytes) -> None:
        self._downlink.put(data)

    def _open(self) -> None:
        self.rig = FirmwareRig(self.elf, self.scene, self.seed, eeprom=self.eeprom)

    def _close_transport(self) -> None:
        if self.rig is not None:
            self.rig.close()

    def _run(self) -> None:
        rig = self.rig
        assert rig is not None  # _open made it
        self._set_state(
            LinkState.CONNECTED, f"firmware {self.elf.name} on simavr, scene {self.scene.name}"
        )
        try:
            while not self._should_stop():
                wait = self._pacer.delay(self._t)
                if wait:
                    self._stop.wait(wait)
                    continue
                rig.downlink(self._downlink.take())
                uplink = rig.step(self.step_s)
                self._t = rig.time
                self._emit_bytes(uplink, self._t)
                self._tick(self._t)
        except HarnessError as exc:
            self._end_detail = str(exc)
