"""mirrorscan wire protocol v1, sans-I/O (the contract is docs/protocol.md).

Bytes in, messages out (:class:`Decoder`); messages in, bytes out (:func:`encode`,
:class:`Encoder`). Nothing here does I/O, keeps time or imports Qt, so the same core serves
a link thread, a simulator, a test or a log replayer.

Frame (little-endian)::

    4D 53 | ver_flags | type | seq | len | [counter u32] | payload | [tag 16] | crc u16

``crc`` is CRC-16/MCRF4XX over ``ver_flags`` … the byte before it. The ``[…]`` parts exist
only when the SECURE flag is set; this module parses that framing and hands the sealed part
to a pluggable ``open_secure`` hook (see :class:`Decoder`), so authenticated encryption can
be added without touching the framing.

Samples travel packed (3 bytes each, u24 LE: bits 0-13 distance in mm, bits 14-23 offset
from ``beta_start_q6`` in 1/8 degree), and stay packed in :class:`ScanSlice` /
:class:`PlanarScan` so messages are hashable and a whole slice unpacks with one
``np.frombuffer``.
"""

from __future__ import annotations

import binascii
import dataclasses
import enum
import struct
from dataclasses import dataclass
from typing import Any, Callable, ClassVar, Union

import numpy as np

# --------------------------------------------------------------------------- framing

MAGIC = b"MS"  # 0x4D 0x53
VERSION = 1
HEADER_LEN = 6  # magic, ver_flags, type, seq, len
COUNTER_LEN = 4
TAG_LEN = 16
CRC_LEN = 2
MAX_PAYLOAD = 255
PLAIN_OVERHEAD = HEADER_LEN + CRC_LEN  # 8
SECURE_OVERHEAD = HEADER_LEN + COUNTER_LEN + TAG_LEN + CRC_LEN  # 28
MAX_FRAME_LEN = SECURE_OVERHEAD + MAX_PAYLOAD  # 283: the most garbage can make us wait for

FLAG_SECURE = 0x01
FLAGS_RESERVED = 0x0E  # bits 1-3 of ver_flags must be 0 in version 1


class MsgType(enum.IntEnum):
    """Message type byte. Robot -> gateway 0x01-0x3F, gateway -> robot 0x40-0x7F."""

    HEARTBEAT = 0x01
    SCAN_SLICE = 0x10
    PLANAR_SCAN = 0x11
    CONFIG_APPLIED = 0x20
    TELEMETRY = 0x21
    ODOMETRY = 0x22
    LINK_SECURITY = 0x23
    ERROR = 0x2E
    CONFIG_SET = 0x40
    DRIVE = 0x41
    ESTOP = 0x42
    REQUEST = 0x43
    PAIR = 0x44  # only on the robot's USB serial (its UART RX), never on the radio link


class State(enum.IntFlag):
    """Robot ``state`` bits of HEARTBEAT and TELEMETRY (the gateway sends 0)."""

    ESTOP_LATCHED = 0x01
    MOTORS_ENABLED = 0x02  # a fresh DRIVE is in force
    LINK_LOST = 0x04  # no good frame from the gateway for 1000 ms
    SWEEPING = 0x08


class SliceFlag(enum.IntFlag):
    """``ScanSlice.flags``."""

    FIRST_OF_SWEEP = 0x01
    MORE_PARTS = 0x02  # more parts of this rotation's window follow


class PlanarFlag(enum.IntFlag):
    """``PlanarScan.flags``."""

    LAST_CHUNK = 0x01


class ErrorCode(enum.IntEnum):
    """``Error.code``; the meaning of ``detail`` is given per code."""

    BAD_FRAME = 1  # detail: count so far
    UNKNOWN_TYPE = 2  # detail: the type
    BAD_LENGTH = 3  # detail: the type
    LIDAR_TIMEOUT = 4
    LIDAR_HEALTH = 5  # detail: the A1's error code
    CONFIG_REJECTED = 6
    DRIVE_TIMEOUT = 7  # motors stopped: no DRIVE for 500 ms
    RESET = 8  # robot booted; detail: MCUSR


class ScanOrder(enum.IntEnum):
    """``ScanConfig.order``: the order the mirror visits its positions."""

    LINEAR = 0
    BACK_AND_FORTH = 1
    INTERLACED = 2


class DriveMode(enum.IntEnum):
    """``Drive.mode``: who commands (informative for the robot's log/LEDs)."""

    IDLE = 0
    AUTO = 1
    MANUAL = 2


SAMPLE_LEN = 3
SCAN_SLICE_MAX_SAMPLES = 81  # 10 + 3 * 81 = 253 <= 255
PLANAR_SCAN_MAX_SAMPLES = 83  # 6 + 3 * 83 = 255
DISTANCE_MAX_MM = 0x3FFF  # 14 bits
OFFSET_MAX_Q3 = 0x3FF  # 10 bits of 1/8 degree: 127.875 degrees
Q6_PER_Q3 = 8  # 1/8 degree = 8/64 degree

# --------------------------------------------------------------------------- CRC

# CRC-16/MCRF4XX is the bit-reflected twin of CRC-16/XMODEM (same poly 0x1021), which the
# stdlib computes in C as binascii.crc_hqx. Reflecting the input bytes and the register
# turns one into the other, so the per-byte work stays in C (bytes.translate, crc_hqx).
_REVERSE8 = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


def _reverse16(x: int) -> int:
    return (_REVERSE8[x & 0xFF] << 8) | _REVERSE8[x >> 8]


_crc_hqx = binascii.crc_hqx


def crc16_mcrf4xx(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX of ``data``, continuing from ``crc`` (0xFFFF to start).

    Equal to avr-libc's ``_crc_ccitt_update`` folded over the bytes from 0xFFFF;
    ``crc16_mcrf4xx(b"123456789") == 0x6F91``.
    """
    return _reverse16(binascii.crc_hqx(data.translate(_REVERSE8), _reverse16(crc)))


# --------------------------------------------------------------------------- samples


def pack_samples(distance_mm, offset_q3) -> bytes:
    """Pack per-sample distances (mm) and beta offsets (1/8 degree) into 3-byte samples.

    Raises ValueError when the arrays differ in length or a value does not fit its bits.
    """
    distance = np.asarray(distance_mm).ravel()
    offset = np.asarray(offset_q3).ravel()
    if distance.shape != offset.shape:
        raise ValueError(
            f"samples: {distance.size} distances but {offset.size} offsets"
        )
    if distance.size == 0:
        return b""
    if distance.min() < 0 or distance.max() > DISTANCE_MAX_MM:
        raise ValueError(f"samples: distance_mm must be within 0..{DISTANCE_MAX_MM}")
    if offset.min() < 0 or offset.max() > OFFSET_MAX_Q3:
        raise ValueError(f"samples: offset_q3 must be within 0..{OFFSET_MAX_Q3}")
    word = distance.astype(np.uint32) | (offset.astype(np.uint32) << 14)
    # Little-endian u32 with the top byte cut off is exactly the u24 LE layout.
    return word.astype("<u4").view(np.uint8).reshape(-1, 4)[:, :3].tobytes()


def unpack_samples(samples: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Unpack 3-byte samples into ``(distance_mm, offset_q3)``, both uint16 arrays."""
    if len(samples) % SAMPLE_LEN:
        raise ValueError(f"samples: {len(samples)} bytes is not a multiple of 3")
    raw = np.frombuffer(samples, dtype=np.uint8).reshape(-1, 3).astype(np.uint32)
    word = raw[:, 0] | (raw[:, 1] << 8) | (raw[:, 2] << 16)
    return (word & DISTANCE_MAX_MM).astype(np.uint16), (word >> 14).astype(np.uint16)


def _samples_from_beta(beta_q6, distance_mm, max_samples: int) -> tuple[int, bytes]:
    """(beta_start_q6, packed samples) for absolute betas; offsets rounded to 1/8 degree."""
    beta = np.asarray(beta_q6, dtype=np.int64).ravel()
    distance = np.asarray(distance_mm).ravel()
    if beta.size > max_samples:
        raise ValueError(f"samples: {beta.size} samples, at most {max_samples} fit")
    if beta.size == 0:
        return 0, b""
    beta_start = int(beta[0])
    offset = (beta - beta_start + Q6_PER_Q3 // 2) // Q6_PER_Q3
    if offset.min() < 0:
        raise ValueError("samples: beta must not fall below the first sample's beta")
    if offset.max() > OFFSET_MAX_Q3:
        raise ValueError(
            "samples: beta span exceeds 127.875 degrees "
            f"({(int(beta.max()) - beta_start) / 64:.3f} degrees)"
        )
    return beta_start, pack_samples(distance, offset)


# --------------------------------------------------------------------------- messages

_INT_RANGES = {
    "B": (0, 0xFF),
    "H": (0, 0xFFFF),
    "I": (0, 0xFFFFFFFF),
    "h": (-0x8000, 0x7FFF),
    "i": (-0x80000000, 0x7FFFFFFF),
}


def _check_ints(obj: Any, codes: str, names: tuple[str, ...]) -> tuple[int, ...]:
    """The named integer fields of ``obj``, each checked against its struct code's range."""
    values = []
    for name, code in zip(names, codes):
        value = getattr(obj, name)
        lo, hi = _INT_RANGES[code]
        if not isinstance(value, (int, np.integer)):  # bool is fine: True -> 1
            raise ValueError(f"{type(obj).__name__}.{name} must be an int, got {value!r}")
        if not lo <= value <= hi:
            raise ValueError(f"{type(obj).__name__}.{name} = {value} is outside {lo}..{hi}")
        values.append(int(value))
    return tuple(values)


def _int_fields(cls) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


class _Fixed:
    """Mixin for messages whose payload is one fixed struct of integer fields."""

    __slots__ = ()
    TYPE: ClassVar[int]
    _STRUCT: ClassVar[struct.Struct]
    _NAMES: ClassVar[tuple[str, ...]]

    def payload(self) -> bytes:
        """The payload bytes; ValueError if a field is out of range."""
        codes = self._STRUCT.format.lstrip("<")
        return self._STRUCT.pack(*_check_ints(self, codes, self._NAMES))

    @classmethod
    def parse(cls, payload: bytes):
        """The message in ``payload``, or None if the length does not fit the type."""
        if len(payload) != cls._STRUCT.size:
            return None
        return cls(*cls._STRUCT.unpack(payload))


def _fixed(fmt: str):
    """Class decorator: attach the payload struct and field order to a ``_Fixed`` message."""

    def wrap(cls):
        cls._STRUCT = struct.Struct(fmt)
        cls._NAMES = _int_fields(cls)
        assert len(cls._NAMES) == len(fmt) - 1, cls
        return cls

    return wrap


@_fixed("<hhhhHHBB")
@dataclass(frozen=True, slots=True)
class ScanConfig(_Fixed):
    """The 14-byte config block of CONFIG_SET / CONFIG_APPLIED. Angles in centidegrees."""

    beta_min_cdeg: int
    beta_max_cdeg: int
    alpha_min_cdeg: int
    alpha_max_cdeg: int
    alpha_step_cdeg: int
    settle_ms: int
    order: int
    planar_every: int

    DEFAULT: ClassVar["ScanConfig"]  # the robot's boot defaults, set below
    FIELD_NAMES: ClassVar[tuple[str, ...]]  # block order = bit order of ``clamped``


ScanConfig.DEFAULT = ScanConfig(
    beta_min_cdeg=-2000,
    beta_max_cdeg=2000,
    alpha_min_cdeg=0,
    alpha_max_cdeg=2000,
    alpha_step_cdeg=100,
    settle_ms=20,
    order=ScanOrder.INTERLACED,
    planar_every=1,
)
ScanConfig.FIELD_NAMES = ScanConfig._NAMES
CONFIG_BLOCK_LEN = ScanConfig._STRUCT.size  # 14


@_fixed("<IB")
@dataclass(frozen=True, slots=True)
class Heartbeat(_Fixed):
    """0x01, both ways, every 200 ms. ``state``: :class:`State` bits (gateway: 0)."""

    TYPE: ClassVar[int] = MsgType.HEARTBEAT
    time_ms: int
    state: int = 0


@_fixed("<IHHHHHHHhhB")
@dataclass(frozen=True, slots=True)
class Telemetry(_Fixed):
    """0x21, robot -> gateway, every 500 ms."""

    TYPE: ClassVar[int] = MsgType.TELEMETRY
    uptime_ms: int
    battery_mv: int
    loop_us_max: int
    rotations: int
    lidar_bytes_lost: int
    lidar_resyncs: int
    rx_ok: int
    rx_bad: int
    motor_left: int
    motor_right: int
    state: int


@_fixed("<Iiih")
@dataclass(frozen=True, slots=True)
class Odometry(_Fixed):
    """0x22, robot -> gateway, every 100 ms where the robot has it."""

    TYPE: ClassVar[int] = MsgType.ODOMETRY
    time_ms: int
    x_mm: int
    y_mm: int
    heading_mrad: int  # wrapped into +-pi


@_fixed("<BH")
@dataclass(frozen=True, slots=True)
class Error(_Fixed):
    """0x2E, both ways. ``code``: :class:`ErrorCode`."""

    TYPE: ClassVar[int] = MsgType.ERROR
    code: int
    detail: int = 0


@_fixed("<hhB")
@dataclass(frozen=True, slots=True)
class Drive(_Fixed):
    """0x41, gateway -> robot; in force for 500 ms. ``mode``: :class:`DriveMode`."""

    TYPE: ClassVar[int] = MsgType.DRIVE
    speed_mm_s: int  # forward +
    turn_mrad_s: int  # counter-clockwise +
    mode: int = DriveMode.IDLE


@_fixed("<B")
@dataclass(frozen=True, slots=True)
class EStop(_Fixed):
    """0x42, gateway -> robot: ``engage`` 1 latches the e-stop, 0 releases it."""

    TYPE: ClassVar[int] = MsgType.ESTOP
    engage: int


@_fixed("<B")
@dataclass(frozen=True, slots=True)
class Request(_Fixed):
    """0x43, gateway -> robot: ``what`` = a robot -> gateway type to send now."""

    TYPE: ClassVar[int] = MsgType.REQUEST
    what: int


@_fixed("<BIHHHHH")
@dataclass(frozen=True, slots=True)
class LinkSecurity(_Fixed):
    """0x23, robot -> gateway, with each TELEMETRY of a keyed robot: its epoch (boot
    counter) and the downlink frames it accepted and refused, by reason."""

    TYPE: ClassVar[int] = MsgType.LINK_SECURITY
    keyed: int
    epoch: int
    accepted: int
    bad_tag: int
    replayed: int
    too_old: int
    unsecured: int


@dataclass(frozen=True, slots=True)
class Pair:
    """0x44, terminal -> robot over USB only: store ``key`` (32 bytes; all zero: forget
    the key). The firmware accepts it on its UART RX in the first 5 s after boot."""

    TYPE: ClassVar[int] = MsgType.PAIR
    key: bytes

    def payload(self) -> bytes:
        if len(self.key) != 32:
            raise ValueError(f"Pair.key must be 32 bytes, got {len(self.key)}")
        return bytes(self.key)

    @classmethod
    def parse(cls, payload: bytes):
        return cls(bytes(payload)) if len(payload) == 32 else None


def _check_config(owner: Any) -> bytes:
    config = owner.config
    if not isinstance(config, ScanConfig):
        raise ValueError(f"{type(owner).__name__}.config must be a ScanConfig")
    return config.payload()


@dataclass(frozen=True, slots=True)
class ConfigSet:
    """0x40, gateway -> robot: ``config_id`` (echoed back) + the config block."""

    TYPE: ClassVar[int] = MsgType.CONFIG_SET
    config_id: int
    config: ScanConfig

    def payload(self) -> bytes:
        (config_id,) = _check_ints(self, "B", ("config_id",))
        return bytes((config_id,)) + _check_config(self)

    @classmethod
    def parse(cls, payload: bytes):
        if len(payload) != 1 + CONFIG_BLOCK_LEN:
            return None
        return cls(payload[0], ScanConfig.parse(payload[1:]))


@dataclass(frozen=True, slots=True)
class ConfigApplied:
    """0x20, robot -> gateway: the values the robot actually applied.

    ``clamped`` has bit i set where field i of the block (``ScanConfig.FIELD_NAMES``
    order) differs from the requested value.
    """

    TYPE: ClassVar[int] = MsgType.CONFIG_APPLIED
    config_id: int
    config: ScanConfig
    clamped: int = 0

    def payload(self) -> bytes:
        config_id, clamped = _check_ints(self, "BB", ("config_id", "clamped"))
        return bytes((config_id,)) + _check_config(self) + bytes((clamped,))

    @classmethod
    def parse(cls, payload: bytes):
        if len(payload) != 2 + CONFIG_BLOCK_LEN:
            return None
        return cls(payload[0], ScanConfig.parse(payload[1:-1]), payload[-1])

    def clamped_fields(self) -> list[str]:
        """Names of the config fields the robot changed."""
        return [n for i, n in enumerate(ScanConfig.FIELD_NAMES) if self.clamped >> i & 1]


class _Sampled:
    """Mixin for messages made of a fixed header and packed samples."""

    __slots__ = ()

    TYPE: ClassVar[int]
    MAX_SAMPLES: ClassVar[int]
    _HEADER: ClassVar[struct.Struct]
    _NAMES: ClassVar[tuple[str, ...]]  # the header fields, in wire order
    samples: bytes
    beta_start_q6: int

    def payload(self) -> bytes:
        codes = self._HEADER.format.lstrip("<")
        header = self._HEADER.pack(*_check_ints(self, codes, self._NAMES))
        samples = self.samples
        if not isinstance(samples, (bytes, bytearray)):
            raise ValueError(f"{type(self).__name__}.samples must be bytes")
        if len(samples) % SAMPLE_LEN or len(samples) > SAMPLE_LEN * self.MAX_SAMPLES:
            raise ValueError(
                f"{type(self).__name__}.samples: {len(samples)} bytes is not 3 x n "
                f"with n <= {self.MAX_SAMPLES}"
            )
        return header + bytes(samples)

    @classmethod
    def parse(cls, payload: bytes):
        size = cls._HEADER.size
        n3 = len(payload) - size
        if n3 < 0 or n3 % SAMPLE_LEN:  # n <= MAX_SAMPLES follows from len <= 255
            return None
        return cls(*cls._HEADER.unpack_from(payload), payload[size:])

    @property
    def n_samples(self) -> int:
        return len(self.samples) // SAMPLE_LEN

    def distance_mm(self) -> np.ndarray:
        """Per-sample distance in mm (uint16; 0 = no return)."""
        return unpack_samples(self.samples)[0]

    def beta_q6(self) -> np.ndarray:
        """Per-sample beta in 1/64 degree (int32)."""
        offset = unpack_samples(self.samples)[1].astype(np.int32)
        return self.beta_start_q6 + Q6_PER_Q3 * offset


def _sampled(header_fmt: str, max_samples: int):
    def wrap(cls):
        cls._HEADER = struct.Struct(header_fmt)
        cls._NAMES = tuple(n for n in _int_fields(cls) if n != "samples")
        cls.MAX_SAMPLES = max_samples
        assert len(cls._NAMES) == len(header_fmt) - 1, cls
        return cls

    return wrap


@_sampled("<HBBhhh", SCAN_SLICE_MAX_SAMPLES)
@dataclass(frozen=True, slots=True)
class ScanSlice(_Sampled):
    """0x10, robot -> gateway: the horizontal-window samples of one rotation (or a part).

    ``flags``: :class:`SliceFlag`. Build one from absolute betas with :meth:`from_samples`.
    """

    TYPE: ClassVar[int] = MsgType.SCAN_SLICE
    rotation: int
    step: int
    flags: int
    alpha_cmd_cdeg: int
    alpha_meas_cdeg: int
    beta_start_q6: int
    samples: bytes

    @classmethod
    def from_samples(
        cls, rotation, step, flags, alpha_cmd_cdeg, alpha_meas_cdeg, beta_q6, distance_mm
    ) -> "ScanSlice":
        """A slice from per-sample absolute betas (q6, rising) and distances (mm).

        Offsets are rounded to 1/8 degree. ValueError if more than 81 samples or a span
        beyond 127.875 degrees.
        """
        beta_start, samples = _samples_from_beta(beta_q6, distance_mm, cls.MAX_SAMPLES)
        return cls(
            rotation, step, flags, alpha_cmd_cdeg, alpha_meas_cdeg, beta_start, samples
        )


@_sampled("<HBBh", PLANAR_SCAN_MAX_SAMPLES)
@dataclass(frozen=True, slots=True)
class PlanarScan(_Sampled):
    """0x11, robot -> gateway: a chunk of the samples outside the mirror (2D scan).

    ``flags``: :class:`PlanarFlag`.
    """

    TYPE: ClassVar[int] = MsgType.PLANAR_SCAN
    rotation: int
    chunk: int
    flags: int
    beta_start_q6: int
    samples: bytes

    @classmethod
    def from_samples(cls, rotation, chunk, flags, beta_q6, distance_mm) -> "PlanarScan":
        """A chunk from per-sample absolute betas (q6, rising) and distances (mm).

        ValueError if more than 83 samples or a span beyond 127.875 degrees.
        """
        beta_start, samples = _samples_from_beta(beta_q6, distance_mm, cls.MAX_SAMPLES)
        return cls(rotation, chunk, flags, beta_start, samples)


Message = Union[
    Heartbeat,
    ScanSlice,
    PlanarScan,
    ConfigApplied,
    Telemetry,
    Odometry,
    LinkSecurity,
    Error,
    ConfigSet,
    Drive,
    EStop,
    Request,
    Pair,
]
MESSAGE_TYPES: dict[int, type] = {
    cls.TYPE: cls
    for cls in (
        Heartbeat,
        ScanSlice,
        PlanarScan,
        ConfigApplied,
        Telemetry,
        Odometry,
        LinkSecurity,
        Error,
        ConfigSet,
        Drive,
        EStop,
        Request,
        Pair,
    )
}


@dataclass(frozen=True, slots=True)
class SecureFrame:
    """The sealed part of a frame with the SECURE flag, as it travels.

    ``ciphertext`` is as long as the plaintext payload; ``tag`` is the 16-byte AEAD tag.
    The AEAD itself lives elsewhere (a later issue); see :func:`secure_aad`.
    """

    msg_type: int
    counter: int
    ciphertext: bytes
    tag: bytes


def secure_aad(msg_type: int, seq: int, length: int, counter: int) -> bytes:
    """The AEAD's associated data: bytes 2..9 of a secure frame (header + counter)."""
    return struct.pack("<BBBBI", VERSION << 4 | FLAG_SECURE, msg_type, seq, length, counter)


# --------------------------------------------------------------------------- encoding


def raw_frame(
    msg_type: int, seq: int, body: bytes, ver_flags: int = VERSION << 4, length: int | None = None
) -> bytes:
    """Frame ``body`` as is, without any checks (also for tests and fuzzers).

    ``length`` (the ``len`` byte) defaults to ``len(body)``; a secure body is
    counter + ciphertext + tag with ``length`` = the ciphertext's.
    """
    if length is None:
        length = len(body)
    covered = bytes((ver_flags, msg_type, seq, length)) + body
    return MAGIC + covered + struct.pack("<H", crc16_mcrf4xx(covered))


def encode(message: Message | SecureFrame, seq: int = 0) -> bytes:
    """One complete frame carrying ``message`` with sequence number ``seq``.

    A :class:`SecureFrame` is framed with the SECURE flag, its counter and tag.
    Raises ValueError (naming the field) when a value does not fit the wire format.
    """
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq <= 0xFF:
        raise ValueError(f"seq = {seq!r} is outside 0..255")
    if isinstance(message, SecureFrame):
        msg_type, counter = _check_ints(message, "BI", ("msg_type", "counter"))
        if len(message.tag) != TAG_LEN:
            raise ValueError(f"SecureFrame.tag must be {TAG_LEN} bytes, got {len(message.tag)}")
        if len(message.ciphertext) > MAX_PAYLOAD:
            raise ValueError(f"SecureFrame.ciphertext is longer than {MAX_PAYLOAD} bytes")
        body = struct.pack("<I", counter) + bytes(message.ciphertext) + bytes(message.tag)
        return raw_frame(
            msg_type, seq, body, VERSION << 4 | FLAG_SECURE, len(message.ciphertext)
        )
    if type(message) not in MESSAGE_TYPES.values():
        raise ValueError(f"not a protocol message: {type(message).__name__}")
    payload = message.payload()
    return raw_frame(message.TYPE, seq, payload)


class Encoder:
    """Encodes frames for one sender, counting ``seq`` up (mod 256) for every frame."""

    def __init__(self, seq: int = 0) -> None:
        self.seq = seq & 0xFF  # the seq the next frame will carry

    def encode(self, message: Message | SecureFrame) -> bytes:
        frame = encode(message, self.seq)
        self.seq = (self.seq + 1) & 0xFF
        return frame


def parse_payload(msg_type: int, payload: bytes) -> Message | None:
    """The message of type ``msg_type`` in ``payload``; None for an unknown type or a
    length that does not fit the type."""
    cls = MESSAGE_TYPES.get(msg_type)
    return None if cls is None else cls.parse(payload)


# --------------------------------------------------------------------------- decoding


@dataclass
class DecoderStats:
    """Counters of one :class:`Decoder`.

    Every byte fed ends up in exactly one place: in a frame with a good CRC (yielded or
    skipped whole), in ``discarded_bytes`` (searching for the magic), as the single 0x4D
    dropped for each frame counted in ``bad_frames`` with a bad header or CRC, or still
    pending in the decoder's buffer.
    """

    bytes: int = 0  # bytes fed
    frames: int = 0  # messages yielded
    bad_frames: int = 0  # bad header, bad CRC, or payload length not fitting its type
    discarded_bytes: int = 0  # bytes skipped while searching for the magic
    unknown_frames: int = 0  # good CRC, unknown type
    lost_frames: int = 0  # gaps in seq between good frames
    secure_frames_unverified: int = 0  # SECURE frames with no ``open_secure`` hook
    secure_frames_rejected: int = 0  # SECURE frames the hook refused (bad tag, replay...)


# open_secure(frame, aad) -> plaintext payload, or None if it does not authenticate.
OpenSecure = Callable[[SecureFrame, bytes], "bytes | None"]


class Decoder:
    """Turns a byte stream into messages (docs/protocol.md §1 "Receiving").

    ``feed`` never raises on any byte content; it keeps less than one frame of pending
    bytes. Frames with the SECURE flag are handed to ``open_secure(frame, aad)``, which
    returns the plaintext payload or None; without a hook they are only counted.
    """

    def __init__(self, open_secure: OpenSecure | None = None) -> None:
        self.open_secure = open_secure
        self.stats = DecoderStats()
        #: Good-CRC frames the last ``feed`` skipped, as (reason, type) with reason "unknown"
        #: (unknown type) or "length" (payload length not fitting the type): a robot answers
        #: them with ERROR UNKNOWN_TYPE / BAD_LENGTH naming the type.
        self.rejected: list[tuple[str, int]] = []
        #: The seq gaps the last ``feed`` found, one entry per gap: how many frames went
        #: missing there (``stats.lost_frames`` is their running sum).
        self.gaps: list[int] = []
        #: For each message the last ``feed`` returned, and each entry of ``rejected``:
        #: whether its frame was SECURE (opened by ``open_secure``) — a keyed receiver's
        #: policy refuses the plain ones.
        self.secured: list[bool] = []
        self.rejected_secured: list[bool] = []
        self._buf = bytearray()
        self._last_seq: int | None = None

    @property
    def pending(self) -> int:
        """Bytes waiting for the rest of a frame."""
        return len(self._buf)

    def feed(self, data: bytes) -> list[Message]:
        """Consume ``data``; return the messages completed by it, in order."""
        stats = self.stats
        stats.bytes += len(data)
        self.rejected = []
        self.secured = []
        self.rejected_secured = []
        if self.gaps:
            self.gaps = []
        buf = self._buf
        buf += data
        out: list[Message] = []
        end_of_data = len(buf)
        pos = 0
        while True:
            start = buf.find(MAGIC, pos)
            if start < 0:
                # Keep a trailing 0x4D: it may be the first half of the next magic.
                keep = end_of_data - 1 if end_of_data > pos and buf[-1] == 0x4D else end_of_data
                stats.discarded_bytes += keep - pos
                pos = keep
                break
            stats.discarded_bytes += start - pos
            pos = start
            if end_of_data - pos < HEADER_LEN:
                break
            ver_flags = buf[pos + 2]
            if ver_flags >> 4 != VERSION or ver_flags & FLAGS_RESERVED:
                stats.bad_frames += 1
                pos += 1  # drop only the 0x4D
                continue
            length = buf[pos + 5]
            secure = ver_flags & FLAG_SECURE
            frame_end = pos + length + (SECURE_OVERHEAD if secure else PLAIN_OVERHEAD)
            if frame_end > end_of_data:
                break
            # crc16_mcrf4xx inlined (one call, no extra copy): the register from 0xFFFF
            # (its own reflection) compared with the reflected CRC field
            crc = _REVERSE8[buf[frame_end - 2]] << 8 | _REVERSE8[buf[frame_end - 1]]
            if _crc_hqx(buf[pos + 2 : frame_end - 2].translate(_REVERSE8), 0xFFFF) != crc:
                stats.bad_frames += 1
                pos += 1  # a real frame may start inside this one
                continue
            msg_type = buf[pos + 3]
            seq = buf[pos + 4]
            if self._last_seq is not None:
                gap = (seq - self._last_seq - 1) & 0xFF
                if gap:
                    stats.lost_frames += gap
                    self.gaps.append(gap)
            self._last_seq = seq
            if secure:
                message = self._open(buf, pos, msg_type, seq, length)
            elif msg_type not in MESSAGE_TYPES:
                stats.unknown_frames += 1
                self.rejected.append(("unknown", msg_type))
                message = None
            else:
                payload = bytes(buf[pos + HEADER_LEN : frame_end - CRC_LEN])
                message = MESSAGE_TYPES[msg_type].parse(payload)
                if message is None:
                    stats.bad_frames += 1
                    self.rejected.append(("length", msg_type))
            del self.rejected_secured[len(self.rejected):]
            self.rejected_secured += [bool(secure)] * (len(self.rejected) - len(self.rejected_secured))
            if message is not None:
                stats.frames += 1
                out.append(message)
                self.secured.append(bool(secure))
            pos = frame_end
        del buf[:pos]
        return out

    def _open(self, buf: bytearray, pos: int, msg_type: int, seq: int, length: int):
        """The message inside a secure frame, or None (counted) if it cannot be had."""
        stats = self.stats
        if self.open_secure is None:
            stats.secure_frames_unverified += 1
            return None
        body = pos + HEADER_LEN
        (counter,) = struct.unpack_from("<I", buf, body)
        ciphertext = bytes(buf[body + COUNTER_LEN : body + COUNTER_LEN + length])
        tag = bytes(buf[body + COUNTER_LEN + length : body + COUNTER_LEN + length + TAG_LEN])
        frame = SecureFrame(msg_type, counter, ciphertext, tag)
        try:
            plaintext = self.open_secure(frame, bytes(buf[pos + 2 : body + COUNTER_LEN]))
            plaintext = None if plaintext is None else bytes(plaintext)
        except Exception:  # a faulty hook must not break the stream
            plaintext = None
        if plaintext is None:
            stats.secure_frames_rejected += 1
            return None
        if msg_type not in MESSAGE_TYPES:
            stats.unknown_frames += 1
            self.rejected.append(("unknown", msg_type))
            return None
        message = MESSAGE_TYPES[msg_type].parse(plaintext)
        if message is None:
            stats.bad_frames += 1
            self.rejected.append(("length", msg_type))
        return message


def decode(data: bytes) -> list[Message]:
    """All messages in ``data`` (a fresh :class:`Decoder`; convenient in tests)."""
    return Decoder().feed(data)


# --------------------------------------------------------------------------- JSON form


def message_to_dict(message: Message) -> dict:
    """A JSON-ready dict: ``{"type": "ScanSlice", field: value, ...}``; ``samples`` as
    hex, ``config`` as a nested dict."""
    out: dict[str, Any] = {"type": type(message).__name__}
    for f in dataclasses.fields(message):
        value = getattr(message, f.name)
        if isinstance(value, ScanConfig):
            value = {k: int(getattr(value, k)) for k in ScanConfig.FIELD_NAMES}
        elif isinstance(value, (bytes, bytearray)):
            value = bytes(value).hex()
        else:
            value = int(value)
        out[f.name] = value
    return out


def message_from_dict(d: dict) -> Message:
    """Inverse of :func:`message_to_dict`; ValueError on an unknown type or field."""
    classes = {cls.__name__: cls for cls in MESSAGE_TYPES.values()}
    fields = dict(d)
    cls = classes.get(fields.pop("type", None))
    if cls is None:
        raise ValueError(f"unknown message type {d.get('type')!r}")
    for name in ("samples", "key"):
        if name in fields:
            fields[name] = bytes.fromhex(fields[name])
    if "config" in fields:
        fields["config"] = ScanConfig(**fields["config"])
    try:
        return cls(**fields)
    except TypeError as exc:
        raise ValueError(f"{cls.__name__}: {exc}") from None
