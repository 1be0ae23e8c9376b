"""What goes over Zenoh: the compact binary point encoding and the JSON documents.

Points (``<robot>/points``, ``<robot>/planar``, the snapshot query) — docs/fleet.md, "Points":

    header, little-endian, 40 bytes:
      magic  4s   b"MSP1"
      n      u32  points
      t0     f64  link-clock time of the first point, seconds
      origin 3×f32 metres (odometry frame)
      scale  f32  metres per count of the xyz integers
      sweep0 u32  sweep counter of the first point
      rotation u32 the planar rotation counter (planar scans), else 0
    then n × 10 bytes, one block per column:
      xyz    3×i16  (x - origin) / scale, rounded
      dt     u16    (t - t0) in milliseconds (a batch spans < 65.5 s: encode splits longer ones)
      sk     u16    bits 0-14: sweep - sweep0 (mod 2¹⁵), bit 15: kind (0 mirrored, 1 planar)

The scale is the smallest of 1 mm, 2 mm, 4 mm … that fits the batch's extent into ±32 767
counts, so a room-sized batch keeps millimetres (the LIDAR's own resolution is 1 mm of range).
10 bytes a point against 25 in memory (float32 xyz, float64 t, uint32 sweep, uint8 kind).

State, events, commands, profile and config are small JSON documents; perception (obstacles,
corridor, occupancy image) is JSON compressed with zlib (≈ 5 KB → ≈ 1.5 KB).
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import asdict
from typing import Any

import numpy as np

from backend.links import LinkState
from backend.points import PointSet
from backend.protocol import ScanConfig

MAGIC = b"MSP1"
HEADER = struct.Struct("<4sId3ffII")
POINT_BYTES = 10
MAX_SPAN_S = 65.0  # dt is u16 milliseconds
_ROW = np.dtype([("xyz", "<i2", (3,)), ("dt", "<u2"), ("sk", "<u2")])
assert _ROW.itemsize == POINT_BYTES and HEADER.size == 40


class CodecError(ValueError):
    """A payload that is not what its key promises (one line)."""


def _scale_for(extent: float) -> float:
    scale = 0.001
    while extent / scale > 65_000 and scale < 1e3:
        scale *= 2.0
    return scale


def encode_points(points: PointSet, rotation: int = 0) -> bytes:
    """One batch of points as bytes (see the module docstring). Non-finite points are left out;
    a batch spanning more than MAX_SPAN_S keeps its newest MAX_SPAN_S."""
    xyz = np.asarray(points.xyz, np.float32).reshape(-1, 3)
    t = np.asarray(points.t, np.float64).reshape(-1)
    keep = np.isfinite(xyz).all(axis=1) & np.isfinite(t)
    if len(t) and t[keep].size and t[keep].max() - t[keep].min() > MAX_SPAN_S:
        keep &= t >= t[keep].max() - MAX_SPAN_S
    xyz, t = xyz[keep], t[keep]
    sweep = np.asarray(points.sweep, np.uint32).reshape(-1)[keep]
    kind = np.asarray(points.kind, np.uint8).reshape(-1)[keep]
    n = len(t)
    if n == 0:
        return HEADER.pack(MAGIC, 0, 0.0, 0.0, 0.0, 0.0, 0.001, 0, rotation & 0xFFFFFFFF)
    lo, hi = xyz.min(axis=0).astype(np.float64), xyz.max(axis=0).astype(np.float64)
    origin = (lo + hi) / 2.0
    scale = _scale_for(float((hi - lo).max()))
    t0, sweep0 = float(t.min()), int(sweep[0])
    rows = np.empty(n, _ROW)
    rows["xyz"] = np.clip(np.rint((xyz - origin) / scale), -32767, 32767).astype(np.int16)
    rows["dt"] = np.clip(np.rint((t - t0) * 1000.0), 0, 65535).astype(np.uint16)
    rows["sk"] = (
        ((sweep.astype(np.int64) - sweep0) & 0x7FFF) | (kind.astype(np.int64) & 1) << 15
    ).astype(np.uint16)
    return (
        HEADER.pack(MAGIC, n, t0, *map(float, origin), scale, sweep0, rotation & 0xFFFFFFFF)
        + rows.tobytes()
    )


def decode_points(data: bytes) -> tuple[PointSet, int]:
    """(points, rotation) from `encode_points`' bytes; CodecError on anything else."""
    if len(data) < HEADER.size:
        raise CodecError(f"points: {len(data)} bytes, shorter than the {HEADER.size}-byte header")
    magic, n, t0, ox, oy, oz, scale, sweep0, rotation = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise CodecError(f"points: bad magic {magic!r}")
    if len(data) != HEADER.size + n * POINT_BYTES:
        raise CodecError(
            f"points: {len(data)} bytes for {n} points (expected {HEADER.size + n * POINT_BYTES})"
        )
    if not (math.isfinite(t0) and math.isfinite(scale) and scale > 0):
        raise CodecError("points: bad header values")
    rows = np.frombuffer(data, _ROW, count=n, offset=HEADER.size)
    xyz = (rows["xyz"].astype(np.float64) * scale + np.array([ox, oy, oz])).astype(np.float32)
    t = t0 + rows["dt"].astype(np.float64) / 1000.0
    sk = rows["sk"].astype(np.uint32)
    sweep = ((sk & 0x7FFF) + sweep0).astype(np.uint32)
    kind = (sk >> 15).astype(np.uint8)
    return PointSet(xyz, t, sweep, kind), int(rotation)


# -- JSON documents ---------------------------------------------------------------------------


def _plain(value: Any) -> Any:
    """JSON for the odd types that events and stats carry (enums, NumPy scalars, arrays)."""
    if hasattr(value, "value") and hasattr(value, "name"):  # an Enum
        return value.name
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if hasattr(value, "__dataclass_fields__"):
        return asdict(value)
    return str(value)


def dumps(document: dict) -> bytes:
    return json.dumps(document, default=_plain, allow_nan=False, separators=(",", ":")).encode()


def loads(data: bytes, what: str) -> dict:
    try:
        document = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CodecError(f"{what}: not JSON ({exc})") from None
    if not isinstance(document, dict):
        raise CodecError(f"{what}: expected a JSON object")
    return document


def finite(value: float) -> float | None:
    """JSON has no inf/nan: None stands for them."""
    return float(value) if math.isfinite(value) else None


def config_to_dict(config: ScanConfig | None) -> dict | None:
    return (
        None if config is None else {name: getattr(config, name) for name in ScanConfig.FIELD_NAMES}
    )


def config_from_dict(data) -> ScanConfig:
    if not isinstance(data, dict) or set(data) != set(ScanConfig.FIELD_NAMES):
        raise CodecError(f"scan config: expected the fields {', '.join(ScanConfig.FIELD_NAMES)}")
    values = [data[name] for name in ScanConfig.FIELD_NAMES]
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        raise CodecError("scan config: every field is a whole number")
    config = ScanConfig(*values)
    try:
        config.payload()  # range-checks every field
    except ValueError as exc:
        raise CodecError(f"scan config: {exc}") from None
    return config


def link_state_from(name: str) -> LinkState:
    try:
        return LinkState[name]
    except KeyError:
        raise CodecError(f"unknown link state {name!r}") from None


# -- commands ---------------------------------------------------------------------------------


def _number(document: dict, key: str, lo: float, hi: float) -> float:
    value = document.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise CodecError(f"{key}: expected a number")
    if not lo <= value <= hi:
        raise CodecError(f"{key}: {value} is outside {lo:g}…{hi:g}")
    return float(value)


def parse_command(command: str, data: bytes) -> dict:
    """The checked arguments of one command (cmd/<command>); CodecError, one line, if bad.

    estop, reset_estop, take_manual, engage_auto, stop: {"reason": str?};
    manual_setpoint: {"speed_mm_s", "turn_mrad_s"} (±2000, ±10000);
    set_speed_cap: {"max_speed_mm_s"} (1…2000); set_config: {"config": {ScanConfig fields}}.
    Every command may carry "terminal": a name for the gateway's log and the event text."""
    document = loads(data, f"command {command}") if data else {}
    out: dict = {}
    reason = document.get("reason")
    if reason is not None:
        if not isinstance(reason, str):
            raise CodecError("reason: expected text")
        out["reason"] = " ".join(reason.split())[:200]
    terminal = document.get("terminal")
    out["terminal"] = " ".join(str(terminal).split())[:64] if terminal is not None else "a terminal"
    if command == "manual_setpoint":
        out["speed_mm_s"] = _number(document, "speed_mm_s", -2000, 2000)
        out["turn_mrad_s"] = _number(document, "turn_mrad_s", -10000, 10000)
    elif command == "set_speed_cap":
        out["max_speed_mm_s"] = _number(document, "max_speed_mm_s", 1, 2000)
    elif command == "set_config":
        out["config"] = config_from_dict(document.get("config"))
    elif command not in ("estop", "reset_estop", "take_manual", "engage_auto", "stop"):
        raise CodecError(f"unknown command {command!r}")
    return out
