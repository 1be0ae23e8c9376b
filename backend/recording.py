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
import struct
import threading
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Iterator

MAGIC = b"MSCAP\r\n\x1a"
VERSION = 1
RX = "R"  # robot → gateway
TX = "T"  # gateway → robot
_HEADER = struct.Struct("<8sHH")
_CHUNK = struct.Struct("<cdH")
_CRC = struct.Struct("<I")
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


class CaptureReader:
    """Reads a capture lazily: `meta` after opening, then iterate for `Chunk`s.

    Raises CaptureError (one line, with the byte offset) at the first damaged or truncated
    chunk; every chunk before it has been yielded."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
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
            raise CaptureError(f"{self.path}: capture version {version} is not supported (expected {VERSION})")
        meta_bytes = self._file.read(meta_len)
        try:
            if len(meta_bytes) < meta_len:
                raise ValueError("truncated")
            self.meta = json.loads(meta_bytes.decode()) if meta_len else {}
            if not isinstance(self.meta, dict):
                raise ValueError("not an object")
        except (ValueError, UnicodeDecodeError) as exc:
            self._file.close()
            raise CaptureError(f"{self.path}: damaged header metadata at byte {_HEADER.size} ({exc})") from None
        self._offset = _HEADER.size + meta_len

    def __iter__(self) -> Iterator[Chunk]:
        f, last_t = self._file, -math.inf
        while True:
            offset = self._offset
            head = f.read(_CHUNK.size)
            if not head:
                return
            if len(head) < _CHUNK.size:
                raise self._damage(offset, "truncated chunk header")
            direction, t, length = _CHUNK.unpack(head)
            if direction not in (b"R", b"T"):
                raise self._damage(offset, f"bad direction byte 0x{direction[0]:02x}")
            if length == 0 or not math.isfinite(t) or t < last_t:
                raise self._damage(offset, "bad chunk header")
            rest = f.read(length + _CRC.size)
            if len(rest) < length + _CRC.size:
                raise self._damage(offset, f"truncated chunk ({len(rest)} of {length + _CRC.size} bytes)")
            data, (crc,) = rest[:length], _CRC.unpack(rest[length:])
            if zlib.crc32(head + data) != crc:
                raise self._damage(offset, "checksum mismatch")
            self._offset = offset + _CHUNK.size + length + _CRC.size
            last_t = t
            yield Chunk(direction.decode(), t, data, offset)

    def _damage(self, offset: int, what: str) -> CaptureError:
        return CaptureError(f"{self.path}: damaged at byte {offset}: {what}")

    def close(self) -> None:
        self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_capture(path: str | Path, direction: str | None = None) -> list[Chunk]:
    """All chunks of a capture (optionally only RX or TX); CaptureError on damage."""
    with CaptureReader(path) as reader:
        return [c for c in reader if direction is None or c.direction == direction]
