"""`rplidar://` — a bare RPLIDAR A1 on USB, read with the Slamtec protocol, as a robot.

    rplidar:///dev/ttyUSB0                  2D: every sample arrives as PLANAR_SCAN
    rplidar:///dev/ttyUSB0?alpha=12         3D: a mirror fixed at 12° → SCAN_SLICEs at α = 12°
    options: baud=N (default 115200), alpha=DEG (fixed mirror tilt; none = no mirror),
             azimuth=DEG (A1 angle of the mirror's β = 0 ray, default 0)

The link opens the port with pyserial, starts the motor (DTR low on USB adapters; a pty
refuses DTR, which is ignored), sends STOP, checks GET_HEALTH, starts SCAN, and parses the
stream with `backend.rplidar.HostParser`.  The samples go through the same firmware model the
virtual robot runs (`backend.sim.firmware_model`, with a fixed mirror and no motors), so the
session receives our wire protocol — slices, planar scans, heartbeats, telemetry, CONFIG_APPLIED
— exactly as from a robot.  Gateway frames written to the link are answered by that model;
nothing is sent to the A1 but its own commands.  A scan that stalls for 1 s is restarted; a
vanished port is reported (LOST) and reopened with back-off (`base.StreamLink`).
"""
from __future__ import annotations

import errno
import math
import os
import time

import numpy as np
import serial

from backend import rplidar
from backend.rplidar import Command
from backend.sim.board import Board
from backend.sim.firmware_model import FirmwareModel
from backend.sim.lidar import A1Samples
from backend.sim.servo import FixedMirror

from .base import LinkError, StreamLink
from .serial_link import DEFAULT_BAUD, baud_from_options, port_from_uri, serial_port_reason

READ_TIMEOUT_S = 0.005
READ_MAX = 4096
HEALTH_TIMEOUT_S = 1.0
STALL_S = 1.0  # no sample for this long while scanning: restart the scan
STOP_WAIT_S = 0.002  # the A1 needs ≥ 1 ms after STOP, ≥ 2 ms after RESET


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

    def __init__(self, uri: str, port: str, baud: int = DEFAULT_BAUD, alpha_deg: float | None = None,
                 azimuth_deg: float = 0.0, **kwargs):
        super().__init__(uri, **kwargs)
        self.port = port
        self.baud = baud
        self.alpha_deg = alpha_deg
        self.azimuth_deg = azimuth_deg
        alpha_cdeg = None if alpha_deg is None else int(round(alpha_deg * 100))
        board = Board.fixed_mirror(alpha_cdeg, has_motors=False, has_odometry=False,
                                   mirror_azimuth_q6=int(round(azimuth_deg * 64)) % (360 * 64))
        self._t0 = time.monotonic()
        self.firmware = FirmwareModel(board, FixedMirror(alpha_deg or 0.0), t0=0.0)
        self._parser = rplidar.HostParser()
        self._last_batch_t = 0.0
        self._last_sample_t = 0.0
        self._last_restart_t = 0.0
        self.health: rplidar.DeviceHealth | None = None

    @classmethod
    def from_uri(cls, uri, parts, options) -> "RplidarLink":
        port = port_from_uri(parts)
        if not port:
            raise LinkError(f"no serial port in {uri!r} (expected e.g. rplidar:///dev/ttyUSB0?alpha=10)")
        baud = baud_from_options(uri, options)
        alpha = _angle_option(uri, options, "alpha", 0.0, 45.0)
        azimuth = _angle_option(uri, options, "azimuth", -180.0, 360.0)
        return cls(uri, port, baud, alpha_deg=alpha, azimuth_deg=azimuth or 0.0)

    def describe(self) -> str:
        mode = "2D" if self.alpha_deg is None else f"mirror fixed at {self.alpha_deg:g}°"
        return f"RPLIDAR on {self.port} at {self.baud} baud ({mode})"

    @staticmethod
    def reason(exc: BaseException) -> str:
        return serial_port_reason(exc)

    def clock(self) -> float:
        return time.monotonic() - self._t0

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
            self.health = self._check_health(port)
            if self.health.status == rplidar.HealthStatus.ERROR:
                self.firmware.report_lidar_health(self.health.error_code)
            self._start_scan(port)
        except (serial.SerialException, OSError) as exc:
            port.close()
            raise LinkError(f"cannot talk to the RPLIDAR on {self.port}: {self.reason(exc)}") from None
        except LinkError:
            port.close()
            raise
        return port

    def _check_health(self, port) -> rplidar.DeviceHealth:
        port.write(rplidar.request(Command.STOP))
        time.sleep(STOP_WAIT_S)
        port.reset_input_buffer()
        parser = rplidar.HostParser()
        port.write(rplidar.request(Command.GET_HEALTH))
        deadline = time.monotonic() + HEALTH_TIMEOUT_S
        while time.monotonic() < deadline and not self._stop.is_set():
            for event in parser.feed(port.read(max(1, port.in_waiting))):
                if isinstance(event, rplidar.DeviceHealth):
                    return event
        raise LinkError(f"no answer to GET_HEALTH from {self.port}: is an RPLIDAR A1 connected at {self.baud} baud?")

    def _start_scan(self, port) -> None:
        self._parser.reset()
        port.write(rplidar.request(Command.SCAN))
        now = self.clock()
        self._last_sample_t = self._last_batch_t = self._last_restart_t = now

    def _read(self, port) -> bytes:
        data = port.read(max(1, min(port.in_waiting, READ_MAX)))
        now = self.clock()
        batches = [e for e in self._parser.feed(data) if isinstance(e, rplidar.ScanSamples)] if data else []
        samples = self._timestamped(batches, now)
        if len(samples):
            self._last_sample_t = now
        elif now - self._last_sample_t > STALL_S and now - self._last_restart_t > STALL_S:
            port.write(rplidar.request(Command.STOP))
            time.sleep(STOP_WAIT_S)
            port.reset_input_buffer()
            self._start_scan(port)
            self._last_sample_t = now - STALL_S  # keep the firmware model's timeout honest
        self.firmware.lidar_bytes_lost = self._parser.dropped_bytes
        self.firmware.run(samples, now)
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
        return A1Samples(t, cat("start_flag"), cat("quality").astype(np.uint8), cat("angle_q6"), cat("distance_q2"))

    def _send(self, port, data: bytes) -> None:
        # Gateway frames are for the robot's firmware, which here is the model in this process.
        self.firmware.receive(data, self.clock())

    def _disconnect(self, port) -> None:
        try:
            port.write(rplidar.request(Command.STOP))
            _set_dtr(port, True)  # motor off
        finally:
            port.close()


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
