"""The A1's wire format (docs/rplidar.md): constants, requests, response types, encoders.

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


QUALITY_MIN = 16
"""Returns of a SCAN-mode quality below this are treated as no return (docs/geometry.md §9):
weak, grazing returns — beyond ≈ 79° from the surface normal at 2 m in the A1 model. Capsule
modes carry no quality (CAPSULE_QUALITY), so nothing is dropped there."""
