"""`rplidar://` — a bare RPLIDAR A1 on USB, read with the Slamtec protocol, as a robot.

    rplidar:///dev/ttyUSB0                  2D: every sample arrives as PLANAR_SCAN
    rplidar:///dev/ttyUSB0?alpha=12         3D: a mirror fixed at 12° → SCAN_SLICEs at α = 12°
    options: baud=N (default 115200), alpha=DEG (fixed mirror tilt; none = no mirror),
             azimuth=DEG (A1 angle of the mirror's β = 0 ray, default 0),
             mode=boost|express|standard (default boost: the device's best scan mode),
             min_quality=N (SCAN-mode returns weaker than N are dropped; default 16, 0 = keep all)

The link opens the port with pyserial, starts the motor (DTR low on USB adapters; a pty
refuses DTR, which is ignored), sends STOP, checks GET_HEALTH, reads GET_INFO and picks the
scan (docs/rplidar.md): `boost` asks GET_LIDAR_CONF (firmware 1.24 on) for the scan modes and
runs the typical one — on an A1 with firmware 1.29 "Sensitivity", ≈ 7 940 samples/s in ultra
capsules; `express` runs the legacy express scan (firmware 1.17 on, 4 000 samples/s);
`standard` (and any older firmware) the legacy SCAN, 2 000 samples/s.  A scan that does not
start falls back to SCAN.  The stream is parsed with `backend.rplidar.HostParser`; the
samples go through the same firmware model the virtual robot runs (`backend.sim.firmware_model`,
with a fixed mirror and no motors), so the session receives our wire protocol — slices, planar
scans, heartbeats, telemetry, CONFIG_APPLIED — exactly as from a robot.  Gateway frames
written to the link are answered by that model; nothing is sent to the A1 but its own
commands.  A scan that stalls for 1 s is restarted; a vanished port is reported (LOST) and
reopened with back-off (`base.StreamLink`).  `lidar_stats()` gives the scan mode and the
samples per second measured.
"""
from __future__ import annotations

import collections
import errno
import math
import os
import time
from dataclasses import dataclass

import numpy as np
import serial

from backend import rplidar
from backend.board import Board
from backend.rplidar import Command, ConfType, DataType, ScanMode
from backend.sim.firmware_model import FirmwareModel
from backend.sim.lidar import A1Samples
from backend.sim.servo import FixedMirror

from .base import LinkError, StreamLink
from .serial_link import DEFAULT_BAUD, baud_from_options, port_from_uri, serial_port_reason

READ_TIMEOUT_S = 0.005
READ_MAX = 4096
HEALTH_TIMEOUT_S = 1.0
QUERY_TIMEOUT_S = 0.5  # GET_INFO, GET_SAMPLERATE, each GET_LIDAR_CONF (sent twice within it)
SCAN_START_TIMEOUT_S = 1.0  # the scan's descriptor (the request is sent twice within it)
STALL_S = 1.0  # no sample for this long while scanning: restart the scan
STOP_WAIT_S = 0.01  # the A1 needs ≥ 1 ms after STOP; 10 ms leaves room for a busy host
RATE_WINDOW_S = 2.0
MODES = ("boost", "express", "standard")
MAX_CONF_MODES = 16

STANDARD = ScanMode(0, "Standard", 500.0, 12.0, DataType.SCAN)
LEGACY_EXPRESS = ScanMode(0, "Express", 250.0, 12.0, DataType.EXPRESS_SCAN)


@dataclass(frozen=True)
class LidarStats:
    """What `rplidar://` reads: the scan mode in use and the samples per second measured."""

    mode: str  # scan mode name, e.g. "Sensitivity"
    answer_type: int  # its DataType: 0x81 samples, 0x82 legacy capsules, 0x84 ultra capsules
    nominal_samples_per_s: float  # what the device says the mode gives
    samples_per_s: float  # decoded, over the last RATE_WINDOW_S
    samples: int  # decoded since the link was made
    firmware: str  # e.g. "1.29" ("" if GET_INFO was not answered)
    dropped_bytes: int  # bytes the parser could not use


def _set_dtr(port: serial.Serial, value: bool) -> None:
    """DTR drives the A1's motor on USB adapters (low = spin).  A pty has no DTR line and
    refuses the ioctl (ENOTTY); a port that cannot do it simply has no motor line."""
    try:
        port.dtr = value
    except OSError as exc:
        if exc.errno not in (errno.ENOTTY, errno.EINVAL):
            raise


class RplidarLink(StreamLink):
    scheme = "rplidar"
    stream_errors = (serial.SerialException, OSError)

    def __init__(
        self,
        uri: str,
        port: str,
        baud: int = DEFAULT_BAUD,
        alpha_deg: float | None = None,
        azimuth_deg: float = 0.0,
        mode: str = "boost",
        min_quality: int = rplidar.QUALITY_MIN,
        **kwargs,
    ):
        super().__init__(uri, **kwargs)
        self.min_quality = min_quality  # weaker returns are dropped (docs/geometry.md §9)
        if mode not in MODES:
            raise LinkError(f"bad mode {mode!r} in {uri!r}: expected {', '.join(MODES)}")
        self.port = port
        self.baud = baud
        self.alpha_deg = alpha_deg
        self.azimuth_deg = azimuth_deg
        self.requested_mode = mode
        alpha_cdeg = None if alpha_deg is None else int(round(alpha_deg * 100))
        board = Board.fixed_mirror(alpha_cdeg, has_motors=False, has_odometry=False,
                                   mirror_azimuth_q6=int(round(azimuth_deg * 64)) % (360 * 64))
        self._t0 = time.monotonic()
        self.firmware = FirmwareModel(board, FixedMirror(alpha_deg or 0.0), t0=0.0)
        self._parser = rplidar.HostParser()
        self._last_batch_t = 0.0
        self._last_sample_t = 0.0
        self._last_restart_t = 0.0
        self._rate: collections.deque[tuple[float, int]] = collections.deque()
        self.health: rplidar.DeviceHealth | None = None
        self.device: rplidar.DeviceInfo | None = None
        self.modes: tuple[ScanMode, ...] = ()  # the device's GET_LIDAR_CONF scan modes
        self.scan_mode: ScanMode | None = None  # the scan running
        self.fallback = ""  # why the scan running is not the one asked for
        self._start_request = rplidar.request(Command.SCAN)

    @classmethod
    def from_uri(cls, uri, parts, options) -> RplidarLink:
        port = port_from_uri(parts)
        if not port:
            raise LinkError(f"no serial port in {uri!r} (expected e.g. rplidar:///dev/ttyUSB0?alpha=10)")
        baud = baud_from_options(uri, options)
        alpha = _angle_option(uri, options, "alpha", 0.0, 45.0)
        azimuth = _angle_option(uri, options, "azimuth", -180.0, 360.0)
        mode = options.get("mode") or "boost"
        min_quality = _int_option(uri, options, "min_quality", 0, 63, rplidar.QUALITY_MIN)
        return cls(
            uri,
            port,
            baud,
            alpha_deg=alpha,
            azimuth_deg=azimuth or 0.0,
            mode=str(mode).lower(),
            min_quality=min_quality,
        )

    def describe(self) -> str:
        rig = "2D" if self.alpha_deg is None else f"mirror fixed at {self.alpha_deg:g}°"
        scan = ""
        if self.scan_mode is not None:
            scan = f", {self.scan_mode.name} scan, {self.scan_mode.samples_per_s:,.0f} samples/s"
            if self.fallback:
                scan += f" ({self.fallback})"
        return f"RPLIDAR on {self.port} at {self.baud} baud ({rig}{scan})"

    @staticmethod
    def reason(exc: BaseException) -> str:
        return serial_port_reason(exc)

    def clock(self) -> float:
        return time.monotonic() - self._t0

    def lidar_stats(self) -> LidarStats | None:
        """The scan mode and the decoded samples per second (None before the first scan)."""
        mode = self.scan_mode
        if mode is None:
            return None
        now = self.clock()
        recent = [(t, n) for t, n in list(self._rate) if t > now - RATE_WINDOW_S]
        span = min(RATE_WINDOW_S, now - recent[0][0]) if recent else 0.0
        rate = sum(n for _, n in recent[1:]) / span if span > 0 else 0.0
        return LidarStats(
            mode.name,
            mode.answer_type,
            mode.samples_per_s,
            rate,
            self._parser.samples,
            self.device.firmware if self.device else "",
            self._parser.dropped_bytes,
        )

    # -- StreamLink ---------------------------------------------------------------------
    def _connect(self):
        if self.port.startswith("/") and not os.path.exists(self.port):
            raise LinkError(f"serial port {self.port} does not exist")
        try:
            port = serial.Serial(self.port, self.baud, timeout=READ_TIMEOUT_S, write_timeout=0.5)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f"cannot open serial port {self.port}: {self.reason(exc)}") from None
        try:
            _set_dtr(port, False)  # motor on
            self._stop_scan(port)
            self.health = self._ask(
                port, rplidar.request(Command.GET_HEALTH), rplidar.DeviceHealth, HEALTH_TIMEOUT_S
            )
            if self.health is None:
                raise LinkError(
                    f"no answer to GET_HEALTH from {self.port}: "
                    f"is an RPLIDAR A1 connected at {self.baud} baud?"
                )
            if self.health.status == rplidar.HealthStatus.ERROR:
                self.firmware.report_lidar_health(self.health.error_code)
            self.device = self._ask(port, rplidar.request(Command.GET_INFO), rplidar.DeviceInfo)
            self.scan_mode, self._start_request, self.fallback = self._choose_scan(port)
            self._begin_scan(port)
        except (serial.SerialException, OSError) as exc:
            port.close()
            raise LinkError(
                f"cannot talk to the RPLIDAR on {self.port}: {self.reason(exc)}"
            ) from None
        except LinkError:
            port.close()
            raise
        return port

    def _ask(
        self, port, req: bytes, kind, timeout: float = QUERY_TIMEOUT_S, accept=lambda event: True
    ):
        """Send `req` (twice within `timeout` if need be) and return the first `kind` event
        `accept` takes, or None."""
        parser = rplidar.HostParser()
        for _attempt in range(2):
            port.write(req)
            deadline = time.monotonic() + timeout / 2
            while time.monotonic() < deadline and not self._stop.is_set():
                for event in parser.feed(port.read(max(1, port.in_waiting))):
                    if isinstance(event, kind) and accept(event):
                        return event
        return None

    def _conf(self, port, conf_type: int, mode: int | None = None) -> rplidar.LidarConf | None:
        answer = self._ask(port, rplidar.lidar_conf_request(conf_type, mode), rplidar.LidarConf,
                           accept=lambda e: e.conf_type == conf_type)
        return answer if answer is not None and answer.data else None

    def _scan_modes(self, port) -> tuple[tuple[ScanMode, ...], int | None]:
        """The device's scan modes and its typical one, from GET_LIDAR_CONF (() if it has none)."""
        count = self._conf(port, ConfType.SCAN_MODE_COUNT)
        n_modes = None if count is None else count.integer()
        if n_modes is None:
            return (), None
        modes = []
        for i in range(min(n_modes, MAX_CONF_MODES)):
            us, dist, ans, name = (
                self._conf(port, t, i)
                for t in (
                    ConfType.SCAN_MODE_US_PER_SAMPLE,
                    ConfType.SCAN_MODE_MAX_DISTANCE,
                    ConfType.SCAN_MODE_ANS_TYPE,
                    ConfType.SCAN_MODE_NAME,
                )
            )
            if us is None or dist is None or ans is None or name is None:
                continue
            # _conf returns only answers with data, so these are never None; the check narrows
            us_q8, dist_q8, ans_type = us.q8(), dist.q8(), ans.integer()
            if not us_q8 or dist_q8 is None or ans_type is None:
                continue
            modes.append(ScanMode(i, name.text() or f"mode {i}", us_q8, dist_q8, ans_type))
        typical = self._conf(port, ConfType.SCAN_MODE_TYPICAL)
        return tuple(modes), None if typical is None else typical.integer()

    def _choose_scan(self, port) -> tuple[ScanMode, bytes, str]:
        """(scan mode, the request that starts it, why it is not the one asked for)."""
        firmware = self.device.firmware_version if self.device is not None else (0, 0)
        want = self.requested_mode
        scan = rplidar.request(Command.SCAN)
        if want == "standard":
            return STANDARD, scan, ""
        if firmware < (1, 17):
            return (
                STANDARD,
                scan,
                f"firmware {self.device.firmware if self.device else '?'} has no express scan",
            )
        legacy = LEGACY_EXPRESS
        rate = self._ask(port, rplidar.request(Command.GET_SAMPLERATE), rplidar.SampleRate)
        if rate is not None and rate.express_us:
            legacy = ScanMode(0, LEGACY_EXPRESS.name, rate.express_us, 12.0, DataType.EXPRESS_SCAN)
        if want == "express":
            return legacy, rplidar.express_scan_request(0), ""
        self.modes, typical = self._scan_modes(port) if firmware >= (1, 24) else ((), None)
        usable = [m for m in self.modes if m.answer_type in rplidar.SCAN_DESCRIPTORS]
        best = next((m for m in usable if m.id == typical), None)
        if best is None and usable:
            best = min(usable, key=lambda m: m.us_per_sample)
        if best is None:
            why = (
                "no scan modes from GET_LIDAR_CONF"
                if firmware >= (1, 24)
                else f"firmware {self.device.firmware if self.device else '?'} has no scan modes"
            )
            return legacy, rplidar.express_scan_request(0), why
        if best.answer_type == DataType.SCAN:
            return best, scan, ""
        return best, rplidar.express_scan_request(best.id), ""

    def _stop_scan(self, port) -> None:
        port.write(rplidar.request(Command.STOP))
        time.sleep(STOP_WAIT_S)
        port.reset_input_buffer()

    def _begin_scan(self, port) -> None:
        """Start the chosen scan and wait for its descriptor; fall back to SCAN if it does not
        come."""
        if self._start_and_wait(port):
            return
        assert self.scan_mode is not None  # chosen by _choose_scan before any start
        if self.scan_mode.answer_type != DataType.SCAN:
            self.fallback = f"{self.scan_mode.name} did not start"
            self.scan_mode, self._start_request = STANDARD, rplidar.request(Command.SCAN)
            self._stop_scan(port)
            if self._start_and_wait(port):
                return
        raise LinkError(f"the RPLIDAR on {self.port} does not start scanning")

    def _start_and_wait(self, port) -> bool:
        assert self.scan_mode is not None
        want = self.scan_mode.answer_type
        for _attempt in range(2):
            self._start_scan(port)
            deadline = time.monotonic() + SCAN_START_TIMEOUT_S / 2
            while time.monotonic() < deadline and not self._stop.is_set():
                for event in self._parser.feed(port.read(max(1, port.in_waiting))):
                    if isinstance(event, rplidar.Descriptor) and event.data_type == want:
                        return True
        return False

    def _start_scan(self, port) -> None:
        self._parser.reset()
        port.write(self._start_request)
        now = self.clock()
        self._last_sample_t = self._last_batch_t = self._last_restart_t = now

    def _read(self, port) -> bytes:
        data = port.read(max(1, min(port.in_waiting, READ_MAX)))
        now = self.clock()
        batches = (
            [e for e in self._parser.feed(data) if isinstance(e, rplidar.ScanSamples)]
            if data
            else []
        )
        samples = self._timestamped(batches, now)
        if len(samples):
            self._last_sample_t = now
            self._rate.append((now, len(samples)))
            while self._rate and self._rate[0][0] < now - RATE_WINDOW_S:
                self._rate.popleft()
        elif now - self._last_sample_t > STALL_S and now - self._last_restart_t > STALL_S:
            self._stop_scan(port)
            self._start_scan(port)
            self._last_sample_t = now - STALL_S  # keep the firmware model's timeout honest
        self.firmware.lidar_bytes_lost = self._parser.dropped_bytes
        self.firmware.run(samples.without_low_quality(self.min_quality), now)
        return self.firmware.take_output()

    def _timestamped(self, batches, now: float) -> A1Samples:
        """The batches' samples with times spread evenly since the previous batch (the port
        delivers them late and in bursts; only their order and rate matter downstream)."""
        if not batches:
            return A1Samples.empty()
        n = sum(len(b) for b in batches)
        t = np.linspace(self._last_batch_t, now, n + 1)[1:]
        self._last_batch_t = now
        cat = lambda name: np.concatenate([getattr(b, name) for b in batches])  # noqa: E731
        return A1Samples(
            t,
            cat("start_flag"),
            cat("quality").astype(np.uint8),
            cat("angle_q6"),
            cat("distance_q2"),
        )

    def _send(self, port, data: bytes) -> None:
        # Gateway frames are for the robot's firmware, which here is the model in this process.
        self.firmware.receive(data, self.clock())

    def _disconnect(self, port) -> None:
        try:
            port.write(rplidar.request(Command.STOP))
            _set_dtr(port, True)  # motor off
        finally:
            port.close()


def _int_option(uri: str, options: dict, name: str, lo: int, hi: int, default: int) -> int:
    value = options.get(name)
    if value is None:
        return default
    try:
        number = int(value)
    except (TypeError, ValueError):
        number = None
    if number is None or not lo <= number <= hi:
        raise LinkError(f"bad {name} {value!r} in {uri!r}: expected a whole number {lo}…{hi}")
    return number


def _angle_option(uri: str, options: dict, name: str, lo: float, hi: float) -> float | None:
    value = options.get(name)
    if value is None or value == "":
        return None
    try:
        angle = float(value)
    except (TypeError, ValueError):
        angle = math.nan
    if not (math.isfinite(angle) and lo <= angle <= hi):
        raise LinkError(f"bad {name} {value!r} in {uri!r}: expected degrees within {lo:g}…{hi:g}")
    return angle
