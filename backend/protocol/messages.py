"""The message catalogue of wire protocol v1: types, enums, the message dataclasses and
their payload layouts, and their JSON form (docs/protocol.md §2-3).

Each message knows its own payload (``payload()`` / ``parse()``); the framing around it lives
in :mod:`backend.protocol.codec`, as h11 keeps its events apart from its connection.
"""

from __future__ import annotations

import dataclasses
import enum
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import numpy as np

from backend import board as B

from .samples import (
    PLANAR_SCAN_MAX_SAMPLES,
    Q6_PER_Q3,
    SAMPLE_LEN,
    SCAN_SLICE_MAX_SAMPLES,
    _samples_from_beta,
    unpack_samples,
)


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
    for name, code in zip(names, codes, strict=True):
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

    DEFAULT: ClassVar[ScanConfig]  # the robot's boot defaults, set below
    FIELD_NAMES: ClassVar[tuple[str, ...]]  # block order = bit order of ``clamped``


ScanConfig.DEFAULT = ScanConfig(
    beta_min_cdeg=B.DEFAULT_BETA_MIN_CDEG,
    beta_max_cdeg=B.DEFAULT_BETA_MAX_CDEG,
    alpha_min_cdeg=B.DEFAULT_ALPHA_MIN_CDEG,
    alpha_max_cdeg=B.DEFAULT_ALPHA_MAX_CDEG,
    alpha_step_cdeg=B.DEFAULT_ALPHA_STEP_CDEG,
    settle_ms=B.DEFAULT_SETTLE_MS,
    order=ScanOrder(B.DEFAULT_ORDER),
    planar_every=B.DEFAULT_PLANAR_EVERY,
)
ScanConfig.FIELD_NAMES = ScanConfig._NAMES


class ConfigField(enum.IntFlag):
    """A set of :class:`ScanConfig` fields, bit i = field i of the block: the type of
    ``ConfigApplied.clamped`` from the wire to the scan panel. Member names are the field
    names, so ``ConfigField[name]`` and :meth:`names` go between the two."""

    beta_min_cdeg = 0x01
    beta_max_cdeg = 0x02
    alpha_min_cdeg = 0x04
    alpha_max_cdeg = 0x08
    alpha_step_cdeg = 0x10
    settle_ms = 0x20
    order = 0x40
    planar_every = 0x80

    @classmethod
    def of(cls, names: Iterable[str]) -> ConfigField:
        """The set of the named fields (KeyError for a name that is not a field)."""
        out = cls(0)
        for name in names:
            out |= cls[name]
        return out

    def names(self) -> tuple[str, ...]:
        """The field names in the set, in block order."""
        return tuple(f.name for f in ConfigField if f in self and f.name is not None)


assert tuple(f.name for f in ConfigField) == ScanConfig.FIELD_NAMES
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

    ``clamped`` is the set of fields that differ from the requested value (an int is taken
    as the wire's bit mask: bit i = field i of the block).
    """

    TYPE: ClassVar[int] = MsgType.CONFIG_APPLIED
    config_id: int
    config: ScanConfig
    clamped: ConfigField = ConfigField(0)

    def __post_init__(self) -> None:
        if not isinstance(self.clamped, ConfigField) and isinstance(self.clamped, int):
            if 0 <= self.clamped <= 0xFF:  # out of range: left for payload() to name
                object.__setattr__(self, "clamped", ConfigField(self.clamped))

    def payload(self) -> bytes:
        config_id, clamped = _check_ints(self, "BB", ("config_id", "clamped"))
        return bytes((config_id,)) + _check_config(self) + bytes((clamped,))

    @classmethod
    def parse(cls, payload: bytes):
        if len(payload) != 2 + CONFIG_BLOCK_LEN:
            return None
        return cls(payload[0], ScanConfig.parse(payload[1:-1]), ConfigField(payload[-1]))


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
        make: Any = cls  # a dataclass subclass: header fields, then samples
        return make(*cls._HEADER.unpack_from(payload), payload[size:])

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
    ) -> ScanSlice:
        """A slice from per-sample absolute betas (q6, rising) and distances (mm).

        Offsets are rounded to 1/8 degree. ValueError if more than 81 samples or a span
        beyond 127.875 degrees.
        """
        beta_start, samples = _samples_from_beta(beta_q6, distance_mm, cls.MAX_SAMPLES)
        return cls(rotation, step, flags, alpha_cmd_cdeg, alpha_meas_cdeg, beta_start, samples)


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
    def from_samples(cls, rotation, chunk, flags, beta_q6, distance_mm) -> PlanarScan:
        """A chunk from per-sample absolute betas (q6, rising) and distances (mm).

        ValueError if more than 83 samples or a span beyond 127.875 degrees.
        """
        beta_start, samples = _samples_from_beta(beta_q6, distance_mm, cls.MAX_SAMPLES)
        return cls(rotation, chunk, flags, beta_start, samples)


Message = (
    Heartbeat
    | ScanSlice
    | PlanarScan
    | ConfigApplied
    | Telemetry
    | Odometry
    | LinkSecurity
    | Error
    | ConfigSet
    | Drive
    | EStop
    | Request
    | Pair
)


class MessageClass(Protocol):
    """What the codec needs of a message class: its type byte and its payload parser."""

    @property
    def TYPE(self) -> int: ...  # noqa: N802 - the class attribute's name

    def parse(self, payload: bytes) -> Message | None: ...


_CLASSES: tuple[Any, ...] = (  # Any: mypy cannot see a class object as MessageClass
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
MESSAGE_TYPES: dict[int, MessageClass] = {cls.TYPE: cls for cls in _CLASSES}
_BY_NAME: dict[str, Any] = {cls.__name__: cls for cls in _CLASSES}


def parse_payload(msg_type: int, payload: bytes) -> Message | None:
    """The message of type ``msg_type`` in ``payload``; None for an unknown type or a
    length that does not fit the type."""
    cls = MESSAGE_TYPES.get(msg_type)
    return None if cls is None else cls.parse(payload)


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
    fields = dict(d)
    cls = _BY_NAME.get(fields.pop("type", None))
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
