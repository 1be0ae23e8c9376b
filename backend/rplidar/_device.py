"""The device side's parser: the host's byte stream -> :class:`Request` s (emulator, A1 model)."""

from __future__ import annotations

from ._protocol import A1_COMMANDS, SYNC, Request, _xor


class DeviceParser:
    """The host's byte stream -> :class:`Request` s, for a device (emulator, A1 model).

    Only A1 commands are returned; a well-formed request for anything else (e.g. the
    accessory-board motor PWM ``A5 F0 02 94 02 C1``) is counted in ``ignored_requests``. Bytes
    outside a request and payload requests with a bad checksum count in ``dropped_bytes``;
    after a bad checksum only the ``A5`` is dropped, so a request hidden behind it is found.
    """

    def __init__(self) -> None:
        self.dropped_bytes = 0
        self.ignored_requests = 0
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[Request]:
        buf = self._buf
        buf += data
        out: list[Request] = []
        pos = 0
        while True:
            start = buf.find(SYNC, pos)
            if start < 0:
                self.dropped_bytes += len(buf) - pos
                pos = len(buf)
                break
            self.dropped_bytes += start - pos
            pos = start
            if pos + 2 > len(buf):
                break
            cmd = buf[pos + 1]
            if cmd == SYNC:  # "A5 A5": the first one was noise
                self.dropped_bytes += 1
                pos += 1
                continue
            if cmd & 0x80:
                if pos + 3 > len(buf):
                    break
                end = pos + 3 + buf[pos + 2] + 1
                if end > len(buf):
                    break
                if _xor(buf[pos : end - 1]) != buf[end - 1]:
                    self.dropped_bytes += 1
                    pos += 1
                    continue
                req = Request(cmd, bytes(buf[pos + 3 : end - 1]))
            else:
                end = pos + 2
                req = Request(cmd)
            if cmd in A1_COMMANDS:
                out.append(req)
            else:
                self.ignored_requests += 1
            pos = end
        del buf[:pos]
        return out
