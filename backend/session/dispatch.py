"""Decoded-message dispatch: bytes → protocol.Decoder → messages → the part that handles each.

    ScanSlice  ─► Mount.odom_points_from_samples (pose folded in) ─► PointBuffer
    PlanarScan ─► PlanarRotations (per rotation, on first read: planar_from_samples, to_odom)
    ConfigApplied ─► ConfigRoundTrip;  Heartbeat / Telemetry / LinkSecurity / Odometry / Error
    ─► RobotReports

A keyed robot's plain frames are refused (scans excepted: the firmware sends them plain), and
on a stream link sequence gaps go to a LossBurstDetector (a second reader on the port).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from backend import protocol as p
from backend.geometry import MoveDirection
from backend.links.base import StreamLink
from backend.loss_bursts import LossBurstDetector
from backend.points import KIND_MIRRORED

if TYPE_CHECKING:
    from backend.session.robot import RobotSession

_CDEG = math.pi / 18000.0       # centidegrees → radians
_Q6 = math.pi / (180.0 * 64.0)  # 1/64 degree → radians
_Q6_F32 = np.float32(_Q6)
_MM_F32 = np.float32(0.001)
# Bytes a plain SCAN_SLICE frame costs besides its samples: framing (8) + slice header (10).
_SLICE_FRAME_OVERHEAD = p.PLAIN_OVERHEAD + p.ScanSlice._HEADER.size
# Flag bits as plain ints: `int & IntFlag` goes through enum's Python-level __and__.
_FIRST_OF_SWEEP = int(p.SliceFlag.FIRST_OF_SWEEP)
_LAST_CHUNK = int(p.PlanarFlag.LAST_CHUNK)


class Dispatch:
    """One session's decoder and the routing of what it decodes (link thread)."""

    def __init__(self, session: RobotSession):
        self._s = session
        security = session.link_security
        self.decoder = p.Decoder(open_secure=security.open if security else None)
        # a port another program also reads loses frames in bursts (serial, tcp bridges)
        self.loss_bursts = LossBurstDetector() if isinstance(session.link, StreamLink) else None
        self._alpha_move = MoveDirection()  # the servo's last move, for a calibrated dead-band
        reports = session.reports
        self._handlers: dict[type, Callable[[Any, float], None]] = {
            p.ScanSlice: self._on_slice,
            p.PlanarScan: self._on_planar,
            p.ConfigApplied: session.scan_config.on_applied,
            p.Heartbeat: reports.on_heartbeat,
            p.Telemetry: reports.on_telemetry,
            p.LinkSecurity: reports.on_link_security,
            p.Odometry: reports.on_odometry,
            p.Error: reports.on_error,
        }

    def decode(self, data: bytes, t: float) -> list:
        """The messages `data` completes that this robot may send."""
        decoder = self.decoder
        messages = decoder.feed(data)
        s = self._s
        s.link_key.look(t)
        security = s.link_security
        if security is not None:  # a keyed robot: its plain frames are not its own
            kept = [m for m, secured in zip(messages, decoder.secured, strict=True)
                    if secured or isinstance(m, (p.ScanSlice, p.PlanarScan))]
            for _ in range(len(messages) - len(kept)):
                security.reject_unsecured()
            messages = kept
        if decoder.gaps and self.loss_bursts is not None:
            self._on_gaps(self.loss_bursts, decoder.gaps, t)
        return messages

    def route(self, messages: list, t: float) -> bool:
        """Each message to its handler; True if slices were among them."""
        counters = self._s.counters
        slices_before = counters.slices
        handlers = self._handlers
        for message in messages:
            handler = handlers.get(type(message))
            if handler is not None:
                handler(message, t)
        return counters.slices != slices_before

    def _on_gaps(self, detector: LossBurstDetector, gaps: list[int], t: float) -> None:
        warning = detector.feed(gaps, t)
        if warning is not None:
            s = self._s
            port = getattr(s.link, "port", None) or s.link.uri
            s._event("error", warning.text(port), t=t, missing=warning.missing,
                     bursts=warning.bursts)

    def _on_slice(self, m: p.ScanSlice, t: float) -> None:
        s = self._s
        c = s.counters
        samples = m.samples
        n = len(samples) // p.SAMPLE_LEN
        c.slices += 1
        direction = self._alpha_move.update(m.alpha_cmd_cdeg)
        c.samples += n
        c.slice_wire_bytes += _SLICE_FRAME_OVERHEAD + len(samples)
        c.add_rate(t, n)
        if m.flags & _FIRST_OF_SWEEP:
            c.sweeps += 1
            if c.last_sweep_t is not None:
                c.sweep_time = t - c.last_sweep_t
            c.last_sweep_t = t
        if n == 0:
            return
        beta_q6, distance_mm = p.unpack_returns(samples, m.beta_start_q6)
        kept = distance_mm.size
        if not kept:
            return
        # the int → float32 cast then the float32 product, as .astype(float32) * float32(…)
        beta = np.multiply(beta_q6, _Q6_F32, dtype=np.float32, casting="unsafe")
        distance = np.multiply(distance_mm, _MM_F32, dtype=np.float32, casting="unsafe")
        # straight to the odometry frame: the pose folded into the mount's map (one kernel)
        xyz = s.mount.odom_points_from_samples(m.alpha_meas_cdeg * _CDEG, beta, distance,
                                               s.reports.pose, direction)
        s.points.append(xyz, t, sweep=c.sweeps, kind=KIND_MIRRORED)
        c.points_stored += kept

    def _on_planar(self, m: p.PlanarScan, t: float) -> None:
        # A rotation comes in chunks (four at the default config) but only the whole rotation
        # is ever published: keep each chunk's samples and the pose it arrived with, and turn
        # them into points once, when the rotation is complete — one unpack and one
        # reconstruction per rotation instead of per chunk, the same points (each chunk still
        # goes to the odometry frame with its own pose).
        s = self._s
        last = bool(m.flags & _LAST_CHUNK)
        published = s.planar.add(m.samples, m.beta_start_q6, s.reports.pose, m.rotation, t, last,
                                 s.mount)
        if last:
            s.counters.planar_scans += 1
        if published and s.hub is None and s.perception_cadence.idle_period_s is None:
            # the terminal's set-up: perception reads every rotation anyway, so build it now,
            # between frames, rather than inside the next slice's perception update (verdict)
            s.planar.get()
