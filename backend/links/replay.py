"""`replay://capture.bin` — a raw capture (backend.recording) played back as a robot.

    replay://capture.bin?speed=1     relative path; replay:///abs/path/capture.bin too
    options: speed=X (1 = as recorded, "max" or 0 = as fast as possible)

The received ('R') chunks are handed to the session at their recorded link-clock times, the
session is ticked every 10 ms of replay clock, and `clock()` is the recorded clock — so a
replayed session decodes exactly the frames the live one did. What the session writes is
discarded (there is no robot to hear it). At the end of the capture the link ends by itself;
a damaged capture is reported (state LOST, detail with the byte offset), not raised.
The rig geometry recorded in the capture's header becomes the link's `mount`, so the replayed
session reconstructs with the same mount as the live one.
"""
from __future__ import annotations

from backend.recording import RX, CaptureError, CaptureReader

from .base import TICK_S, Link, LinkError, LinkState, Pacer
from .sim import parse_speed


def _recorded_mount(meta: dict):
    """The rig the capture was made with (written by RobotSession.start_capture), or None."""
    from backend.geometry import Mount

    try:
        return Mount(**meta["mount"])
    except (KeyError, TypeError, ValueError):
        return None


class ReplayLink(Link):
    scheme = "replay"

    def __init__(self, uri: str, reader: CaptureReader, speed: float = 1.0):
        super().__init__(uri)
        self.path = reader.path
        self.meta = reader.meta
        self.mount = _recorded_mount(reader.meta)
        self._reader = reader
        self._chunks = iter(reader)
        self._pacer = Pacer(speed)
        self._pending = self._next_chunk()  # the first chunk fixes the replay clock's start
        self._t = self._pending.t if self._pending is not None else 0.0
        self.discarded_write_bytes = 0

    @classmethod
    def from_uri(cls, uri, parts, options) -> "ReplayLink":
        path = parts.netloc + parts.path
        if not path:
            raise LinkError(f"no capture file in {uri!r} (expected replay://capture.bin)")
        speed = parse_speed(options.get("speed", 1))
        try:
            reader = CaptureReader(path)
            return cls(uri, reader, speed)
        except CaptureError as exc:
            raise LinkError(str(exc)) from None

    def _next_chunk(self):
        """The next received chunk; raises CaptureError at damage."""
        for chunk in self._chunks:
            if chunk.direction == RX:
                return chunk
        return None

    def clock(self) -> float:
        return self._t

    def write(self, data: bytes) -> None:
        self.discarded_write_bytes += len(data)

    def _close_transport(self) -> None:
        self._reader.close()

    def _run(self) -> None:
        self._set_state(LinkState.CONNECTED, f"replaying {self.path}")
        self._end_detail = "end of capture"
        while not self._should_stop():
            wait = self._pacer.delay(self._t)
            if wait:
                self._stop.wait(wait)
                continue
            try:
                while self._pending is not None and self._pending.t <= self._t:
                    self._emit_bytes(self._pending.data, self._pending.t)
                    self._pending = self._next_chunk()
            except CaptureError as exc:
                self._set_state(LinkState.LOST, str(exc))
                self._end_detail = "capture damaged"
                return
            if self._pending is None:
                self._tick(self._t)
                return
            self._t += TICK_S
            self._tick(self._t)
