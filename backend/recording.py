"""Raw link captures: every byte a session received (and sent), with link-clock timestamps.

A capture is a serial sniffer's log that `replay://` can play back as a robot. The format is
small, append-only, and self-checking so that a damaged file is reported where it is damaged:

    file   = header chunk*
    header = magic "MSCAP\\r\\n\\x1a" (8 bytes; the \\r\\n and ^Z catch text-mode mangling)
             version u16 LE (= 1)
             meta_len u16 LE, then meta_len bytes of UTF-8 JSON (an object: uri, started, …)
    chunk  = direction u8   'R' (0x52) bytes received from the robot, 'T' (0x54) bytes sent to it
             t f64 LE       link clock in seconds (simulated time for sim://), never decreasing
             length u16 LE  1 … 65 535 (longer writes are split)
             data           `length` bytes, exactly as they crossed the link
             crc u32 LE     CRC-32 (zlib.crc32, the IEEE one) over direction … data

All integers little-endian. 15 bytes of overhead per chunk; a session writes one chunk per
read from the link, so at 115 200 baud a capture is roughly 1.2 × the raw byte stream.
"""
from __future__ import annotations

import json
import math
import re
import struct
import threading
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

MAGIC = b"MSCAP\r\n\x1a"
VERSION = 1
RX = "R"  # robot → gateway
TX = "T"  # gateway → robot
_HEADER = struct.Struct("<8sHH")
_CHUNK = struct.Struct("<cdH")
_CRC = struct.Struct("<I")
_HEAD, _TAIL = _CHUNK.size, _CRC.size
_crc32, _isfinite = zlib.crc32, math.isfinite  # (the reader's inner loop)
_CHUNK_START = re.compile(b"[RT]")  # a direction byte: where a chunk may begin
MAX_CHUNK = 0xFFFF


class CaptureError(Exception):
    """A capture file is missing, not a capture, or damaged; one line for the user."""


@dataclass(frozen=True)
class Chunk:
    direction: str  # RX or TX
    t: float        # link clock, seconds
    data: bytes
    offset: int     # byte offset of this chunk in the file (for messages about damage)


class CaptureWriter:
    """Appends chunks to a new capture file. Thread-safe: the link thread writes received
    bytes while a GUI thread may write commands."""

    def __init__(self, path: str | Path, meta: dict | None = None):
        self.path = Path(path)
        try:
            self._file: BinaryIO | None = open(self.path, "wb")
        except OSError as exc:
            raise CaptureError(f"cannot write capture {self.path}: {exc.strerror or exc}") from None
        meta_bytes = json.dumps(meta or {}, sort_keys=True).encode()[:0xFFFF]
        self._file.write(_HEADER.pack(MAGIC, VERSION, len(meta_bytes)) + meta_bytes)
        self._lock = threading.Lock()
        self._last_t = -math.inf
        self.chunks = 0
        self.bytes = {RX: 0, TX: 0}
        self.error: str | None = None

    def write(self, direction: str, t: float, data: bytes) -> bool:
        """Append `data`; False once the capture has stopped (closed, or the disk failed —
        then `error` says why, and the file holds every chunk written before)."""
        if direction not in (RX, TX):
            raise ValueError(f"direction must be {RX!r} or {TX!r}")
        with self._lock:
            if self._file is None:
                return False
            if not data:
                return True
            t = max(float(t), self._last_t)  # writes from two threads may race by a hair
            self._last_t = t
            try:
                for start in range(0, len(data), MAX_CHUNK):
                    part = bytes(data[start:start + MAX_CHUNK])
                    body = _CHUNK.pack(direction.encode(), t, len(part)) + part
                    self._file.write(body + _CRC.pack(zlib.crc32(body)))
                    self.chunks += 1
            except OSError as exc:  # disk full, USB stick pulled: stop recording, keep running
                self.error = f"capture {self.path} stopped: {exc.strerror or exc}"
                self._close_quietly()
                return False
            self.bytes[direction] += len(data)
            return True

    def _close_quietly(self) -> None:
        try:
            if self._file is not None:
                self._file.close()
        except OSError:
            pass
        self._file = None

    def flush(self) -> None:
        with self._lock:
            if self._file is not None:
                try:
                    self._file.flush()
                except OSError as exc:
                    self.error = f"capture {self.path} stopped: {exc.strerror or exc}"
                    self._close_quietly()

    def close(self) -> None:
        with self._lock:
            if self._file is not None:
                self._close_quietly()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@dataclass(frozen=True)
class Damage:
    """A damaged stretch of a capture that the reader skipped."""

    offset: int     # byte offset of the first byte skipped
    length: int     # bytes skipped, up to the next good chunk (or the end of the file)
    what: str       # why the chunk at `offset` was not good

    def text(self, path) -> str:
        return f"{path}: damaged at byte {self.offset}: {self.what} ({self.length} bytes skipped)"


class CaptureReader:
    """Reads a capture lazily: `meta` after opening, then iterate for `Chunk`s.

    A damaged chunk — truncated, a bad direction byte, an impossible header (length 0, a time
    that is not finite or goes backwards), a CRC mismatch — is skipped: the reader looks for
    the next good chunk byte by byte (a chunk counts as good only with its CRC right, so a
    false start inside the damage is a 1 in 2**32 chance) and carries on from there. Each
    skipped stretch is counted (`skipped_bytes`, `damaged_regions`) and the first
    `MAX_DAMAGE_KEPT` are kept in `damage`. With `strict=True` the reader raises CaptureError
    (one line, with the byte offset) at the first damage instead; every chunk before it has
    been yielded. A damaged file header is always a CaptureError: without it there is no
    capture to read.
    """

    MAX_DAMAGE_KEPT = 100
    _BLOCK = 1 << 16

    def __init__(self, path: str | Path, strict: bool = False):
        self.path = Path(path)
        self.strict = strict
        try:
            self._file: BinaryIO = open(self.path, "rb")
        except OSError as exc:
            raise CaptureError(f"cannot read capture {self.path}: {exc.strerror or exc}") from None
        head = self._file.read(_HEADER.size)
        if len(head) < _HEADER.size or head[:8] != MAGIC:
            self._file.close()
            raise CaptureError(f"{self.path} is not a mirrorscan capture (bad magic)")
        _, version, meta_len = _HEADER.unpack(head)
        if version != VERSION:
            self._file.close()
            raise CaptureError(
                f"{self.path}: capture version {version} is not supported (expected {VERSION})"
            )
        meta_bytes = self._file.read(meta_len)
        try:
            if len(meta_bytes) < meta_len:
                raise ValueError("truncated")
            self.meta = json.loads(meta_bytes.decode()) if meta_len else {}
            if not isinstance(self.meta, dict):
                raise ValueError("not an object")
        except (ValueError, UnicodeDecodeError) as exc:
            self._file.close()
            raise CaptureError(
                f"{self.path}: damaged header metadata at byte {_HEADER.size} ({exc})"
            ) from None
        self._buf = b""                     # file bytes from offset _buf_at on
        self._buf_at = _HEADER.size + meta_len
        self._eof = False
        self.skipped_bytes = 0
        self.damaged_regions = 0
        self.damage: list[Damage] = []

    # -- the file, through a window ---------------------------------------------------------
    def _have(self, end: int) -> int:
        """Make the window reach file offset `end` if the file does; the offset it reaches."""
        while self._buf_at + len(self._buf) < end and not self._eof:
            block = self._file.read(max(self._BLOCK, end - self._buf_at - len(self._buf)))
            if not block:
                self._eof = True
            self._buf += block
        return self._buf_at + len(self._buf)

    def _drop_before(self, offset: int) -> None:
        """Forget the window's bytes before `offset` (once there are enough to bother)."""
        if offset - self._buf_at >= self._BLOCK:
            self._buf = self._buf[offset - self._buf_at:]
            self._buf_at = offset

    def _chunk_at(self, offset: int, last_t: float) -> Chunk | str | None:
        """The good chunk at `offset`, or why there is none (a string), or None at the end."""
        buf = self._buf
        i = offset - self._buf_at
        if len(buf) - i < _HEAD:  # (the usual case skips the call: the window has it)
            reach = self._have(offset + _HEAD)
            if reach <= offset:
                return None
            if reach < offset + _HEAD:
                return "truncated chunk header"
            buf, i = self._buf, offset - self._buf_at
        direction, t, length = _CHUNK.unpack_from(buf, i)
        if direction != b"R" and direction != b"T":
            return f"bad direction byte 0x{direction[0]:02x}"
        if length == 0 or not _isfinite(t) or t < last_t:
            return "bad chunk header"
        end = i + _HEAD + length
        if len(buf) < end + _TAIL:
            reach = self._have(offset + _HEAD + length + _TAIL)
            if reach < offset + _HEAD + length + _TAIL:
                return f"truncated chunk ({reach - offset - _HEAD} of {length + _TAIL} bytes)"
            buf, i = self._buf, offset - self._buf_at
            end = i + _HEAD + length
        data = buf[i + _HEAD:end]
        if _crc32(data, _crc32(buf[i:i + _HEAD])) != _CRC.unpack_from(buf, end)[0]:
            return "checksum mismatch"
        return Chunk(RX if direction == b"R" else TX, t, data, offset)

    def _resync(self, offset: int, last_t: float) -> tuple[int, Chunk | None]:
        """The next good chunk after damage at `offset`: (its offset, it), or (end, None)."""
        at = offset + 1
        while True:
            self._drop_before(at)  # a long stretch of garbage must not pile up in memory
            reach = self._have(at + _CHUNK.size)
            if at >= reach:
                return reach, None
            hit = _CHUNK_START.search(self._buf, at - self._buf_at)
            if hit is None:  # nothing that can start a chunk in the window: read on
                at = self._buf_at + len(self._buf)
                if self._eof:
                    return at, None
                continue
            at = self._buf_at + hit.start()
            found = self._chunk_at(at, last_t)
            if isinstance(found, Chunk):
                return at, found
            if found is None:
                return at, None
            at += 1

    def __iter__(self) -> Iterator[Chunk]:
        offset, last_t = self._buf_at, -math.inf
        while True:
            found = self._chunk_at(offset, last_t)
            if found is None:
                return
            if isinstance(found, str):
                if self.strict:
                    raise CaptureError(f"{self.path}: damaged at byte {offset}: {found}")
                what = found
                good_at, found = self._resync(offset, last_t)
                self._skipped(Damage(offset, good_at - offset, what))
                if found is None:
                    return
                offset = good_at
            last_t = found.t
            offset += _HEAD + len(found.data) + _TAIL
            self._drop_before(offset)
            yield found

    def _skipped(self, damage: Damage) -> None:
        self.skipped_bytes += damage.length
        self.damaged_regions += 1
        if len(self.damage) < self.MAX_DAMAGE_KEPT:
            self.damage.append(damage)

    def close(self) -> None:
        self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_capture(path: str | Path, direction: str | None = None) -> list[Chunk]:
    """All chunks of a capture (optionally only RX or TX); CaptureError at the first damage."""
    with CaptureReader(path, strict=True) as reader:
        return [c for c in reader if direction is None or c.direction == direction]
