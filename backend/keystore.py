"""The terminal's per-robot link keys (docs/security.md "Keys").

One JSON file, ``$XDG_CONFIG_HOME/mirrorscan/link-keys.json`` (``~/.config/...`` without
it), mode 0600 in a 0700 directory, rewritten atomically. Per robot (by name): the 256-bit
key (from :mod:`secrets`), the robot's last seen epoch, and the downlink counters reserved so
far: a session reserves a block on disk *before* it uses it, so a terminal that restarts (or
crashes) starts above every counter it ever sent under that key — no nonce repeats.

Keys reach a robot only over USB (:func:`pair_robot`: the PAIR frame on the Uno's UART RX,
in the first 5 s after its boot), never over the radio link.
"""
from __future__ import annotations

import json
import os
import secrets
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from . import protocol as wire
from .security import KEY_LEN, Endpoint

COUNTER_BLOCK = 1 << 16  # downlink counters reserved at a time (~36 min at 30 frames/s)


def config_dir() -> Path:
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    return Path(base) / "mirrorscan"


class KeyStoreError(Exception):
    """The key store cannot be read or written; one line."""


class KeyStore:
    def __init__(self, path: str | os.PathLike | None = None):
        self.path = Path(path) if path is not None else config_dir() / "link-keys.json"

    # -- file
    def _load(self) -> dict:
        try:
            with open(self.path, encoding="utf-8") as f:
                data = json.load(f)
        except FileNotFoundError:
            return {"robots": {}}
        except (OSError, ValueError) as exc:
            raise KeyStoreError(f"cannot read the key store {self.path}: {exc}") from None
        if not isinstance(data, dict) or not isinstance(data.get("robots"), dict):
            raise KeyStoreError(f"the key store {self.path} is damaged (no 'robots' table)")
        return data

    def _save(self, data: dict) -> None:
        self.path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".keys-", dir=self.path.parent)  # created 0600
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                json.dump(data, f, indent=1, sort_keys=True)
                f.flush()
                os.fsync(f.fileno())
            os.chmod(tmp, 0o600)
            os.replace(tmp, self.path)
        except OSError as exc:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise KeyStoreError(f"cannot write the key store {self.path}: {exc}") from None

    # -- keys
    def names(self) -> list[str]:
        return sorted(self._load()["robots"])

    def key(self, name: str) -> bytes | None:
        entry = self._load()["robots"].get(name)
        return None if entry is None else bytes.fromhex(entry["key"])

    def store(self, name: str, key: bytes) -> None:
        """Store (or replace: rotate) ``name``'s key; its counters start afresh."""
        if len(key) != KEY_LEN:
            raise ValueError(f"a link key is {KEY_LEN} bytes, got {len(key)}")
        data = self._load()
        data["robots"][name] = {"key": bytes(key).hex(), "epoch": 0, "reserved": 0,
                                "paired": time.strftime("%Y-%m-%dT%H:%M:%S")}
        self._save(data)

    def forget(self, name: str) -> bool:
        data = self._load()
        found = data["robots"].pop(name, None) is not None
        if found:
            self._save(data)
        return found

    def reserve(self, name: str, count: int = COUNTER_BLOCK) -> int:
        """The first of ``count`` downlink counters now reserved on disk for ``name``."""
        data = self._load()
        entry = data["robots"][name]
        start = int(entry["reserved"])
        entry["reserved"] = start + count
        self._save(data)
        return start

    def note_epoch(self, name: str, epoch: int) -> None:
        data = self._load()
        if name in data["robots"] and epoch > data["robots"][name]["epoch"]:
            data["robots"][name]["epoch"] = int(epoch)
            self._save(data)

    def endpoint(self, name: str) -> StoredEndpoint | None:
        """The gateway's end of ``name``'s keyed link, or None if it is not paired."""
        data = self._load()
        entry = data["robots"].get(name)
        if entry is None:
            return None
        others = tuple(bytes.fromhex(e["key"]) for n, e in data["robots"].items() if n != name)
        return StoredEndpoint(self, name, bytes.fromhex(entry["key"]), int(entry["epoch"]), others)


class StoredEndpoint(Endpoint):
    """An :class:`Endpoint` whose downlink counters come from key-store reservations."""

    def __init__(
        self, store: KeyStore, name: str, key: bytes, epoch: int, others: tuple[bytes, ...]
    ):
        self._store, self._name = store, name
        start = store.reserve(name)
        super().__init__(key, "gateway", epoch=epoch, next_counter=start, others=others)
        self._limit = start + COUNTER_BLOCK

    def seal(self, message, seq: int):
        if self.next_counter >= self._limit:  # reserve the next block before using it
            self.next_counter = self._store.reserve(self._name)
            self._limit = self.next_counter + COUNTER_BLOCK
        return super().seal(message, seq)


def generate_key() -> bytes:
    return secrets.token_bytes(KEY_LEN)


def pair_robot(write: Callable[[bytes], None], read: Callable[[float], bytes], key: bytes, *,
               timeout_s: float = 8.0, clock: Callable[[], float] = time.monotonic) -> int:
    """Give a robot ``key`` over its USB serial (``write`` bytes to it, ``read(seconds)`` what
    it sent): PAIR frames every 0.2 s until an uplink frame authenticates under the key (an
    all-zero key forgets: until a plain HEARTBEAT arrives). Returns the robot's epoch (0 when
    forgetting); TimeoutError if it never answers (the robot must be booting: the firmware
    takes PAIR only in its first 5 s, and the A1 must be unplugged from D0)."""
    forgetting = not any(key)
    gw = None if forgetting else Endpoint(key, "gateway")
    decoder = wire.Decoder(open_secure=gw.open if gw else None)
    frame = wire.encode(wire.Pair(key))
    end = clock() + timeout_s
    next_send = clock()
    while clock() < end:
        if clock() >= next_send:
            write(frame)
            next_send = clock() + 0.2
        messages = decoder.feed(read(0.05))
        if gw is not None and gw.stats.accepted:
            return gw.epoch
        if forgetting and any(isinstance(m, wire.Heartbeat) for m in messages):
            return 0
    raise TimeoutError(
        "the robot did not answer: power-cycle or reset it and pair within 5 s of its boot "
        "(the A1 unplugged from D0)"
    )
