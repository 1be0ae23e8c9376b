"""Framing of wire protocol v1, sans-I/O: CRC, frames, :func:`encode` / :class:`Encoder`
and the byte-stream :class:`Decoder` (docs/protocol.md §1).

Frame (little-endian)::

    4D 53 | ver_flags | type | seq | len | [counter u32] | payload | [tag 16] | crc u16

``crc`` is CRC-16/MCRF4XX over ``ver_flags`` … the byte before it. The ``[…]`` parts exist
only when the SECURE flag is set; this module parses that framing and hands the sealed part
to a pluggable ``open_secure`` hook (see :class:`Decoder`), so authenticated encryption can
be added without touching the framing. The payloads are the catalogue's
(:mod:`backend.protocol.messages`).
"""

from __future__ import annotations

import binascii
import struct
from collections.abc import Callable
from dataclasses import dataclass

from .messages import MESSAGE_TYPES, Message, _check_ints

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
        return raw_frame(msg_type, seq, body, VERSION << 4 | FLAG_SECURE, len(message.ciphertext))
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
            del self.rejected_secured[len(self.rejected) :]
            self.rejected_secured += [bool(secure)] * (
                len(self.rejected) - len(self.rejected_secured)
            )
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
