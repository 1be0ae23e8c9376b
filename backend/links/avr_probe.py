"""Watching the real firmware on simavr from the gateway's side: the host end of a keyed link
fed with an `AvrHarness`'s UART events, and where the ELF's RAM ends (the stack's floor).
Used by the keyed-firmware tests and bench/firmware_security.py."""
from __future__ import annotations

import subprocess

from backend import protocol as wire
from backend.security import Endpoint

from .avr import UartTx


class GatewayEnd:
    """The gateway's end of a keyed link (an `Endpoint` in the "gateway" role) and its
    decoder; records the (epoch, counter) of each uplink frame that authenticated."""

    def __init__(self, key: bytes, **kw):
        self.end = Endpoint(key, "gateway", **kw)
        self.nonces: list[tuple[int, int]] = []
        self.decoder = wire.Decoder(open_secure=self._open)
        self.encoder = wire.Encoder()
        self.log: list = []

    def _open(self, frame, aad):
        plain = self.end.open(frame, aad)
        if plain is not None:
            self.nonces.append((self.end.epoch, frame.counter))
        return plain

    def feed(self, events) -> None:
        for ev in events:
            if isinstance(ev, UartTx):
                self.log += self.decoder.feed(ev.data)

    def sealed(self, *messages) -> bytes:
        return b"".join(self.encoder.encode(self.end.seal(m, self.encoder.seq)) for m in messages)

    def of(self, cls) -> list:
        return [m for m in self.log if isinstance(m, cls)]


def heap_start(elf) -> int:
    """The first RAM byte after .data, .bss and .noinit (where the stack may grow to)."""
    out = subprocess.run(["avr-objdump", "-h", str(elf)], capture_output=True, text=True,
                         check=True).stdout
    ends = [int(f[3], 16) + int(f[2], 16) for f in (line.split() for line in out.splitlines())
            if len(f) > 3 and f[1] in (".data", ".bss", ".noinit")]
    return max(ends) & 0xFFFF
