"""The session's end of the wire: frames out (sealed, spaced, in seq order) and the capture.

`send` may be called from any thread; the seq order of the frames is their write order. On a
secured link SECURE frames go out SECURE_SPACING_S apart (the MCU opens one at a time,
docs/security.md "Spacing"): a command that comes sooner waits in a queue a tick sends from,
only the newest DRIVE and HEARTBEAT are kept there (never a stale DRIVE), ESTOP never waits.
The capture, if one runs, records every byte received (`record_rx`) and sent.
"""
from __future__ import annotations

import collections
import math
import threading
from typing import TYPE_CHECKING

from backend import protocol as p
from backend.recording import RX, TX, CaptureWriter
from backend.session.timing import TIMER_SLACK_S

if TYPE_CHECKING:
    from backend.session.robot import RobotSession

SECURE_SPACING_S = 0.010   # SECURE frames this far apart: the MCU opens one at a time


class Wire:
    """Frames to the robot and the capture of both directions, for one session."""

    def __init__(self, session: RobotSession):
        self._s = session
        self.encoder = p.Encoder()
        self._send_lock = threading.Lock()      # seq order == write order, from any thread
        self._secure_queue: collections.deque = collections.deque()  # waiting for the spacing
        self._secure_next_t = -math.inf
        self.capture: CaptureWriter | None = None

    def send(self, message) -> None:
        s = self._s
        with self._send_lock:
            queued = False
            if s.link_security is not None:
                now = s.link.clock()
                if ((self._secure_queue or now < self._secure_next_t)
                        and not isinstance(message, p.EStop)):
                    if isinstance(message, (p.Drive, p.Heartbeat)):  # the newest one only
                        kept = [m for m in self._secure_queue if type(m) is not type(message)]
                        self._secure_queue = collections.deque(kept)
                    self._secure_queue.append(message)  # a tick at _secure_next_t sends it
                    queued = True
                else:
                    self._secure_next_t = now + SECURE_SPACING_S
            if not queued:
                self._write(message)
                return
        s._tick_soon()  # a sleeping link learns the new due time

    def send_spaced(self, t: float) -> None:
        """The next queued SECURE frame, if its spacing is over (link thread, every tick)."""
        with self._send_lock:
            if self._secure_queue and t + TIMER_SLACK_S >= self._secure_next_t:
                self._secure_next_t = t + SECURE_SPACING_S
                self._write(self._secure_queue.popleft())

    def switch_security(self, endpoint) -> None:
        """A new link key (`endpoint`, or None: unsecured) from the next frame on; SECURE
        frames waiting for their spacing are dropped (sealed with the old key they are lost)."""
        with self._send_lock:
            self._s.link_security = endpoint
            self._secure_queue.clear()
            self._secure_next_t = -math.inf

    def due(self) -> float | None:
        """The link time the next queued frame may go, or None if none waits."""
        return self._secure_next_t if self._secure_queue else None

    def _write(self, message) -> None:  # under _send_lock
        s = self._s
        security = s.link_security
        if security is not None:
            message = security.seal(message, self.encoder.seq)
        frame = self.encoder.encode(message)
        s.link.write(frame)
        capture = self.capture
        if capture is not None and not capture.write(TX, s.link.clock(), frame):
            self.capture_failed(capture)

    # -- capture ----------------------------------------------------------------------------
    def record_rx(self, data: bytes, t: float) -> None:
        capture = self.capture
        if capture is not None and not capture.write(RX, t, data):
            self.capture_failed(capture)

    def share_messages(self, messages: list, t: float) -> None:
        """A recorder that derives its channels from decoded messages (`on_messages`) gets
        each batch after the session's handlers, so it needs no decoder of its own."""
        shared = getattr(self.capture, "on_messages", None)
        if shared is not None:
            shared(messages, t)

    def start_capture(self, writer: CaptureWriter) -> None:
        old, self.capture = self.capture, writer
        if old is not None:
            old.close()

    def stop_capture(self) -> None:
        writer, self.capture = self.capture, None
        if writer is not None:
            writer.close()

    def capture_failed(self, writer: CaptureWriter) -> None:
        """The capture could not be written (disk full …): report once, carry on without it."""
        if self.capture is writer:
            self.capture = None
            self._s._event("error", writer.error or f"capture {writer.path} stopped")
