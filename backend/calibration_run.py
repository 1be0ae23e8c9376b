"""Calibrating a robot's rig over its link: record the wall scans, write the fitted rig.

The command line is app/calibrate.py (`mirrorscan calibrate`). Each link is one *station*: the robot
parked in front of a flat wall (a second station at another distance lets the fit tell |OH| from the
servo's gain; docs/geometry.md §8). At each station the robot is sent a calibration scan (α 0…30° in
1° steps, interlaced, so the mirror moves both ways), the slices and planar scans of `--duration`
link seconds are recorded, and after the last station the rig is fitted (backend/calibration.py).
The output is the rig as a profile's ``[rig]`` table: JSON (``{"rig": {...}, "calibration":
{...}}``) or, for a .toml path, a ``[rig]`` table to paste into the robot profile.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from backend import protocol as p
from backend.calibration import Calibration, CalibrationRefused, Observations, rig_dict
from backend.geometry import MoveDirection

CALIBRATION_CONFIG = p.ScanConfig(
    beta_min_cdeg=-2000,
    beta_max_cdeg=2000,
    alpha_min_cdeg=0,
    alpha_max_cdeg=3000,
    alpha_step_cdeg=100,
    settle_ms=20,
    order=p.ScanOrder.INTERLACED,
    planar_every=1,
)
CONFIG_WAIT_S = 10.0  # link seconds for the robot to apply the calibration scan
_Q6 = 1.0 / 64.0


class SliceRecorder:
    """Taps a session's bytes: the slices (α, move direction, β, L) and planar samples that
    arrive once the calibration config is applied."""

    def __init__(self):
        self.decoder = p.Decoder()
        self.config_id: int | None = None
        self.recording = False
        self.started_t: float | None = None  # link time the calibration scan was applied
        self.last_t = 0.0
        self.moves = MoveDirection()
        self._mirrored: list[tuple] = []
        self._planar: list[tuple] = []

    def feed(self, data: bytes, t: float) -> None:
        self.last_t = t
        for m in self.decoder.feed(data):
            if isinstance(m, p.ConfigApplied) and m.config_id == self.config_id:
                self.recording = True
                self.started_t = t
            elif isinstance(m, p.ScanSlice) and self.recording:
                direction = self.moves.update(m.alpha_cmd_cdeg)
                beta, distance = _samples(m.samples, m.beta_start_q6)
                self._mirrored.append((m.alpha_meas_cdeg, direction, beta, distance))
            elif isinstance(m, p.PlanarScan) and self.recording:
                self._planar.append(_samples(m.samples, m.beta_start_q6))

    @property
    def slices(self) -> int:
        return len(self._mirrored)

    def observations(self) -> Observations:
        alpha, direction, beta, distance = [], [], [], []
        for alpha_cdeg, d, b, L in self._mirrored:
            alpha.append(np.full(b.size, math.radians(alpha_cdeg / 100)))
            direction.append(np.full(b.size, d, np.int8))
            beta.append(b)
            distance.append(L)
        def cat(parts, dtype=np.float64):
            return np.concatenate(parts) if parts else np.zeros(0, dtype)

        pb = cat([b for b, _ in self._planar])
        pd = cat([L for _, L in self._planar])
        far = np.abs(pb) >= math.radians(27)  # beyond the mirror's edge
        return Observations(
            alpha=cat(alpha),
            direction=cat(direction, np.int8),
            beta=cat(beta),
            distance=cat(distance),
            planar_beta=pb[far],
            planar_distance=pd[far],
        )


def _samples(samples: bytes, beta_start_q6: int) -> tuple[np.ndarray, np.ndarray]:
    """(β rad, L m) of a message's returns (no-return samples dropped)."""
    beta_q6, distance_mm = p.unpack_returns(samples, beta_start_q6)
    return np.radians(beta_q6 * _Q6), distance_mm / 1000.0


class LiveStation:
    """One station recorded from a running session (the terminal's, or one started here):
    taps its bytes, sends the calibration scan, and puts the previous scan back at the end.
    `progress()` may be polled from any thread."""

    def __init__(self, session, seconds: float):
        self.session = session
        self.seconds = float(seconds)
        self.recorder = SliceRecorder()
        self._previous = None
        self._forward = None
        self._asked_t = 0.0

    def start(self) -> None:
        session, recorder = self.session, self.recorder
        forward = self._forward = session.on_bytes

        def tap(data, t):
            recorder.feed(data, t)
            forward(data, t)

        self._previous = session.config_state().applied
        session.on_bytes = tap  # the link calls its sink's on_bytes: record, then as usual
        self._asked_t = session.link.clock()
        recorder.config_id = session.set_config(CALIBRATION_CONFIG)

    def progress(self) -> tuple[float, str]:
        r = self.recorder
        if not r.recording or r.started_t is None:  # recording: started_t is set
            return 0.0, "waiting for the robot to start the calibration scan"
        return min(1.0, (r.last_t - r.started_t) / self.seconds), f"{r.slices} slices recorded"

    @property
    def done(self) -> bool:
        return self.progress()[0] >= 1.0

    @property
    def stalled(self) -> bool:
        """The robot has not applied the calibration scan within CONFIG_WAIT_S."""
        return (
            not self.recorder.recording
            and self.session.link.clock() - self._asked_t > CONFIG_WAIT_S
        )

    def finish(self) -> Observations:
        """Stop recording (the session runs on as before) and return what was recorded."""
        if self._forward is not None:
            self.session.__dict__.pop("on_bytes", None)  # back to the class's method
            self._forward = None
            if self._previous is not None:
                self.session.set_config(self._previous)
        return self.recorder.observations()


def record_station(uri: str, seconds: float, link_options: dict, profile=None, out=None):
    """(observations, the session's mount) of one station: `seconds` of link time after the
    calibration config is applied."""
    from backend.gateway import Gateway

    out = out or sys.stderr
    gateway = Gateway()
    try:
        session = gateway.connect(uri, start=False, profile=profile, **link_options)
        station = LiveStation(session, seconds)
        link = session.link
        session.start()
        station.start()
        shown = -1.0
        while not station.done:
            if link.wait(0.1) or station.stalled:
                break
            fraction, text = station.progress()
            if fraction - shown >= 0.2:
                shown = fraction
                print(
                    f"mirrorscan calibrate: {uri}: {fraction * 100:3.0f} %, {text}",
                    file=out,
                    flush=True,
                )
        if not station.recorder.recording:
            raise CalibrationRefused(
                f"{uri}: the robot did not start the calibration scan within {CONFIG_WAIT_S:g} s"
            )
        return station.finish(), session.mount
    finally:
        gateway.close()


def write_result(path: str, cal: Calibration) -> None:
    rig = rig_dict(cal.mount)
    if path.endswith(".toml"):
        lines = [
            f"# mirrorscan calibrate: rms {cal.rms_before_mm:.1f} mm → "
            f"{cal.rms_after_mm:.1f} mm off the wall",
            "[rig]",
        ]
        for key, value in rig.items():
            text = ("true" if value else "false") if isinstance(value, bool) else repr(float(value))
            lines.append(f"{key} = {text}")
        Path(path).write_text("\n".join(lines) + "\n")
    else:
        Path(path).write_text(
            json.dumps({"rig": rig, "calibration": _plain(cal.report())}, indent=2) + "\n"
        )


def _plain(value):
    """JSON-ready: NumPy scalars → floats."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value
