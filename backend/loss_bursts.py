"""Frames that vanish in bursts: the signature of a second program reading the robot's port.

Two readers on one tty share its bytes: each read() takes whatever has arrived, so the bytes
the other program reads never reach us — whole runs of them, several frames at once. Line
noise looks different: a flipped bit spoils one frame (its CRC fails) and the decoder picks
up the very next one, so each loss is a gap of exactly one seq number; two adjacent frames
are hit only as often as two flips land next to each other.

`LossBurstDetector` is fed the decoder's seq gaps (`protocol.Decoder.gaps`, frames missing
per gap) and says when, over the last `window_s` seconds, at least `min_bursts` gaps were
`burst_frames` or more wide *and* such bursts make up at least `min_share` of all the
gaps there — frames vanish in bursts while the rest of the stream is clean. A single long
gap (a stall, a reconnect, a robot reboot restarting its seq) is one burst, not enough.
It warns at most once per `repeat_s`. No I/O, no clock of its own: times are the link clock.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class BurstWarning:
    missing: int     # frames missing in the window's bursts
    bursts: int      # how many bursts
    span_s: float    # from the first of them to the last

    def text(self, port: str) -> str:
        return (f"frames are vanishing in bursts ({self.missing} missing in {self.span_s:.1f} s): "
                f"another program may be reading {port}")


class LossBurstDetector:
    def __init__(self, window_s: float = 2.0, burst_frames: int = 2, min_bursts: int = 3,
                 min_share: float = 0.25, repeat_s: float = 30.0):
        self.window_s = window_s
        self.burst_frames = burst_frames
        self.min_bursts = min_bursts
        self.min_share = min_share
        self.repeat_s = repeat_s
        # (t, frames missing)
        self._gaps: collections.deque[tuple[float, int]] = collections.deque()
        self._last_warning_t = -math.inf
        self.bursts = 0      # every burst so far (for SessionStats)
        self.warnings = 0

    def feed(self, gaps: list[int], t: float) -> BurstWarning | None:
        """The gaps one decoder feed found at link time t; a warning when it is due."""
        if not gaps:
            return None
        window = self._gaps
        for gap in gaps:
            window.append((t, gap))
            if gap >= self.burst_frames:
                self.bursts += 1
        while window and window[0][0] < t - self.window_s:
            window.popleft()
        bursts = [(when, gap) for when, gap in window if gap >= self.burst_frames]
        if (len(bursts) < self.min_bursts or len(bursts) < self.min_share * len(window)
                or t - self._last_warning_t < self.repeat_s):
            return None
        self._last_warning_t = t
        self.warnings += 1
        return BurstWarning(
            sum(gap for _, gap in bursts), len(bursts), bursts[-1][0] - bursts[0][0]
        )
