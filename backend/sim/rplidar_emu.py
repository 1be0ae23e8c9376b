"""`mirrorscan-rplidar-emu`: an RPLIDAR A1 on a pseudo-terminal, measuring the demo scene.

    $ mirrorscan-rplidar-emu [--scene demo] [--seed 0] [--alpha DEG] [--rate-hz 7.5]
                             [--firmware 1.29|1.24|1.15]
    /dev/pts/7                      ← first stdout line: open this as the A1's serial port

The emulated A1 stands on the scene's rig at the robot's start pose, with the mirror fixed at
--alpha degrees (0: the mirror passes rays on in the scan plane), and answers the Slamtec
protocol (backend.rplidar, docs/rplidar.md) as an A1 with that firmware does:

* every firmware: GET_INFO, GET_HEALTH, SCAN / FORCE_SCAN, STOP, RESET (the boot banner);
* 1.24 and 1.29 add GET_SAMPLERATE, EXPRESS_SCAN and GET_LIDAR_CONF with the scan modes of
  `FIRMWARES` (1.29: Standard and Sensitivity, the typical one, in ultra capsules at
  ≈ 7 940 samples/s; 1.24: Standard, Express, Boost); EXPRESS_SCAN with working mode 0 gives
  the legacy express capsules at 4 000 samples/s;
* the accessory-board commands (motor PWM `A5 F0 …`, GET_ACC_BOARD_FLAG `A5 FF …`) and any
  command the firmware lacks are ignored, as an A1 does: no answer.

Samples are streamed in real time, paced to the wall clock, from the A1 model of
backend.sim.lidar.  After STOP the A1 takes the next request 1 ms later; after RESET it boots
for 2 ms (requests meanwhile are lost), then prints its banner; what it had measured but not
yet sent is dropped.  DTR (the motor line on
USB adapters) cannot be set on a pty; host libraries that set it need the work-around in
docs/simulator.md.  SIGTERM / SIGINT end it cleanly.
"""
from __future__ import annotations

import argparse
import hashlib
import math
import os
import select
import signal
import struct
import sys
import time
import tty
from dataclasses import dataclass, replace

import numpy as np

from backend import rplidar
from backend.rplidar import Command, ConfType, DataType, ScanMode

from .lidar import A1Model
from .scene import Scene, SceneError, load_scene

A1_INFO_MODEL = 0x18  # A1M8
A1_HARDWARE = 7
POLL_S = 0.005
BACKLOG_MAX = 32 * 1024  # ≈ 3 s of samples held for a slow reader, then the oldest are lost
STOP_SETTLE_S = 0.001  # after STOP the A1 takes the next request 1 ms later
RESET_BOOT_S = 0.002  # after RESET it boots for 2 ms, then prints its banner
MAX_DISTANCE_M = 12.0
LEGACY_EXPRESS_US = 250  # EXPRESS_SCAN working mode 0 (and every mode before firmware 1.24)
MEASURE_STEP_S = 0.02  # scans are measured in 20 ms steps (a capsule is 8–16 ms): less CPU

_BASE = frozenset({Command.STOP, Command.RESET, Command.SCAN, Command.FORCE_SCAN,
                   Command.GET_INFO, Command.GET_HEALTH})
_LATER = _BASE | {Command.GET_SAMPLERATE, Command.EXPRESS_SCAN, Command.GET_LIDAR_CONF}


@dataclass(frozen=True)
class A1Firmware:
    """What one firmware version answers. `modes` are its GET_LIDAR_CONF scan modes (none
    before 1.24); Standard's µs per sample is the scene's `sample_rate_hz`."""

    version: tuple[int, int]
    commands: frozenset
    modes: tuple[ScanMode, ...] = ()
    typical: int = 0


def _mode(i, name, us, answer_type):
    return ScanMode(i, name, us, MAX_DISTANCE_M, answer_type)


FIRMWARES = {
    "1.15": A1Firmware((1, 15), _BASE),
    "1.24": A1Firmware(
        (1, 24),
        _LATER,
        (
            _mode(0, "Standard", 500, DataType.SCAN),
            _mode(1, "Express", 250, DataType.EXPRESS_SCAN),
            _mode(2, "Boost", 125, DataType.ULTRA_SCAN),
        ),
        typical=2,
    ),
    "1.29": A1Firmware(
        (1, 29),
        _LATER,
        (
            _mode(0, "Standard", 500, DataType.SCAN),
            _mode(1, "Sensitivity", 126, DataType.ULTRA_SCAN),
        ),
        typical=1,
    ),
}
LEGACY_EXPRESS = _mode(0, "Express (legacy)", LEGACY_EXPRESS_US, DataType.EXPRESS_SCAN)


def boot_banner(version: tuple[int, int] = (1, 29)) -> bytes:
    return (f"RP LIDAR System.\r\nFirmware Ver {version[0]}.{version[1]:02d} - rtm, "
            f"HW Ver {A1_HARDWARE}\r\nModel: 18\r\n").encode()


BOOT_BANNER = boot_banner()


class EmulatedA1:
    """The device side of an A1, sans-I/O: `receive(data, t)` → reply bytes, `poll(t)` → what
    it sends up to time t (scan data while scanning, a boot banner when due)."""

    def __init__(
        self,
        scene: Scene,
        seed: int = 0,
        alpha_deg: float = 0.0,
        rotation_hz: float | None = None,
        firmware: str = "1.29",
    ):
        if firmware not in FIRMWARES:
            raise ValueError(f"firmware {firmware!r}: expected one of {', '.join(FIRMWARES)}")
        spec = scene.lidar if rotation_hz is None else replace(scene.lidar, rotation_hz=rotation_hz)
        self.scene = scene
        self.alpha_deg = float(alpha_deg)
        self.model = A1Model(spec, np.random.default_rng(seed))
        self.parser = rplidar.DeviceParser()
        self.firmware = FIRMWARES[firmware]
        standard_us = 1e6 / spec.sample_rate_hz
        self.modes = tuple(
            replace(m, us_per_sample=standard_us) if m.answer_type == DataType.SCAN else m
            for m in self.firmware.modes
        )
        self.standard = _mode(0, "Standard", standard_us, DataType.SCAN)
        self.scan: ScanMode | None = None  # the scan in progress
        self.samples_sent = 0
        self.stops = 0  # STOPs and RESETs heard: what was not sent by then is dropped
        self.lost_requests = 0  # heard while booting after RESET
        self.unsupported_requests = 0  # A1 commands this firmware does not have
        digest = hashlib.sha256(f"mirrorscan A1 emulator {seed}".encode()).digest()
        major, minor = self.firmware.version
        self.info = rplidar.DeviceInfo(A1_INFO_MODEL, minor, major, A1_HARDWARE, digest[:16])
        self._t = 0.0
        self._writer: rplidar.CapsuleWriter | None = None
        self._settle_until = -math.inf  # after STOP: requests wait until then
        self._boot_until = -math.inf  # after RESET: requests are lost until then
        self._deferred: list[rplidar.Request] = []
        self._banner_at: float | None = None

    @property
    def scanning(self) -> bool:
        return self.scan is not None

    def receive(self, data: bytes, t: float) -> bytes:
        """Requests from the host at time t → the bytes the A1 answers (after what it had
        measured before they arrived)."""
        out = bytearray(self.poll(t))
        for req in self.parser.feed(data):
            if t < self._boot_until:
                self.lost_requests += 1
            elif t < self._settle_until or self._deferred:
                self._deferred.append(req)  # still stopping: taken when it is done
            else:
                out += self._handle(req, t)
        return bytes(out)

    def _handle(self, req: rplidar.Request, t: float) -> bytes:
        if req.cmd not in self.firmware.commands:
            self.unsupported_requests += 1
            return b""
        return self._answer(req, t)

    def _take_deferred(self, t: float) -> bytes:
        out = bytearray()
        while self._deferred and t >= self._settle_until:
            at = max(self._settle_until, self._t)
            out += self._handle(self._deferred.pop(0), at)
        return bytes(out)

    def _answer(self, req: rplidar.Request, t: float) -> bytes:
        cmd = req.cmd
        if cmd == Command.GET_INFO:
            return rplidar.INFO_DESCRIPTOR + rplidar.encode_info(self.info)
        if cmd == Command.GET_HEALTH:
            return rplidar.HEALTH_DESCRIPTOR + rplidar.encode_health(
                rplidar.DeviceHealth(rplidar.HealthStatus.GOOD, 0)
            )
        if cmd == Command.GET_SAMPLERATE:
            rate = rplidar.SampleRate(round(self.standard.us_per_sample), LEGACY_EXPRESS_US)
            return rplidar.SAMPLERATE_DESCRIPTOR + rplidar.encode_samplerate(rate)
        if cmd in (Command.SCAN, Command.FORCE_SCAN):
            return self._start(self.standard, t)
        if cmd == Command.EXPRESS_SCAN:
            mode = self._express_mode(req.payload[0] if req.payload else 0)
            return b"" if mode is None else self._start(mode, t)
        if cmd == Command.GET_LIDAR_CONF:
            asked = rplidar.parse_lidar_conf_request(req.payload)
            return b"" if asked is None else rplidar.encode_lidar_conf(asked[0], self._conf(*asked))
        if cmd in (Command.STOP, Command.RESET):
            self.scan, self._writer = None, None
            self.stops += 1
            if cmd == Command.STOP:
                self._settle_until = t + STOP_SETTLE_S
            else:
                self._boot_until = self._banner_at = t + RESET_BOOT_S
                self._deferred.clear()
        return b""

    def _express_mode(self, working_mode: int) -> ScanMode | None:
        """The scan EXPRESS_SCAN starts: mode 0 (or any, before GET_LIDAR_CONF existed) is the
        legacy express scan; another is that conf scan mode (None: no such mode, no answer)."""
        if working_mode == 0 or not self.modes:
            return LEGACY_EXPRESS
        if working_mode < len(self.modes) and self.modes[working_mode].answer_type != DataType.SCAN:
            return self.modes[working_mode]
        return None

    def _conf(self, conf_type: int, mode_id: int) -> bytes:
        """GET_LIDAR_CONF data; empty for an entry this A1 does not have."""
        if conf_type == ConfType.SCAN_MODE_COUNT:
            return struct.pack("<H", len(self.modes))
        if conf_type == ConfType.SCAN_MODE_TYPICAL:
            return struct.pack("<H", self.firmware.typical)
        if mode_id >= len(self.modes):
            return b""
        mode = self.modes[mode_id]
        if conf_type == ConfType.SCAN_MODE_US_PER_SAMPLE:
            return struct.pack("<I", round(mode.us_per_sample * 256))
        if conf_type == ConfType.SCAN_MODE_MAX_DISTANCE:
            return struct.pack("<I", round(mode.max_distance_m * 256))
        if conf_type == ConfType.SCAN_MODE_ANS_TYPE:
            return bytes((mode.answer_type,))
        if conf_type == ConfType.SCAN_MODE_NAME:
            return mode.name.encode("ascii") + b"\0"
        return b""

    def _start(self, mode: ScanMode, t: float) -> bytes:
        if self.model.sample_rate_hz != mode.samples_per_s:
            self.model.set_sample_rate(mode.samples_per_s, t)
        else:
            self.model.timing(t)  # the motor kept turning: skip what was not measured
        self._t = t
        self.scan = mode
        capsules = mode.answer_type != DataType.SCAN
        self._writer = rplidar.CapsuleWriter(mode.answer_type) if capsules else None
        return rplidar.SCAN_DESCRIPTORS[mode.answer_type]

    def poll(self, t: float) -> bytes:
        if self._banner_at is not None and t >= self._banner_at:
            self._banner_at = None
            return boot_banner(self.firmware.version)
        deferred = self._take_deferred(t)
        return deferred + self._measure(t)

    def _measure(self, t: float) -> bytes:
        if self.scan is None or t < self._t + MEASURE_STEP_S:
            return b""
        parallax = None if self._writer is None else rplidar.angle_offset_deg
        s = self.model.advance(
            t,
            self.scene,
            self.scene.mount,
            self.scene.robot.start,
            lambda times: np.full(np.shape(times), self.alpha_deg),
            parallax_deg=parallax,
        )
        self._t = t
        self.samples_sent += len(s)
        if self._writer is not None:
            return self._writer.add(s.angle_q6, s.distance_q2)
        return rplidar.encode_samples(s.start_flag, s.quality, s.angle_q6, s.distance_q2)


def _parse_args(argv):
    p = argparse.ArgumentParser(
        prog="mirrorscan-rplidar-emu",
        description="An RPLIDAR A1 on a pseudo-terminal, measuring a mirrorscan scene.",
    )
    p.add_argument(
        "--scene", default="demo", help="built-in scene name or scene file (default: demo)"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--alpha", type=float, default=0.0, help="fixed mirror tilt in degrees (default 0)"
    )
    p.add_argument(
        "--rate-hz",
        type=float,
        default=None,
        help="rotation rate, 5.5–10 Hz (default: the scene's, 7.5)",
    )
    p.add_argument("--firmware", default="1.29", choices=sorted(FIRMWARES),
                   help="firmware to emulate: 1.29 (default), 1.24, or 1.15 (SCAN only)")
    args = p.parse_args(argv)
    if args.rate_hz is not None and not 5.5 <= args.rate_hz <= 10.0:
        p.error(f"--rate-hz {args.rate_hz}: the A1 turns at 5.5–10 Hz")
    if not 0.0 <= args.alpha <= 45.0:
        p.error(f"--alpha {args.alpha}: expected 0–45 degrees")
    return args


def main(argv=None) -> int:
    args = _parse_args(argv)
    try:
        scene = load_scene(args.scene)
    except SceneError as exc:
        print(f"mirrorscan-rplidar-emu: {exc}", file=sys.stderr)
        return 2
    device = EmulatedA1(scene, seed=args.seed, alpha_deg=args.alpha, rotation_hz=args.rate_hz,
                        firmware=args.firmware)

    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)  # no echo, no line editing: bytes pass as they are
    os.set_blocking(master, False)
    stop = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.append(True))
    print(os.ttyname(slave), flush=True)

    t0 = time.monotonic()
    backlog = bytearray()  # what the pty would not take yet (a USB adapter's buffer)
    dropped = 0
    try:
        while not stop:
            readable, _, _ = select.select([master], [], [], POLL_S)
            now = time.monotonic() - t0
            if readable:
                try:
                    data = os.read(master, 4096)
                except OSError:  # EAGAIN, EINTR, or EIO while nobody has the slave open
                    data = b""
                stops = device.stops
                reply = device.receive(data, now)
                if device.stops != stops:  # STOP / RESET: what the A1 had not sent is never sent
                    backlog.clear()
                backlog += reply
            backlog += device.poll(now)
            if backlog:
                try:
                    del backlog[:os.write(master, backlog)]
                except OSError:
                    pass
                if len(backlog) > BACKLOG_MAX:  # nobody reads: the A1 does not wait for them
                    dropped += len(backlog) - BACKLOG_MAX
                    del backlog[:len(backlog) - BACKLOG_MAX]
    finally:
        os.close(master)
        os.close(slave)
    print(f"stopped: {device.samples_sent} samples measured, {dropped} bytes unread, "
          f"{device.lost_requests} requests lost while booting after RESET", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
