"""The mirror servo: an SG90-like hobby servo with 1° steps, a finite slew rate and ringing.

Model (all parameters documented in docs/simulator.md):
- a command is rounded to whole degrees (the servo's and the firmware's precision);
- from its angle at the command time the horn moves at `slew_deg_s` (≈ 600°/s for an SG90
  without load: 60° in 0.1 s) straight towards the target;
- on arrival it overshoots and rings as a damped oscillation, amplitude `overshoot` × the size
  of the move (at most `overshoot_max_deg`), decaying with `settle_tau_s`, at `ring_hz`;
- the settled angle is the target exactly (the pulse width is what the firmware reports).

`angle_at(t)` is vectorised and exact for any t after the oldest command kept (the last few
moves are kept, so t inside the current simulation step is always covered).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class _Move:
    t: float  # command time
    start_deg: float
    target_deg: float
    slew_deg_s: float

    @property
    def arrival(self) -> float:
        return self.t + abs(self.target_deg - self.start_deg) / self.slew_deg_s


class Servo:
    """A position servo commanded in whole degrees; `angle_at(t)` gives the horn's angle."""

    def __init__(
        self,
        angle_deg: float = 0.0,
        *,
        slew_deg_s: float = 600.0,
        overshoot: float = 0.05,
        overshoot_max_deg: float = 0.6,
        settle_tau_s: float = 0.008,
        ring_hz: float = 30.0,
    ):
        self.slew_deg_s = slew_deg_s
        self.overshoot = overshoot
        self.overshoot_max_deg = overshoot_max_deg
        self.settle_tau_s = settle_tau_s
        self.ring_hz = ring_hz
        a = float(round(angle_deg))
        self._moves: deque[_Move] = deque([_Move(-math.inf, a, a, slew_deg_s)], maxlen=8)

    @property
    def target_deg(self) -> float:
        """The angle last commanded (whole degrees)."""
        return self._moves[-1].target_deg

    @property
    def command_time(self) -> float:
        return self._moves[-1].t

    def command(self, angle_deg: float, t: float) -> float:
        """Command a new angle at time t (≥ the previous command); returns it rounded to 1°."""
        target = float(round(angle_deg))
        if target != self.target_deg:
            start = float(self.angle_at(np.array([t]))[0])
            self._moves.append(_Move(t, start, target, self.slew_deg_s))
        return target

    def angle_at(self, t) -> np.ndarray:
        """Horn angle in degrees at time(s) t (array-like → float64 array of its shape)."""
        t = np.asarray(t, dtype=np.float64)
        out = np.full(t.shape, self._moves[0].target_deg)
        if t.size == 0:
            return out
        # Only the move in force at min(t) and later ones matter (usually just one).
        t_min = float(t.min())
        first = max((i for i, m in enumerate(self._moves) if m.t <= t_min), default=0)
        for move in list(self._moves)[first:]:  # ≤ 8 moves, each vectorised over t
            after = t >= move.t
            if after.any():
                out = np.where(after, self._profile(move, t), out)
        return out

    def direction_at(self, t) -> np.ndarray:
        """Sign of the move in force at time(s) t: +1 up, −1 down, 0 before the first move.
        A servo with a dead-band stops short of its target on this side (backend.sim.rig_errors)."""
        t = np.asarray(t, dtype=np.float64)
        out = np.zeros(t.shape)
        for move in self._moves:
            if math.isfinite(move.t):
                out = np.where(
                    t >= move.t, math.copysign(1.0, move.target_deg - move.start_deg), out
                )
        return out

    def target_at(self, t) -> np.ndarray:
        """The target in force at time(s) t (whole degrees)."""
        t = np.asarray(t, dtype=np.float64)
        out = np.full(t.shape, self._moves[0].target_deg)
        for move in self._moves:
            out = np.where(t >= move.t, move.target_deg, out)
        return out

    def _profile(self, move: _Move, t: np.ndarray) -> np.ndarray:
        if not math.isfinite(move.t):
            return np.full(t.shape, move.target_deg)
        delta = move.target_deg - move.start_deg
        direction = math.copysign(1.0, delta)
        slewing = move.start_deg + direction * self.slew_deg_s * (t - move.t)
        since = np.maximum(t - move.arrival, 0.0)
        amplitude = min(self.overshoot * abs(delta), self.overshoot_max_deg)
        ringing = move.target_deg + direction * amplitude * np.exp(-since / self.settle_tau_s) \
            * np.sin(2 * math.pi * self.ring_hz * since)
        return np.where(t < move.arrival, slewing, ringing)


class FixedMirror:
    """A mirror that does not move (a rig without a servo, or the `rplidar://` link's --alpha)."""

    def __init__(self, angle_deg: float = 0.0):
        self.angle_deg = float(angle_deg)

    @property
    def target_deg(self) -> float:
        return self.angle_deg

    @property
    def command_time(self) -> float:
        return -math.inf

    def command(self, angle_deg: float, t: float) -> float:
        return self.angle_deg

    def angle_at(self, t) -> np.ndarray:
        return np.full(np.shape(t), self.angle_deg)
