"""The secure link: ChaCha20-Poly1305 (RFC 8439) inside the wire protocol's SECURE frames.

All cryptography is pyca `cryptography`'s ``ChaCha20Poly1305``; this module only decides
what goes into the nonce and the associated data, and which frames to accept. The scheme
(docs/security.md has the reasoning):

- **Nonce** (12 bytes) = direction (1 B: 0x01 robot -> gateway, 0x02 gateway -> robot),
  3 zero bytes, the robot's **epoch** (u32 LE), the frame's ``counter`` (u32 LE).
  The epoch is the robot's boot counter, kept in its EEPROM and written once per boot; a new
  epoch also starts when a boot's uplink counter space is used up. It never repeats under a
  key, so neither does a nonce.
- **Uplink** ``counter`` = the epoch's low 12 bits << 20 | the frame number within the epoch
  (20 bits). The receiver rebuilds the full epoch from those 12 bits and the last epoch it
  saw (the nearest one at or above it), as IPsec rebuilds extended sequence numbers.
- **Downlink** ``counter`` = the gateway's counter for this key, never reused: the key store
  reserves blocks of it on disk before they are used, so a restarted terminal starts above
  everything it sent. The robot's epoch in the nonce binds each command to one boot: a
  command recorded before the robot reset does not authenticate after it.
- **Downlink** frames are encrypted and authenticated (AAD = frame bytes 2..9: ver_flags,
  type, seq, len, counter). **Uplink** frames are authenticated only: the payload stays in
  the clear and is part of the AAD (the AEAD with an empty plaintext), so the robot can
  stream a frame out through the MAC as it writes it.
- **Replay**: a sliding window of the last 64 counters per direction, as IPsec's and
  MAVLink 2 signing's; it moves only for frames that authenticate.

A receiver counts every rejection by reason (:data:`REASONS`).
"""

from __future__ import annotations

import struct
from collections import Counter
from dataclasses import dataclass, field

from cryptography.exceptions import InvalidTag
from cryptography.hazmat.primitives.ciphers.aead import ChaCha20Poly1305

from . import protocol as wire

KEY_LEN = 32
UPLINK = 0x01  # robot -> gateway
DOWNLINK = 0x02  # gateway -> robot
EPOCH_LOW_BITS = 12
FRAME_BITS = 20
FRAMES_PER_EPOCH = 1 << FRAME_BITS
WINDOW = 64

#: Why a receiver refused a frame. "bad_tag" covers forged frames, bit flips made behind a
#: recomputed CRC, a wrong key and truncation hidden the same way (the receiver cannot tell
#: them apart); the others it can name.
REASONS = (
    "bad_tag",  # does not authenticate under this key, direction and epoch
    "replayed",  # counter already seen inside the window
    "too_old",  # counter below the window (reordered further than 64 frames)
    "old_epoch",  # authenticates, but under an epoch older than the robot's current one
    "reflected",  # authenticates as a frame of the other direction (sent back at its sender)
    "other_robot",  # authenticates under another paired robot's key
    "unsecured",  # a plain frame of a type the policy protects
    "malformed",  # a SECURE frame whose length cannot be one (e.g. uplink tag-only shape)
)


def nonce(direction: int, epoch: int, counter: int) -> bytes:
    return struct.pack("<B3xII", direction, epoch & 0xFFFFFFFF, counter & 0xFFFFFFFF)


def uplink_counter(epoch: int, frame: int) -> int:
    """The uplink's 32-bit counter field for frame ``frame`` of ``epoch``."""
    if not 0 <= frame < FRAMES_PER_EPOCH:
        raise ValueError(f"uplink frame number {frame} outside 0..{FRAMES_PER_EPOCH - 1}")
    return (epoch & ((1 << EPOCH_LOW_BITS) - 1)) << FRAME_BITS | frame


def epoch_from_counter(counter: int, known_epoch: int) -> int:
    """The full epoch an uplink counter names: the nearest at or above ``known_epoch`` with
    those low 12 bits (``known_epoch`` itself if they match)."""
    low = counter >> FRAME_BITS
    mask = (1 << EPOCH_LOW_BITS) - 1
    return known_epoch + ((low - known_epoch) & mask)


@dataclass
class ReplayWindow:
    """Sliding window over 32-bit counters (RFC 4303 §3.4.3 style): the highest counter
    accepted, and a bitmap of the ``size`` below it."""

    size: int = WINDOW
    top: int = -1
    bits: int = 0  # bit i set: counter top - i was accepted

    def check(self, counter: int) -> str | None:
        """None if ``counter`` would be fresh, else "replayed" or "too_old"."""
        if counter > self.top:
            return None
        offset = self.top - counter
        if offset >= self.size:
            return "too_old"
        return "replayed" if self.bits >> offset & 1 else None

    def accept(self, counter: int) -> None:
        """Record ``counter`` (call only after the frame authenticated)."""
        if counter > self.top:
            shift = counter - self.top
            self.bits = (
                ((self.bits << shift) | 1) & ((1 << self.size) - 1) if shift < self.size else 1
            )
            self.top = counter
        else:
            self.bits |= 1 << (self.top - counter)

    def reset(self) -> None:
        self.top, self.bits = -1, 0


@dataclass
class SecurityStats:
    accepted: int = 0
    rejected: Counter = field(default_factory=Counter)  # reason -> count

    def as_dict(self) -> dict:
        return {"accepted": self.accepted, **{r: self.rejected.get(r, 0) for r in REASONS}}


class Endpoint:
    """One side of a keyed link: seals what it sends, opens what it receives.

    ``role`` "gateway" sends downlink and receives uplink; "robot" the other way round.
    Gateway: ``epoch`` is the robot's last known epoch (from the key store), ``next_counter``
    its next downlink counter (from the key store's reservation), ``others`` the keys of the
    other paired robots (only to name "other_robot" rejections).
    """

    def __init__(self, key: bytes, role: str, *, epoch: int = 0, next_counter: int = 0,
                 others: tuple[bytes, ...] = ()) -> None:
        if len(key) != KEY_LEN:
            raise ValueError(f"a link key is {KEY_LEN} bytes, got {len(key)}")
        if role not in ("gateway", "robot"):
            raise ValueError(f"role must be 'gateway' or 'robot', not {role!r}")
        self.role = role
        self._aead = ChaCha20Poly1305(bytes(key))
        self._others = tuple(ChaCha20Poly1305(bytes(k)) for k in others)
        self.send_dir, self.recv_dir = (
            (DOWNLINK, UPLINK) if role == "gateway" else (UPLINK, DOWNLINK)
        )
        self.epoch = epoch  # robot: its own; gateway: the robot's newest seen
        self.next_counter = next_counter  # robot: frame number in the epoch; gateway: downlink
        self.window = ReplayWindow()
        self.stats = SecurityStats()
        self.epoch_seen = role == "robot"  # gateway: has an uplink frame told us the epoch?

    # ------------------------------------------------------------------ sending

    def seal(self, message: wire.Message, seq: int) -> wire.SecureFrame:
        """The SECURE frame carrying ``message`` as the frame with sequence ``seq``."""
        payload = message.payload()
        msg_type = message.TYPE
        if self.send_dir == UPLINK:
            if self.next_counter >= FRAMES_PER_EPOCH:
                raise OverflowError(
                    "uplink counter space of this epoch used up: a new epoch is due"
                )
            counter = uplink_counter(self.epoch, self.next_counter)
        else:
            if self.next_counter > 0xFFFFFFFF:
                raise OverflowError("downlink counter space of this key used up: rotate the key")
            counter = self.next_counter
        self.next_counter += 1
        aad = wire.secure_aad(msg_type, seq, len(payload), counter)
        n = nonce(self.send_dir, self.epoch, counter)
        if self.send_dir == DOWNLINK:
            sealed = self._aead.encrypt(n, payload, aad)
            return wire.SecureFrame(msg_type, counter, sealed[:-16], sealed[-16:])
        tag = self._aead.encrypt(n, b"", aad + payload)
        return wire.SecureFrame(msg_type, counter, payload, tag)

    # ------------------------------------------------------------------ receiving

    def open(self, frame: wire.SecureFrame, aad: bytes) -> bytes | None:
        """The plaintext payload of ``frame`` if it is authentic and fresh, else None (and
        the reason counted). Usable as ``protocol.Decoder(open_secure=...)``."""
        reason, plaintext = self._open(frame, aad)
        if reason is None:
            self.stats.accepted += 1
        else:
            self.stats.rejected[reason] += 1
        return plaintext

    def reject_unsecured(self) -> None:
        """Count a plain frame the policy refused."""
        self.stats.rejected["unsecured"] += 1

    def _epoch_for(self, counter: int) -> int:
        if self.recv_dir == UPLINK:
            return epoch_from_counter(counter, self.epoch)
        return self.epoch  # downlink: the robot's own epoch

    def _try(self, aead, direction: int, epoch: int, frame, aad: bytes) -> bytes | None:
        n = nonce(direction, epoch, frame.counter)
        try:
            if direction == DOWNLINK:
                return aead.decrypt(n, frame.ciphertext + frame.tag, aad)
            aead.decrypt(n, frame.tag, aad + frame.ciphertext)
            return frame.ciphertext
        except InvalidTag:
            return None

    def _open(self, frame: wire.SecureFrame, aad: bytes) -> tuple[str | None, bytes | None]:
        epoch = self._epoch_for(frame.counter)
        plaintext = self._try(self._aead, self.recv_dir, epoch, frame, aad)
        if plaintext is None:
            return self._diagnose(frame, aad), None
        if self.recv_dir == UPLINK and epoch != self.epoch:
            self.epoch = epoch  # the robot has rebooted: a fresh window for its new counters
            self.window.reset()
        self.epoch_seen = True
        verdict = self.window.check(frame.counter)
        if verdict is not None:
            return verdict, None
        self.window.accept(frame.counter)
        return None, plaintext

    def _diagnose(self, frame: wire.SecureFrame, aad: bytes) -> str:
        """Name a frame that did not authenticate, where the receiver can (a few more
        decryptions, only for frames that are rejected anyway)."""
        epoch = self._epoch_for(frame.counter)
        if self._try(self._aead, self.send_dir, self.epoch, frame, aad) is not None:
            return "reflected"
        if self.recv_dir == UPLINK:
            low = frame.counter >> FRAME_BITS
            older = self.epoch - ((self.epoch - low) & ((1 << EPOCH_LOW_BITS) - 1))
            if older != epoch and older >= 0 and self._try(self._aead, UPLINK, older, frame,
                                                            aad) is not None:
                return "old_epoch"
        else:
            for back in range(1, 9):  # the robot's last few boots
                if self.epoch - back >= 0 and self._try(self._aead, DOWNLINK, self.epoch - back,
                                                        frame, aad) is not None:
                    return "old_epoch"
        for other in self._others:
            if self._try(other, self.recv_dir, epoch, frame, aad) is not None:
                return "other_robot"
        return "bad_tag"


# --------------------------------------------------------------------------- the robot's EEPROM

#: The firmware's EEPROM layout (firmware/mirrorscan/src/secure.h): 'M' 'K' version keyed |
#: next epoch u32 LE | key[32].
EEPROM_MAGIC = b"MK\x01"
EEPROM_LEN = 40


def robot_eeprom(key: bytes | None, next_epoch: int = 0) -> bytes:
    """The 40 EEPROM bytes a robot holding ``key`` (None: no key) boots from."""
    if key is not None and len(key) != KEY_LEN:
        raise ValueError(f"a link key is {KEY_LEN} bytes, got {len(key)}")
    keyed = key is not None and any(key)
    return (EEPROM_MAGIC + bytes([int(keyed)]) + struct.pack("<I", next_epoch & 0xFFFFFFFF)
            + (bytes(key) if key is not None else bytes(KEY_LEN)))


def parse_robot_eeprom(data: bytes) -> tuple[bytes | None, int]:
    """(key or None, next epoch) from a robot's EEPROM bytes."""
    next_epoch = struct.unpack_from("<I", data, 4)[0]
    if data[:3] != EEPROM_MAGIC or data[3] != 1:
        return None, 0 if next_epoch == 0xFFFFFFFF else next_epoch
    return bytes(data[8:8 + KEY_LEN]), next_epoch


def parse_key_options(options: dict) -> tuple[bytes | None, int]:
    """``key=<64 hex digits>`` and ``epoch=N`` of a simulated robot's URI (its EEPROM)."""
    from .links.base import LinkError

    text = options.get("key")
    try:
        epoch = int(options.get("epoch", 0))
    except (TypeError, ValueError):
        raise LinkError(f"bad epoch {options.get('epoch')!r}: expected an integer") from None
    if not text:
        return None, epoch
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_LEN:
        raise LinkError(f"bad key: expected {2 * KEY_LEN} hex digits")
    return key, epoch
