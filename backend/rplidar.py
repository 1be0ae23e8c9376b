"""Slamtec RPLIDAR A1 serial protocol (docs/rplidar.md), sans-I/O, both sides.

Host side (`rplidar://`, the firmware model): :func:`request` and the ``*_request`` helpers
build commands, :class:`HostParser` turns the A1's bytes into events — :class:`Descriptor`,
:class:`DeviceInfo`, :class:`DeviceHealth`, :class:`SampleRate`, :class:`LidarConf` and, while
scanning, :class:`ScanSamples` batches (NumPy arrays, one batch per ``feed``) decoded from
standard 5-byte samples, legacy express capsules or ultra capsules alike.

Device side (the emulator, the virtual robot's A1 model): :class:`DeviceParser` turns the
host's bytes into :class:`Request` s; ``encode_*`` build descriptors, response bodies and
5-byte scan samples (vectorised); :class:`CapsuleWriter` builds express capsules.

Wire facts, 115200 8N1, little-endian:
- request ``A5 cmd``; if ``cmd & 0x80``: ``A5 cmd size payload… checksum`` with checksum =
  XOR of every byte before it (A5 included);
- response descriptor ``A5 5A`` + u32 (bits 0-29 length, 30-31 send mode) + data type;
- scan sample (5 bytes): ``b0`` bit0 S (new rotation), bit1 !S, bits 2-7 quality;
  u16 bit0 check bit C (= 1), angle_q6 = value >> 1; u16 distance_q2 (mm * 4; 0 = none);
- express capsules (84 or 132 bytes): sync nibbles 0xA / 0x5 carrying an XOR checksum, a
  start angle, then 32 (legacy) or 96 (ultra) samples whose angles are interpolated up to the
  next capsule's start angle — so a capsule is decoded when the next one arrives.
"""

from __future__ import annotations

import enum
import re
import struct
from dataclasses import dataclass

import numpy as np

SYNC = 0xA5
DESCRIPTOR_SYNC = b"\xa5\x5a"
DESCRIPTOR_LEN = 7
SAMPLE_LEN = 5
SERIAL_LEN = 16
Q6_TURN = 360 * 64


class Command(enum.IntEnum):
    """Request command bytes (``cmd & 0x80`` means the request carries a payload)."""

    STOP = 0x25  # no response; wait >= 1 ms
    RESET = 0x40  # no response; wait >= 2 ms (the A1 then prints a boot banner)
    SCAN = 0x20
    FORCE_SCAN = 0x21
    GET_INFO = 0x50
    GET_HEALTH = 0x52
    GET_SAMPLERATE = 0x59  # firmware 1.17 on
    EXPRESS_SCAN = 0x82  # firmware 1.17 on; payload: working mode u8, flags u16, param u16
    GET_LIDAR_CONF = 0x84  # firmware 1.24 on; payload: conf type u32 [+ scan mode id u16]
    SET_MOTOR_PWM = 0xF0  # accessory-board commands host libraries send; an A1 ignores them
    GET_ACC_BOARD_FLAG = 0xFF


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
        Command.GET_LIDAR_CONF,
    }
)


class SendMode(enum.IntEnum):
    SINGLE = 0  # one response body
    MULTIPLE = 1  # bodies until STOP (scans)


class DataType(enum.IntEnum):
    """Descriptor data type byte (the "answer type" of a scan mode)."""

    INFO = 0x04
    HEALTH = 0x06
    SAMPLERATE = 0x15
    LIDAR_CONF = 0x20
    SCAN = 0x81  # standard 5-byte samples
    EXPRESS_SCAN = 0x82  # legacy express capsules, 84 bytes / 32 samples
    ULTRA_SCAN = 0x84  # ultra (extended) capsules, 132 bytes / 96 samples


class ConfType(enum.IntEnum):
    """GET_LIDAR_CONF entry types."""

    DESIRED_ROT_FREQ = 0x01  # an SDK extension; an A1 has no motor control to report
    SCAN_MODE_COUNT = 0x70  # u16
    SCAN_MODE_US_PER_SAMPLE = 0x71  # (mode id) u32, microseconds q8
    SCAN_MODE_MAX_DISTANCE = 0x74  # (mode id) u32, metres q8
    SCAN_MODE_ANS_TYPE = 0x75  # (mode id) u8, the DataType of its EXPRESS_SCAN answer
    SCAN_MODE_TYPICAL = 0x7C  # u16, the mode id Slamtec recommends
    SCAN_MODE_NAME = 0x7F  # (mode id) NUL-terminated text


class HealthStatus(enum.IntEnum):
    GOOD = 0
    WARNING = 1
    ERROR = 2


# --------------------------------------------------------------------------- requests


def _xor(data) -> int:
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


def express_scan_request(working_mode: int = 0) -> bytes:
    """EXPRESS_SCAN in scan mode ``working_mode`` (0: the legacy express capsules)."""
    return request(Command.EXPRESS_SCAN, struct.pack("<BHH", working_mode, 0, 0))


def lidar_conf_request(conf_type: int, mode: int | None = None, pad_to: int = 0) -> bytes:
    """GET_LIDAR_CONF for ``conf_type`` (and a scan mode id), zero-padded to ``pad_to`` payload
    bytes (some SDK versions send a 36-byte payload, others just what is needed)."""
    payload = struct.pack("<I", conf_type) + (b"" if mode is None else struct.pack("<H", mode))
    return request(Command.GET_LIDAR_CONF, payload.ljust(pad_to, b"\0"))


@dataclass(frozen=True, slots=True)
class Request:
    """A request as the device sees it."""

    cmd: int
    payload: bytes = b""


def parse_lidar_conf_request(payload: bytes) -> tuple[int, int] | None:
    """(conf type, scan mode id) of a GET_LIDAR_CONF payload (mode 0 if it carries none);
    None if it is too short to name a type."""
    if len(payload) < 4:
        return None
    mode = struct.unpack_from("<H", payload, 4)[0] if len(payload) >= 6 else 0
    return struct.unpack_from("<I", payload)[0], mode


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
    def firmware_version(self) -> tuple[int, int]:
        return self.firmware_major, self.firmware_minor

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


@dataclass(frozen=True, slots=True)
class LidarConf:
    """A GET_LIDAR_CONF answer: the entry type asked and its data (empty: not supported)."""

    conf_type: int
    data: bytes

    def integer(self) -> int | None:
        """The data as a little-endian unsigned integer (None if there is none)."""
        return int.from_bytes(self.data, "little") if self.data else None

    def q8(self) -> float | None:
        """The data as an unsigned q8 fixed-point number (µs per sample, max distance)."""
        value = self.integer()
        return None if value is None else value / 256.0

    def text(self) -> str:
        """The data as text, up to its first NUL."""
        return self.data.split(b"\0", 1)[0].decode("ascii", "replace")


@dataclass(frozen=True, slots=True)
class ScanMode:
    """One scan mode a device offers (GET_LIDAR_CONF), or the legacy SCAN / express scans."""

    id: int
    name: str
    us_per_sample: float
    max_distance_m: float
    answer_type: int  # DataType of the scan's descriptor

    @property
    def samples_per_s(self) -> float:
        return 1e6 / self.us_per_sample


@dataclass(frozen=True, eq=False)
class ScanSamples:
    """A batch of scan samples, in arrival order (one array entry per sample), whatever
    format they came in (capsule samples are given SCAN-mode units)."""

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


HostEvent = Descriptor | DeviceInfo | DeviceHealth | SampleRate | LidarConf | ScanSamples

_U32 = struct.Struct("<I")
_INFO = struct.Struct("<BBBB16s")
_HEALTH = struct.Struct("<BH")
_SAMPLERATE = struct.Struct("<HH")
CAPSULE_LEN, CAPSULE_SAMPLES = 84, 32
ULTRA_LEN, ULTRA_SAMPLES = 132, 96
CONF_DATA_MAX = 64  # longest GET_LIDAR_CONF data the host accepts (mode names are short)


def encode_descriptor(length: int, mode: int, data_type: int) -> bytes:
    """``A5 5A`` + u32 (length | mode << 30) + data type."""
    if not 0 <= length < 1 << 30 or not 0 <= mode <= 3 or not 0 <= data_type <= 0xFF:
        raise ValueError(f"descriptor ({length}, {mode}, {data_type}) does not fit")
    return DESCRIPTOR_SYNC + _U32.pack(length | mode << 30) + bytes((data_type,))


SCAN_DESCRIPTOR = encode_descriptor(SAMPLE_LEN, SendMode.MULTIPLE, DataType.SCAN)
EXPRESS_DESCRIPTOR = encode_descriptor(CAPSULE_LEN, SendMode.MULTIPLE, DataType.EXPRESS_SCAN)
ULTRA_DESCRIPTOR = encode_descriptor(ULTRA_LEN, SendMode.MULTIPLE, DataType.ULTRA_SCAN)
INFO_DESCRIPTOR = encode_descriptor(_INFO.size, SendMode.SINGLE, DataType.INFO)
HEALTH_DESCRIPTOR = encode_descriptor(_HEALTH.size, SendMode.SINGLE, DataType.HEALTH)
SAMPLERATE_DESCRIPTOR = encode_descriptor(
    _SAMPLERATE.size, SendMode.SINGLE, DataType.SAMPLERATE
)
SCAN_DESCRIPTORS: dict[int, bytes] = {  # by DataType (an int: descriptors carry the byte)
    DataType.SCAN: SCAN_DESCRIPTOR,
    DataType.EXPRESS_SCAN: EXPRESS_DESCRIPTOR,
    DataType.ULTRA_SCAN: ULTRA_DESCRIPTOR,
}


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


def encode_lidar_conf(conf_type: int, data: bytes = b"") -> bytes:
    """A whole GET_LIDAR_CONF answer: descriptor, the entry type, its data."""
    if len(data) > CONF_DATA_MAX:
        raise ValueError(f"lidar conf data of {len(data)} bytes is longer than {CONF_DATA_MAX}")
    body = _U32.pack(conf_type) + bytes(data)
    return encode_descriptor(len(body), SendMode.SINGLE, DataType.LIDAR_CONF) + body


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


# --------------------------------------------------------------------------- express capsules
#
# Both capsule formats: byte 0 = 0xA0 | checksum low nibble, byte 1 = 0x50 | checksum high
# nibble (checksum = XOR of bytes 2…end), u16 start angle q6 with bit 15 set in the first
# capsule of a scan. Sample k of a capsule lies at start + k/n of the way to the next
# capsule's start angle ("raw" angle, q16 degrees below), minus a per-sample compensation.

CAPSULE_QUALITY = 47  # capsules carry no quality: a return is given this one (as Slamtec's SDK)
QUALITY_MIN = 16
"""Returns of a SCAN-mode quality below this are treated as no return (docs/geometry.md §9):
weak, grazing returns — beyond ≈ 79° from the surface normal at 2 m in the A1 model. Capsule
modes carry no quality (CAPSULE_QUALITY), so nothing is dropped there."""
_ULTRA_INVALID = (-512, 511)  # predicted-distance codes meaning "no return"
# Variable bit-scale coding of ultra capsules' 12-bit distances: (first code, first mm, shift).
_VBS = ((3328, 16384, 4), (1792, 4096, 3), (1280, 2048, 2), (512, 512, 1), (0, 0, 0))
_VBS_CODE_MAX = 4095
_VBS_MM_MAX = 16384 + ((_VBS_CODE_MAX - 3328) << 4)
# The ultra capsules' angle compensation, from the distance (constants as the SDK has them).
_OFFSET_FAR_RAD_Q16 = int(8 * 3.1415926535 * (1 << 16) / 180)
_OFFSET_NEAR_RAD_Q16 = int(7.5 * 3.1415926535 * (1 << 16) / 180.0)


def varbitscale_decode(code) -> tuple[np.ndarray, np.ndarray]:
    """(mm, scale shift) of 12-bit ultra-capsule distance codes."""
    code = np.asarray(code, dtype=np.int64)
    mm = np.zeros(code.shape, np.int64)
    shift = np.zeros(code.shape, np.int64)
    done = np.zeros(code.shape, bool)
    for first_code, first_mm, s in _VBS:
        hit = ~done & (code >= first_code)
        mm = np.where(hit, first_mm + ((code - first_code) << s), mm)
        shift = np.where(hit, s, shift)
        done |= hit
    return mm, shift


def varbitscale_encode(mm) -> np.ndarray:
    """The 12-bit codes nearest to distances in mm (clipped to what the code reaches)."""
    mm = np.clip(np.asarray(mm, dtype=np.int64), 0, _VBS_MM_MAX)
    code = np.zeros(mm.shape, np.int64)
    done = np.zeros(mm.shape, bool)
    for first_code, first_mm, s in _VBS:
        hit = ~done & (mm >= first_mm)
        step = 1 << s
        code = np.where(hit, first_code + (mm - first_mm + step // 2) // step, code)
        done |= hit
    return np.minimum(code, _VBS_CODE_MAX)


def ultra_angle_offset_q16(distance_q2) -> np.ndarray:
    """The angle (q16 degrees) a host subtracts from an ultra capsule sample's interpolated
    angle, as a function of its distance: the A1's optics see near targets at a different
    angle (≈ 1° at 0.2 m, ≈ 7.9° at 12 m). Integer steps as in Slamtec's SDK, to match it."""
    d = np.asarray(distance_q2, dtype=np.int64)
    k2 = 98361 // np.maximum(d, 1)
    rad = np.where(d >= 50 * 4, _OFFSET_FAR_RAD_Q16 - (k2 << 6) - (k2 * k2 * k2) // 98304,
                   _OFFSET_NEAR_RAD_Q16)
    return np.trunc(rad * 180 / 3.14159265).astype(np.int64)


def angle_offset_deg(distance_m) -> np.ndarray:
    """:func:`ultra_angle_offset_q16` in degrees for distances in metres (0 / NaN: none)."""
    d = np.nan_to_num(np.asarray(distance_m, dtype=np.float64), nan=0.0, posinf=0.0)
    return ultra_angle_offset_q16(np.round(np.clip(d, 0, 16.0) * 4000)) / 65536.0


def _capsule_checksum(rows: np.ndarray) -> np.ndarray:
    return np.bitwise_xor.reduce(rows[:, 2:], axis=1)


def _capsules_ok(rows: np.ndarray) -> np.ndarray:
    """Which (n, size) rows are whole capsules: sync nibbles and checksum."""
    got = (rows[:, 0] & 0x0F) | ((rows[:, 1] & 0x0F) << 4)
    return ((rows[:, 0] >> 4) == 0xA) & ((rows[:, 1] >> 4) == 0x5) & (_capsule_checksum(rows) == got)


def _start_q6(rows: np.ndarray) -> np.ndarray:
    return (rows[:, 2].astype(np.int64) | rows[:, 3].astype(np.int64) << 8) & 0x7FFF


def _first_flag(rows: np.ndarray) -> np.ndarray:
    return (rows[:, 3] & 0x80) != 0


def _wrap_q6(angle_q6: np.ndarray) -> np.ndarray:
    return np.where(angle_q6 < 0, angle_q6 + Q6_TURN, np.where(angle_q6 >= Q6_TURN, angle_q6 - Q6_TURN, angle_q6))


def _raw_angles_q16(start: np.ndarray, nxt: np.ndarray, n: int) -> np.ndarray:
    """(m, n) raw angles (q16 degrees) of the samples of capsules with start angles `start`
    followed by capsules starting at `nxt` (q6), as a host interpolates them."""
    diff_q8 = (nxt - start) << 2
    diff_q8 = np.where(start > nxt, diff_q8 + (360 << 8), diff_q8)
    inc_q16 = (diff_q8 << 3) if n == CAPSULE_SAMPLES else (diff_q8 << 3) // 3
    return (start << 10)[:, None] + inc_q16[:, None] * np.arange(n)


def decode_capsules(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(angle_q6, distance_q2) of the samples of legacy capsules rows[:-1] (the last row only
    ends the interpolation), flattened in order."""
    start = _start_q6(rows)
    raw = _raw_angles_q16(start[:-1], start[1:], CAPSULE_SAMPLES)
    cab = rows[:-1, 4:].reshape(-1, 16, 5).astype(np.int64)
    d1 = cab[:, :, 0] | cab[:, :, 1] << 8
    d2 = cab[:, :, 2] | cab[:, :, 3] << 8
    off1 = (cab[:, :, 4] & 0xF) | ((d1 & 3) << 4)
    off2 = (cab[:, :, 4] >> 4) | ((d2 & 3) << 4)
    dist = np.stack((d1 & 0xFFFC, d2 & 0xFFFC), axis=2).reshape(len(raw), -1)
    off = np.stack((off1, off2), axis=2).reshape(len(raw), -1)
    angle = _wrap_q6((raw - (off << 13)) >> 10)
    return angle.ravel(), dist.ravel()


def decode_ultra_capsules(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(angle_q6, distance_q2) of the samples of ultra capsules rows[:-1] (the last row ends
    the interpolation and gives the last cabin's next distance), flattened in order."""
    start = _start_q6(rows)
    raw = _raw_angles_q16(start[:-1], start[1:], ULTRA_SAMPLES)
    b = rows[:, 4:].reshape(len(rows), 32, 4).astype(np.int64)
    word = b[:, :, 0] | b[:, :, 1] << 8 | b[:, :, 2] << 16 | b[:, :, 3] << 24
    code = word & 0xFFF
    code_next = np.concatenate((code[:-1, 1:], code[1:, :1]), axis=1)  # the following cabin's
    word = word[:-1]
    m1, s1 = varbitscale_decode(code[:-1])
    m2, s2 = varbitscale_decode(code_next)
    p1 = ((word >> 12) & 0x3FF) - (((word >> 12) & 0x200) << 1)  # signed 10 bits
    p2 = (word >> 22) - ((word >> 22 & 0x200) << 1)
    borrow = (m1 == 0) & (m2 != 0)  # an empty first sample: predict from the next cabin
    base1, s1 = np.where(borrow, m2, m1), np.where(borrow, s2, s1)
    d1 = np.where(np.isin(p1, _ULTRA_INVALID), 0, base1 + p1 * (1 << s1))
    d2 = np.where(np.isin(p2, _ULTRA_INVALID), 0, m2 + p2 * (1 << s2))
    mm = np.stack((m1, d1, d2), axis=2).reshape(len(raw), -1)
    dist_q2 = np.where((mm > 0) & (mm <= 0xFFFF >> 2), mm << 2, 0)  # garbage → no return
    angle = _wrap_q6((raw - ultra_angle_offset_q16(dist_q2)) >> 10)
    return angle.ravel(), dist_q2.ravel()


class CapsuleWriter:
    """Device side of EXPRESS_SCAN: sample bearings and distances in, capsules out.

    ``data_type`` is ``DataType.EXPRESS_SCAN`` (legacy capsules: 32 samples, 1 mm, a per-sample
    angle compensation dθ of 0…7.875°) or ``DataType.ULTRA_SCAN`` (96 samples, variable-scale
    distances, the compensation left to the host's :func:`ultra_angle_offset_q16`). The
    sensor's raw angle of each sample is its bearing plus that compensation; a capsule goes
    out once the next one's first sample is known (its start angle ends the interpolation).
    """

    def __init__(self, data_type: int):
        if data_type not in (DataType.EXPRESS_SCAN, DataType.ULTRA_SCAN):
            raise ValueError(f"no capsules of type {data_type:#x}")
        self.data_type = data_type
        self.n = CAPSULE_SAMPLES if data_type == DataType.EXPRESS_SCAN else ULTRA_SAMPLES
        self.capsules = 0
        self._bearing = np.zeros(0, np.int64)  # q6
        self._dist = np.zeros(0, np.int64)  # q2

    def add(self, angle_q6, distance_q2) -> bytes:
        """Samples (bearing q6, distance q2) in; the capsules they complete out."""
        self._bearing = np.concatenate((self._bearing, np.asarray(angle_q6, np.int64)))
        self._dist = np.concatenate((self._dist, np.asarray(distance_q2, np.int64)))
        n = self.n
        k = (len(self._bearing) - 1) // n  # capsules whose successor's first sample is known
        if k <= 0:
            return b""
        take = np.arange(k)[:, None] * n + np.arange(n + 1)  # each with the next one's first
        rows = self._capsules(self._bearing[take], self._dist[take])
        self._bearing, self._dist = self._bearing[k * n :], self._dist[k * n :]
        return rows.tobytes()

    def _capsules(self, bearing: np.ndarray, dist_q2: np.ndarray) -> np.ndarray:
        """(k, size) capsule bytes from (k, n + 1) samples (the last of a row: the next one's first)."""
        mm = np.clip((dist_q2 + 2) >> 2, 0, 0x3FFF)
        ends = mm[:, [0, -1]]
        ultra = self.data_type == DataType.ULTRA_SCAN
        if ultra:  # the host compensates with the distance it decodes
            ends = varbitscale_decode(varbitscale_encode(ends))[0]
        raw_ends = (bearing[:, [0, -1]] << 10) + ultra_angle_offset_q16(ends << 2)
        start = ((raw_ends + 512) >> 10) % Q6_TURN
        if ultra:
            body = self._ultra_body(mm).view(np.uint8).reshape(len(mm), -1)
        else:
            raw = _raw_angles_q16(start[:, 0], start[:, 1], self.n)
            body = self._legacy_body(raw, bearing[:, :-1], mm[:, :-1])
        word = start[:, 0].copy()
        if self.capsules == 0:
            word[0] |= 0x8000  # the first capsule of the scan
        self.capsules += len(mm)
        rows = np.empty((len(mm), 4 + body.shape[1]), np.uint8)
        rows[:, 2], rows[:, 3], rows[:, 4:] = word & 0xFF, word >> 8, body
        cs = _capsule_checksum(rows)
        rows[:, 0], rows[:, 1] = 0xA0 | (cs & 0xF), 0x50 | (cs >> 4)
        return rows

    @staticmethod
    def _legacy_body(raw_q16: np.ndarray, bearing_q6: np.ndarray, mm: np.ndarray) -> np.ndarray:
        lag = (raw_q16 - (bearing_q6 << 10) + (180 << 16)) % (360 << 16) - (180 << 16)
        off = np.clip((lag + 4096) >> 13, 0, 63)  # dθ in q3, 0…7.875° as the SDK reads it
        word = (mm << 2) | (off >> 4)
        d1, d2, o1, o2 = word[:, 0::2], word[:, 1::2], off[:, 0::2], off[:, 1::2]
        cab = np.stack((d1 & 0xFF, d1 >> 8, d2 & 0xFF, d2 >> 8, (o1 & 0xF) | (o2 & 0xF) << 4), axis=2)
        return cab.reshape(len(mm), -1).astype(np.uint8)

    @staticmethod
    def _ultra_body(mm: np.ndarray) -> np.ndarray:
        code = varbitscale_encode(mm[:, 0::3])  # 33 a row: its cabins' and the next one's first
        m, s = varbitscale_decode(code)
        m1, s1, m2, s2 = m[:, :-1], s[:, :-1], m[:, 1:], s[:, 1:]
        borrow = (m1 == 0) & (m2 != 0)
        base1, s1 = np.where(borrow, m2, m1), np.where(borrow, s2, s1)

        def predict(target, base, shift):
            step = 1 << shift
            p = np.floor_divide(target - base + step // 2, step)
            ok = (target > 0) & (p >= -511) & (p <= 510) & (base + p * step > 0)
            return np.where(ok, p, -512) & 0x3FF

        word = code[:, :-1] | predict(mm[:, 1:-1:3], base1, s1) << 12 | predict(mm[:, 2::3], m2, s2) << 22
        return np.ascontiguousarray(word.astype("<u4"))


# --------------------------------------------------------------------------- host parser

_SINGLE_BODIES = {
    (_INFO.size, DataType.INFO),
    (_HEALTH.size, DataType.HEALTH),
    (_SAMPLERATE.size, DataType.SAMPLERATE),
}
_KNOWN_DESCRIPTORS = {
    SCAN_DESCRIPTOR: Descriptor(SAMPLE_LEN, SendMode.MULTIPLE, DataType.SCAN),
    EXPRESS_DESCRIPTOR: Descriptor(CAPSULE_LEN, SendMode.MULTIPLE, DataType.EXPRESS_SCAN),
    ULTRA_DESCRIPTOR: Descriptor(ULTRA_LEN, SendMode.MULTIPLE, DataType.ULTRA_SCAN),
    **{encode_descriptor(n, SendMode.SINGLE, t): Descriptor(n, SendMode.SINGLE, t) for n, t in _SINGLE_BODIES},
    **{encode_descriptor(4 + n, SendMode.SINGLE, DataType.LIDAR_CONF):
       Descriptor(4 + n, SendMode.SINGLE, DataType.LIDAR_CONF) for n in range(CONF_DATA_MAX + 1)},
}
# The responses the host parser understands, by their exact descriptor bytes: matching all 7
# bytes (not just A5 5A) keeps scan data that happens to contain A5 5A from being taken for one.
_DESCRIPTOR_PREFIXES = frozenset(
    pattern[:k] for pattern in _KNOWN_DESCRIPTORS for k in range(1, DESCRIPTOR_LEN)
)
# keyed by HostParser._scan (int | None; only capsule scans are looked up)
_CAPSULE_SIZE: dict[int | None, int] = {DataType.EXPRESS_SCAN: CAPSULE_LEN, DataType.ULTRA_SCAN: ULTRA_LEN}
_WRAP_Q6 = 180 * 64  # an angle falling back by more than this starts a new rotation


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
    if data_type == DataType.LIDAR_CONF:
        return LidarConf(_U32.unpack_from(body)[0], body[4:])
    return SampleRate(*_SAMPLERATE.unpack(body))


def _sample_starts(seg: np.ndarray) -> tuple[np.ndarray, int, int]:
    """Apply the resync rule to ``seg``: (sample start offsets, bytes used, bytes dropped).

    A sample may start at offset i when ((b[i] ^ b[i] >> 1) & 1) == 1, b[i+1] & 1 == 1 and
    its angle is below 360° (b[i+2] < 0xB4); an offset that fails drops one byte. Runs of
    good samples are taken in one step, so the per-sample work is NumPy's.
    """
    n_full = len(seg) - (SAMPLE_LEN - 1)  # offsets with a whole sample behind them
    if n_full <= 0:
        return np.empty(0, dtype=np.intp), 0, 0
    b0, b1, b2 = seg[:n_full], seg[1 : n_full + 1], seg[2 : n_full + 2]
    valid = (((b0 ^ (b0 >> 1)) & 1) == 1) & ((b1 & 1) == 1) & (b2 < (Q6_TURN << 1) >> 8)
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


def _capsule_runs(seg: np.ndarray, size: int) -> tuple[list[tuple[int, int]], int, int]:
    """The runs of whole capsules in ``seg``: ([(offset, count)], bytes used, bytes dropped).

    Capsules follow each other; after a bad one the next offset whose sync nibbles and
    checksum pass is taken. A tail that may still become a capsule is left unused.
    """
    runs, i, dropped = [], 0, 0
    while len(seg) - i >= size:
        m = (len(seg) - i) // size
        ok = _capsules_ok(seg[i : i + m * size].reshape(m, size))
        good = int(np.argmin(ok)) if not ok.all() else m
        if good:
            runs.append((i, good))
            i += good * size
        if good == m:
            break
        bad, j = i, i + 1
        heads = np.flatnonzero((seg[i + 1 :] >> 4) == 0xA) + i + 1
        for j in heads.tolist():
            if j + size > len(seg):
                break  # may be a capsule still arriving
            if (seg[j + 1] >> 4) == 0x5 and _capsules_ok(seg[j : j + size][None])[0]:
                break
        else:
            j = len(seg)
        dropped += j - bad
        i = j
    return runs, i, dropped


# The SCAN-mode fast path (HostParser._fast_scan): a feed that is a run of whole, valid 5-byte
# samples after any leftover — what a serial read delivers nearly always — is checked and
# decoded with bytes methods and one structured frombuffer, a handful of C calls whatever its
# size, instead of the resync rule's dozen NumPy passes (see _sample_starts for the rule).
def _byte_set(test) -> bytes:
    return bytes(b for b in range(256) if test(b))


_OK_BYTE0 = _byte_set(lambda b: ((b ^ (b >> 1)) & 1) == 1)  # start flag ≠ its inverse
_OK_BYTE1 = _byte_set(lambda b: b & 1 == 1)  # the check bit
_OK_BYTE2 = _byte_set(lambda b: b < (Q6_TURN << 1) >> 8)  # angle below 360°
_START_OF = bytes(b & 1 for b in range(256))
_QUALITY_OF = bytes(b >> 2 for b in range(256))


def _byte_class(allowed: bytes) -> bytes:
    return b"[" + b"".join(re.escape(bytes([b])) for b in allowed) + b"]"


# whole samples, each passing the three checks: one C-level match for a whole run
_VALID_RUN = re.compile(
    b"(?:" + _byte_class(_OK_BYTE0) + _byte_class(_OK_BYTE1) + _byte_class(_OK_BYTE2) + b"..)*", re.DOTALL
)


_SHIFT_RIGHT = bytes(b >> 1 for b in range(256))
_BIT0_TO_BIT7 = bytes((b & 1) << 7 for b in range(256))


def _aligned_samples(run: bytes) -> ScanSamples | None:
    """The samples of ``run`` (whole 5-byte samples) if every one passes the resync rule's
    checks, else None (then the caller takes the general path).

    C-level byte operations only, no NumPy arithmetic: dropping byte 0 of every sample
    leaves (angle word, distance) as little-endian u16 pairs; the angle word's bytes are
    replaced by q6 = word >> 1 (its low byte takes bit 0 of the high byte: one big-integer
    OR), and flags and qualities come from translate tables."""
    if _VALID_RUN.fullmatch(run) is None:
        return None
    n = len(run) // SAMPLE_LEN
    flags, hi = run[0::SAMPLE_LEN], run[2::SAMPLE_LEN]
    words = bytearray(run)
    del words[0::SAMPLE_LEN]
    low = int.from_bytes(run[1::SAMPLE_LEN].translate(_SHIFT_RIGHT), "little")
    low |= int.from_bytes(hi.translate(_BIT0_TO_BIT7), "little")
    words[0::4] = low.to_bytes(n, "little")
    words[1::4] = hi.translate(_SHIFT_RIGHT)
    pairs = np.frombuffer(words, "<u2")
    batch = object.__new__(ScanSamples)  # the frozen dataclass's __init__ costs more than the rest
    batch.__dict__.update(
        start_flag=np.frombuffer(bytearray(flags.translate(_START_OF)), np.bool_),
        quality=np.frombuffer(bytearray(flags.translate(_QUALITY_OF)), np.uint8),
        angle_q6=pairs[0::2],
        distance_q2=pairs[1::2],
    )
    return batch


class HostParser:
    """The A1's byte stream -> events, for a host.

    Outside a scan, bytes before a known descriptor are dropped (counted in
    ``dropped_bytes``); a single-mode descriptor is followed by its body event. After a
    scan descriptor (SCAN, legacy express or ultra capsules) the bytes are that scan's until
    the next known descriptor or :meth:`reset` — call it after sending STOP or RESET so the
    tail of a scan (or the A1's boot banner) is not read as samples. Bytes that fail the
    format's checks are dropped and counted; a capsule lost that way takes the samples of
    the one before it along (they cannot be placed without it).
    """

    def __init__(self) -> None:
        self.dropped_bytes = 0
        self.samples = 0
        self._buf = bytearray()
        self._scan: int | None = None  # DataType of the scan in progress
        self._body: Descriptor | None = None  # waiting for this single response's body
        self._prev_capsule: np.ndarray | None = None
        self._last_angle: int | None = None

    @property
    def scanning(self) -> bool:
        return self._scan is not None

    @property
    def scan_type(self) -> int | None:
        """The DataType of the scan in progress (None outside a scan)."""
        return self._scan

    def reset(self) -> None:
        """Forget pending bytes and any scan in progress (not counted as dropped)."""
        self._buf.clear()
        self._begin(None)
        self._body = None

    def _begin(self, scan: int | None) -> None:
        self._scan = scan
        self._prev_capsule = None
        self._last_angle = None

    def feed(self, data: bytes) -> list[HostEvent]:
        """Consume ``data``; return the events it completed, in order."""
        buf = self._buf
        buf += data
        if self._scan == DataType.SCAN and self._body is None:
            fast = self._fast_scan(buf)
            if fast is not None:
                return fast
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
            if self._scan is not None:
                pos = self._take_scan(buf, pos, limit, events)
            else:
                self.dropped_bytes += limit - pos
                pos = limit
            if found < 0:
                break
            if self._scan is not None:  # a scan's leftovers before the new descriptor
                self.dropped_bytes += found - pos
            descriptor = _KNOWN_DESCRIPTORS[bytes(buf[found : found + DESCRIPTOR_LEN])]
            events.append(descriptor)
            multiple = descriptor.mode == SendMode.MULTIPLE
            self._begin(descriptor.data_type if multiple else None)
            self._body = None if multiple else descriptor
            pos = found + DESCRIPTOR_LEN
        del buf[:pos]
        return events

    def _fast_scan(self, buf: bytearray) -> list[HostEvent] | None:
        """A SCAN feed of whole valid samples and no descriptor (whole or a possible start of
        one in the tail): the same events and state as the general path, or None to take it."""
        if buf.find(SYNC) >= 0 and (  # no A5 at all: the usual case, one search
            DESCRIPTOR_SYNC in buf or buf.find(SYNC, max(0, len(buf) - (DESCRIPTOR_LEN - 1))) >= 0
        ):
            return None
        whole = len(buf) - len(buf) % SAMPLE_LEN
        if not whole:
            return []
        batch = _aligned_samples(bytes(buf[:whole]))
        if batch is None:
            return None
        del buf[:whole]
        self.samples += len(batch)
        return [batch]

    @staticmethod
    def _find_descriptor(buf: bytearray, pos: int) -> int:
        """Offset of the first known descriptor at or after ``pos``, or -1."""
        i = buf.find(DESCRIPTOR_SYNC, pos)
        while i >= 0:
            if bytes(buf[i : i + DESCRIPTOR_LEN]) in _KNOWN_DESCRIPTORS:
                return i
            i = buf.find(DESCRIPTOR_SYNC, i + 1)
        return -1

    def _take_scan(self, buf: bytearray, pos: int, limit: int, events: list[HostEvent]) -> int:
        """Take the scan data in buf[pos:limit]; return where the unused rest starts."""
        seg = np.frombuffer(bytes(buf[pos:limit]), dtype=np.uint8)
        if self._scan == DataType.SCAN:
            starts, used, dropped = _sample_starts(seg)
            self.dropped_bytes += dropped
            if starts.size:
                batch = decode_samples(seg[starts[:, None] + np.arange(SAMPLE_LEN)])
                events.append(batch)
                self.samples += len(batch)
            return pos + used
        size = _CAPSULE_SIZE[self._scan]
        runs, used, dropped = _capsule_runs(seg, size)
        self.dropped_bytes += dropped
        angles, dists, offset = [], [], 0
        for start, count in runs:
            if start != offset:  # bytes were lost before this run: its predecessor is unusable
                self._prev_capsule = None
            offset = start + count * size
            rows = seg[start:offset].reshape(count, size)
            if self._prev_capsule is not None:
                rows = np.concatenate((self._prev_capsule[None], rows))
            self._prev_capsule = rows[-1].copy()
            if len(rows) < 2:
                continue
            decode = decode_capsules if size == CAPSULE_LEN else decode_ultra_capsules
            a, d = decode(rows)
            keep = np.repeat(~_first_flag(rows[1:]), len(a) // (len(rows) - 1))
            angles.append(a[keep])
            dists.append(d[keep])
        if offset != used:  # bytes dropped after the last whole capsule
            self._prev_capsule = None
        if angles:
            self._emit_capsule_samples(np.concatenate(angles), np.concatenate(dists), events)
        return pos + used

    def _emit_capsule_samples(self, angle: np.ndarray, dist: np.ndarray, events: list) -> None:
        if not angle.size:
            return
        prev = np.concatenate(([angle[0] if self._last_angle is None else self._last_angle], angle[:-1]))
        self._last_angle = int(angle[-1])
        events.append(ScanSamples(
            start_flag=angle < prev - _WRAP_Q6,
            quality=np.where(dist > 0, CAPSULE_QUALITY, 0).astype(np.uint8),
            angle_q6=angle.astype(np.uint16),
            distance_q2=dist.astype(np.uint16),
        ))
        self.samples += angle.size


# --------------------------------------------------------------------------- device parser


class DeviceParser:
    """The host's byte stream -> :class:`Request` s, for a device (emulator, A1 model).

    Only A1 commands are returned; a well-formed request for anything else (e.g. the
    accessory-board motor PWM ``A5 F0 02 94 02 C1``) is counted in ``ignored_requests``. Bytes
    outside a request and payload requests with a bad checksum count in ``dropped_bytes``;
    after a bad checksum only the ``A5`` is dropped, so a request hidden behind it is found.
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
