"""Slamtec RPLIDAR A1 serial protocol (REFERENCE.md §2), sans-I/O, both sides.

Host side (a gateway reading a bare A1, the firmware model): :func:`request` builds
commands, :class:`HostParser` turns the A1's bytes into events — :class:`Descriptor`,
:class:`DeviceInfo`, :class:`DeviceHealth`, :class:`SampleRate` and, while scanning,
:class:`ScanSamples` batches (NumPy arrays, one batch per ``feed``).

Device side (the emulator, the virtual robot's A1 model): :class:`DeviceParser` turns the
host's bytes into :class:`Request` s; ``encode_*`` build descriptors, response bodies and
5-byte scan samples (vectorised).

Wire facts, 115200 8N1, little-endian:
- request ``A5 cmd``; if ``cmd & 0x80``: ``A5 cmd size payload… checksum`` with checksum =
  XOR of every byte before it (A5 included);
- response descriptor ``A5 5A`` + u32 (bits 0-29 length, 30-31 send mode) + data type;
- scan sample (5 bytes): ``b0`` bit0 S (new rotation), bit1 !S, bits 2-7 quality;
  u16 bit0 check bit C (= 1), angle_q6 = value >> 1; u16 distance_q2 (mm * 4; 0 = none).
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass
from typing import Union

import numpy as np

SYNC = 0xA5
DESCRIPTOR_SYNC = b"\xa5\x5a"
DESCRIPTOR_LEN = 7
SAMPLE_LEN = 5
SERIAL_LEN = 16


class Command(enum.IntEnum):
    """Request command bytes (``cmd & 0x80`` means the request carries a payload)."""

    STOP = 0x25  # no response; wait >= 1 ms
    RESET = 0x40  # no response; wait >= 2 ms (the A1 then prints a boot banner)
    SCAN = 0x20
    FORCE_SCAN = 0x21
    GET_INFO = 0x50
    GET_HEALTH = 0x52
    GET_SAMPLERATE = 0x59
    EXPRESS_SCAN = 0x82
    SET_MOTOR_PWM = 0xF0  # an A2 command host libraries send anyway; an A1 ignores it


A1_COMMANDS = frozenset(
    {
        Command.STOP,
        Command.RESET,
        Command.SCAN,
        Command.FORCE_SCAN,
        Command.GET_INFO,
        Command.GET_HEALTH,
        Command.GET_SAMPLERATE,
        Command.EXPRESS_SCAN,
    }
)


class SendMode(enum.IntEnum):
    SINGLE = 0  # one response body
    MULTIPLE = 1  # bodies until STOP (scans)


class DataType(enum.IntEnum):
    """Descriptor data type byte."""

    INFO = 0x04
    HEALTH = 0x06
    SAMPLERATE = 0x15
    SCAN = 0x81
    EXPRESS_SCAN = 0x82


class HealthStatus(enum.IntEnum):
    GOOD = 0
    WARNING = 1
    ERROR = 2


# --------------------------------------------------------------------------- requests


def _xor(data: bytes) -> int:
    checksum = 0
    for byte in data:
        checksum ^= byte
    return checksum


def request(cmd: int, payload: bytes = b"") -> bytes:
    """The bytes of one request: ``A5 cmd`` or, with a payload or ``cmd & 0x80``,
    ``A5 cmd size payload checksum``."""
    if not 0 <= cmd <= 0xFF:
        raise ValueError(f"command {cmd!r} is outside 0..255")
    if len(payload) > 0xFF:
        raise ValueError(f"request payload of {len(payload)} bytes is longer than 255")
    if not payload and not cmd & 0x80:
        return bytes((SYNC, cmd))
    head = bytes((SYNC, cmd, len(payload))) + bytes(payload)
    return head + bytes((_xor(head),))


@dataclass(frozen=True, slots=True)
class Request:
    """A request as the device sees it."""

    cmd: int
    payload: bytes = b""


# --------------------------------------------------------------------------- responses


@dataclass(frozen=True, slots=True)
class Descriptor:
    """A response descriptor: what the bodies that follow are."""

    length: int  # bytes per body
    mode: int  # SendMode
    data_type: int  # DataType


@dataclass(frozen=True, slots=True)
class DeviceInfo:
    """GET_INFO body (20 bytes)."""

    model: int
    firmware_minor: int
    firmware_major: int
    hardware: int
    serial: bytes  # 16 bytes

    @property
    def firmware(self) -> str:
        return f"{self.firmware_major}.{self.firmware_minor:02d}"

    @property
    def serial_hex(self) -> str:
        return self.serial.hex().upper()


@dataclass(frozen=True, slots=True)
class DeviceHealth:
    """GET_HEALTH body (3 bytes)."""

    status: int  # HealthStatus
    error_code: int = 0


@dataclass(frozen=True, slots=True)
class SampleRate:
    """GET_SAMPLERATE body (4 bytes): microseconds per sample."""

    standard_us: int
    express_us: int


@dataclass(frozen=True, eq=False)
class ScanSamples:
    """A batch of standard scan samples, in arrival order (one array entry per sample)."""

    start_flag: np.ndarray  # bool: first sample of a new rotation
    quality: np.ndarray  # uint8, 0..63
    angle_q6: np.ndarray  # uint16, 1/64 degree
    distance_q2: np.ndarray  # uint16, 1/4 mm; 0 = no return

    def __len__(self) -> int:
        return len(self.angle_q6)

    def angle_deg(self) -> np.ndarray:
        return self.angle_q6.astype(np.float32) / np.float32(64)

    def distance_mm(self) -> np.ndarray:
        return self.distance_q2.astype(np.float32) / np.float32(4)


HostEvent = Union[Descriptor, DeviceInfo, DeviceHealth, SampleRate, ScanSamples]

_U32 = struct.Struct("<I")
_INFO = struct.Struct("<BBBB16s")
_HEALTH = struct.Struct("<BH")
_SAMPLERATE = struct.Struct("<HH")


def encode_descriptor(length: int, mode: int, data_type: int) -> bytes:
    """``A5 5A`` + u32 (length | mode << 30) + data type."""
    if not 0 <= length < 1 << 30 or not 0 <= mode <= 3 or not 0 <= data_type <= 0xFF:
        raise ValueError(f"descriptor ({length}, {mode}, {data_type}) does not fit")
    return DESCRIPTOR_SYNC + _U32.pack(length | mode << 30) + bytes((data_type,))


SCAN_DESCRIPTOR = encode_descriptor(SAMPLE_LEN, SendMode.MULTIPLE, DataType.SCAN)
INFO_DESCRIPTOR = encode_descriptor(_INFO.size, SendMode.SINGLE, DataType.INFO)
HEALTH_DESCRIPTOR = encode_descriptor(_HEALTH.size, SendMode.SINGLE, DataType.HEALTH)
SAMPLERATE_DESCRIPTOR = encode_descriptor(
    _SAMPLERATE.size, SendMode.SINGLE, DataType.SAMPLERATE
)


def encode_info(info: DeviceInfo) -> bytes:
    """The 20-byte GET_INFO body (send it after ``INFO_DESCRIPTOR``)."""
    if len(info.serial) != SERIAL_LEN:
        raise ValueError(f"DeviceInfo.serial must be {SERIAL_LEN} bytes")
    return _INFO.pack(
        info.model, info.firmware_minor, info.firmware_major, info.hardware, info.serial
    )


def encode_health(health: DeviceHealth) -> bytes:
    """The 3-byte GET_HEALTH body (send it after ``HEALTH_DESCRIPTOR``)."""
    return _HEALTH.pack(health.status, health.error_code)


def encode_samplerate(rate: SampleRate) -> bytes:
    """The 4-byte GET_SAMPLERATE body (send it after ``SAMPLERATE_DESCRIPTOR``)."""
    return _SAMPLERATE.pack(rate.standard_us, rate.express_us)


def encode_samples(start_flag, quality, angle_q6, distance_q2) -> bytes:
    """Standard 5-byte scan samples for per-sample arrays (broadcast to one length).

    ValueError if quality is outside 0..63, angle_q6 outside 0..32767 or distance_q2
    outside 0..65535.
    """
    start, q, angle, dist = np.broadcast_arrays(
        np.asarray(start_flag, dtype=bool),
        np.asarray(quality),
        np.asarray(angle_q6),
        np.asarray(distance_q2),
    )
    for name, values, hi in (("quality", q, 63), ("angle_q6", angle, 0x7FFF),
                             ("distance_q2", dist, 0xFFFF)):
        if values.size and (values.min() < 0 or values.max() > hi):
            raise ValueError(f"scan samples: {name} must be within 0..{hi}")
    start = start.ravel().astype(np.uint8)
    out = np.empty((start.size, SAMPLE_LEN), dtype=np.uint8)
    out[:, 0] = (q.ravel().astype(np.uint8) << 2) | ((start ^ 1) << 1) | start
    angle_word = (angle.ravel().astype(np.uint16) << 1) | 1
    out[:, 1] = angle_word & 0xFF
    out[:, 2] = angle_word >> 8
    dist = dist.ravel().astype(np.uint16)
    out[:, 3] = dist & 0xFF
    out[:, 4] = dist >> 8
    return out.tobytes()


def decode_samples(rows: np.ndarray) -> ScanSamples:
    """A :class:`ScanSamples` from an (n, 5) uint8 array of sample bytes."""
    return ScanSamples(
        start_flag=(rows[:, 0] & 1).astype(bool),
        quality=rows[:, 0] >> 2,
        angle_q6=(rows[:, 1].astype(np.uint16) | rows[:, 2].astype(np.uint16) << 8) >> 1,
        distance_q2=rows[:, 3].astype(np.uint16) | rows[:, 4].astype(np.uint16) << 8,
    )


# --------------------------------------------------------------------------- host parser

# The responses the host parser understands, by their exact descriptor bytes. Matching
# all 7 bytes (not just A5 5A) keeps a scan sample that happens to contain A5 5A from
# being taken for a descriptor.
_KNOWN_DESCRIPTORS = {
    SCAN_DESCRIPTOR: Descriptor(SAMPLE_LEN, SendMode.MULTIPLE, DataType.SCAN),
    INFO_DESCRIPTOR: Descriptor(_INFO.size, SendMode.SINGLE, DataType.INFO),
    HEALTH_DESCRIPTOR: Descriptor(_HEALTH.size, SendMode.SINGLE, DataType.HEALTH),
    SAMPLERATE_DESCRIPTOR: Descriptor(_SAMPLERATE.size, SendMode.SINGLE, DataType.SAMPLERATE),
}


_DESCRIPTOR_PREFIXES = frozenset(
    pattern[:k] for pattern in _KNOWN_DESCRIPTORS for k in range(1, DESCRIPTOR_LEN)
)


def _descriptor_prefix_start(buf: bytearray, pos: int) -> int:
    """Where a tail of ``buf`` that could be an incomplete known descriptor starts
    (``len(buf)`` if none)."""
    for start in range(max(pos, len(buf) - DESCRIPTOR_LEN + 1), len(buf)):
        if buf[start] == SYNC and bytes(buf[start:]) in _DESCRIPTOR_PREFIXES:
            return start
    return len(buf)


def _parse_body(data_type: int, body: bytes):
    if data_type == DataType.INFO:
        return DeviceInfo(*_INFO.unpack(body))
    if data_type == DataType.HEALTH:
        return DeviceHealth(*_HEALTH.unpack(body))
    return SampleRate(*_SAMPLERATE.unpack(body))


def _sample_starts(seg: np.ndarray) -> tuple[np.ndarray, int, int]:
    """Apply the resync rule to ``seg``: (sample start offsets, bytes used, bytes dropped).

    A sample may start at offset i when ((b[i] ^ b[i] >> 1) & 1) == 1 and b[i+1] & 1 == 1;
    an offset that fails drops one byte. Runs of good samples are taken in one step, so
    the per-sample work is NumPy's.
    """
    n_full = len(seg) - (SAMPLE_LEN - 1)  # offsets with a whole sample behind them
    if n_full <= 0:
        return np.empty(0, dtype=np.intp), 0, 0
    b0, b1 = seg[:n_full], seg[1 : n_full + 1]
    valid = (((b0 ^ (b0 >> 1)) & 1) == 1) & ((b1 & 1) == 1)
    runs, i, dropped = [], 0, 0
    while i < n_full:
        aligned = valid[i:n_full:SAMPLE_LEN]
        first_bad = int(np.argmin(aligned)) if not aligned.all() else len(aligned)
        runs.append(np.arange(i, i + SAMPLE_LEN * first_bad, SAMPLE_LEN))
        if first_bad == len(aligned):
            i += SAMPLE_LEN * first_bad
            break
        bad = i + SAMPLE_LEN * first_bad
        later = np.flatnonzero(valid[bad + 1 :])
        i = bad + 1 + int(later[0]) if later.size else n_full
        dropped += i - bad
    return np.concatenate(runs) if runs else np.empty(0, dtype=np.intp), i, dropped


class HostParser:
    """The A1's byte stream -> events, for a host.

    Outside a scan, bytes before a known descriptor are dropped (counted in
    ``dropped_bytes``); a single-mode descriptor is followed by its body event. After a
    SCAN descriptor every 5 bytes are a sample until the next known descriptor or
    :meth:`reset` — call it after sending STOP or RESET so the tail of a scan (or the
    A1's boot banner) is not read as samples.
    """

    def __init__(self) -> None:
        self.dropped_bytes = 0
        self.samples = 0
        self._buf = bytearray()
        self._scanning = False
        self._body: Descriptor | None = None  # waiting for this single response's body

    @property
    def scanning(self) -> bool:
        return self._scanning

    def reset(self) -> None:
        """Forget pending bytes and any scan in progress (not counted as dropped)."""
        self._buf.clear()
        self._scanning = False
        self._body = None

    def feed(self, data: bytes) -> list[HostEvent]:
        """Consume ``data``; return the events it completed, in order."""
        buf = self._buf
        buf += data
        events: list[HostEvent] = []
        pos = 0
        while True:
            if self._body is not None:
                end = pos + self._body.length
                if end > len(buf):
                    break
                events.append(_parse_body(self._body.data_type, bytes(buf[pos:end])))
                self._body = None
                pos = end
                continue
            found = self._find_descriptor(buf, pos)
            if found >= 0:
                limit = found
            else:
                # Hold back a tail that may be the first bytes of a descriptor (even if it
                # could be the end of a sample: that sample just waits for the next feed).
                limit = _descriptor_prefix_start(buf, pos)
            if self._scanning:
                pos = self._take_samples(buf, pos, limit, events)
            else:
                self.dropped_bytes += limit - pos
                pos = limit
            if found < 0:
                break
            if self._scanning:  # a scan's leftovers before the new descriptor
                self.dropped_bytes += found - pos
            descriptor = _KNOWN_DESCRIPTORS[bytes(buf[found : found + DESCRIPTOR_LEN])]
            events.append(descriptor)
            self._scanning = descriptor.mode == SendMode.MULTIPLE
            self._body = None if self._scanning else descriptor
            pos = found + DESCRIPTOR_LEN
        del buf[:pos]
        return events

    @staticmethod
    def _find_descriptor(buf: bytearray, pos: int) -> int:
        """Offset of the first known descriptor at or after ``pos``, or -1."""
        best = -1
        for pattern in _KNOWN_DESCRIPTORS:
            i = buf.find(pattern, pos)
            if i >= 0 and (best < 0 or i < best):
                best = i
        return best

    def _take_samples(
        self, buf: bytearray, pos: int, limit: int, events: list[HostEvent]
    ) -> int:
        """Take the samples in buf[pos:limit]; return where the next sample would start."""
        seg = np.frombuffer(bytes(buf[pos:limit]), dtype=np.uint8)
        starts, used, dropped = _sample_starts(seg)
        self.dropped_bytes += dropped
        if starts.size:
            rows = seg[starts[:, None] + np.arange(SAMPLE_LEN)]
            events.append(decode_samples(rows))
            self.samples += starts.size
        return pos + used


# --------------------------------------------------------------------------- device parser


class DeviceParser:
    """The host's byte stream -> :class:`Request` s, for a device (emulator, A1 model).

    Only A1 commands are returned; a well-formed request for anything else (e.g. the A2
    motor PWM ``A5 F0 02 94 02 C1``) is counted in ``ignored_requests``. Bytes outside a
    request and payload requests with a bad checksum count in ``dropped_bytes``; after a
    bad checksum only the ``A5`` is dropped, so a request hidden behind it is still found.
    """

    def __init__(self) -> None:
        self.dropped_bytes = 0
        self.ignored_requests = 0
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[Request]:
        buf = self._buf
        buf += data
        out: list[Request] = []
        pos = 0
        while True:
            start = buf.find(SYNC, pos)
            if start < 0:
                self.dropped_bytes += len(buf) - pos
                pos = len(buf)
                break
            self.dropped_bytes += start - pos
            pos = start
            if pos + 2 > len(buf):
                break
            cmd = buf[pos + 1]
            if cmd == SYNC:  # "A5 A5": the first one was noise
                self.dropped_bytes += 1
                pos += 1
                continue
            if cmd & 0x80:
                if pos + 3 > len(buf):
                    break
                end = pos + 3 + buf[pos + 2] + 1
                if end > len(buf):
                    break
                if _xor(buf[pos : end - 1]) != buf[end - 1]:
                    self.dropped_bytes += 1
                    pos += 1
                    continue
                req = Request(cmd, bytes(buf[pos + 3 : end - 1]))
            else:
                end = pos + 2
                req = Request(cmd)
            if cmd in A1_COMMANDS:
                out.append(req)
            else:
                self.ignored_requests += 1
            pos = end
        del buf[:pos]
        return out
