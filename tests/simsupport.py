"""Test helpers for the virtual robot: a probe that drives a VirtualRobot directly (no session,
no link, no gateway) and synthetic A1 samples."""
from __future__ import annotations

import numpy as np

from backend import protocol as wire
from backend.sim.lidar import A1Samples


class RobotProbe:
    """Sends messages to a robot and collects (time, message) of what comes back."""

    def __init__(self, robot):
        self.robot = robot
        self.encoder = wire.Encoder()
        self.decoder = wire.Decoder()
        self.log: list[tuple[float, object]] = []

    def send(self, *messages) -> None:
        self.robot.receive(b"".join(self.encoder.encode(m) for m in messages))

    def run(self, seconds: float, dt: float = 0.01, each_step=None) -> list:
        """Step for `seconds` of simulated time; `each_step(t)` may send; returns new messages."""
        start = len(self.log)
        for _ in range(int(round(seconds / dt))):
            if each_step is not None:
                each_step(self.robot.time)
            out = self.robot.step(dt)
            self.log += [(self.robot.time, m) for m in self.decoder.feed(out)]
        return [m for _, m in self.log[start:]]

    def of(self, cls, since: int = 0) -> list:
        return [m for _, m in self.log[since:] if isinstance(m, cls)]

    def timed(self, cls) -> list[tuple[float, object]]:
        return [(t, m) for t, m in self.log if isinstance(m, cls)]


def synthetic_samples(
    t0: float, t1: float, rate_hz: float, rotation_hz: float, distance_m: float = 2.0
) -> A1Samples:
    """Evenly spaced A1 samples (no noise) between t0 and t1, rotation 0° at t = 0."""
    k = np.arange(np.ceil(t0 * rate_hz), np.ceil(t1 * rate_hz))
    t = k / rate_hz
    turns = t * rotation_hz
    angle = (turns % 1.0) * 360.0
    start = np.r_[True, np.diff(np.floor(turns)) > 0] if t.size else np.zeros(0, bool)
    if t.size and t0 > 0:
        start[0] = np.floor(turns[0]) > np.floor((k[0] - 1) / rate_hz * rotation_hz)
    return A1Samples(
        t,
        start,
        np.full(t.size, 30, np.uint8),
        np.round(angle * 64).astype(np.uint16) % 23040,
        np.full(t.size, int(distance_m * 4000), np.uint16),
    )
