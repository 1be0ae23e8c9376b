"""Talks crypto_cmd (firmware/test/crypto/crypto_cmd.h) to the firmware's crypto: on the
host (build/host/crypto_tool, many requests per process) or on the ATmega328P under simavr
(build/crypto_test.elf through the UART). Used by tests/test_crypto.py and bench."""
from __future__ import annotations

import struct
import subprocess
from dataclasses import dataclass
from pathlib import Path

from backend.links.avr import AvrHarness, UartTx


@dataclass(frozen=True)
class Answer:
    op: str
    body: bytes
    cycles: int


def request(op: str, body: bytes) -> bytes:
    return op.encode() + struct.pack("<H", len(body)) + body


def parse_answers(data: bytes) -> list[Answer]:
    out, pos = [], 0
    while pos < len(data):
        op = chr(data[pos])
        (n,) = struct.unpack_from("<H", data, pos + 1)
        body = data[pos + 3 : pos + 3 + n]
        (cycles,) = struct.unpack_from("<I", data, pos + 3 + n)
        out.append(Answer(op, body, cycles))
        pos += 7 + n
    return out


def host_batch(tool: Path, requests: list[bytes]) -> list[Answer]:
    """All requests through one run of the host tool."""
    r = subprocess.run([str(tool)], input=b"".join(requests), capture_output=True, timeout=120)
    assert r.returncode == 0, r.stderr
    answers = parse_answers(r.stdout)
    assert len(answers) == len(requests)
    return answers


class AvrCrypto:
    """The crypto test ELF on simavr: one request at a time, answered with Timer1's cycles."""

    def __init__(self, elf: Path):
        self.h = AvrHarness(elf, watchdog_s=120)
        self._rx = b""
        self._await(1)
        assert self._rx[:1] == b"R", self._rx
        self._rx = self._rx[1:]

    def _await(self, n: int) -> None:
        for _ in range(2000):
            if len(self._rx) >= n:
                return
            self._rx += b"".join(e.data for e in self.h.run_for(0.005) if isinstance(e, UartTx))
        raise AssertionError(f"no answer from the MCU ({len(self._rx)} of {n} bytes)")

    def ask(self, op: str, body: bytes) -> Answer:
        self.h.uart_rx(request(op, body), self.h.cycle)
        self._await(3)
        (n,) = struct.unpack_from("<H", self._rx, 1)
        self._await(7 + n)
        (answer,) = parse_answers(self._rx[: 7 + n])
        self._rx = self._rx[7 + n :]
        return answer

    def close(self) -> None:
        self.h.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
