"""The session's counters (`Counters`, link thread) and what the GUI reads (`SessionStats`)."""
from __future__ import annotations

import collections
import math
import threading
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from backend.session.robot import RobotSession

LATENCY_WINDOW = 1000           # batches kept for latency percentiles
RATE_WINDOW_S = 2.0             # slices/s and samples/s over this much link clock


@dataclass(frozen=True)
class SessionStats:
    frames: int = 0                  # good frames decoded
    frames_lost: int = 0             # sequence gaps
    frames_corrupt: int = 0          # bad header / CRC / length
    frames_unknown: int = 0          # good CRC, unknown type
    discarded_bytes: int = 0         # bytes skipped hunting for a frame start
    bytes_received: int = 0
    slices: int = 0
    samples: int = 0                 # slice samples, no-returns included
    points: int = 0                  # 3D points stored (no-returns dropped)
    sweeps: int = 0                  # first-of-sweep flags seen
    planar_scans: int = 0            # complete planar rotations
    planar_points: int = 0           # points in the latest planar rotation
    perception_updates: int = 0      # perception updates run (verdicts produced)
    bytes_per_sample_wire: float = 0.0   # slice frame bytes / slice samples
    latency_ms_p50: float = 0.0      # on_bytes entry → points stored, per batch with slices
    latency_ms_p99: float = 0.0
    # on_bytes entry → obstacle verdict published, per batch that ran perception
    verdict_ms_p50: float = 0.0
    verdict_ms_p99: float = 0.0
    sweep_time_s: float = 0.0        # between the last two sweep starts, link clock
    slices_per_s: float = 0.0
    samples_per_s: float = 0.0
    robot_errors: int = 0            # ERROR messages from the robot
    loss_bursts: int = 0             # seq gaps of >= 2 frames at once (a second reader on the port)
    since_last_frame_s: float = math.inf
    lidar_mode: str = ""             # the scan mode of a link reading a LIDAR itself (rplidar://)
    lidar_samples_per_s: float = 0.0  # the samples per second that link decodes
    link_secured: bool = False       # the robot is paired: "link not secured" otherwise
    link_accepted: int = 0           # authenticated frames from the robot
    # frames refused, by reason (security.REASONS)
    link_refused: dict = field(default_factory=dict)
    # the robot's own count of our frames it refused (LINK_SECURITY)
    robot_refused: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return asdict(self)


class Counters:
    """What the link thread counts. Plain ints are written by the link thread only; the
    windows (`latency_ms`, `verdict_ms`, `rate`) are also read by other threads, so they are
    appended to under the session's state lock."""

    def __init__(self, lock: threading.Lock):
        self._lock = lock
        self.slices = 0
        self.samples = 0
        self.points_stored = 0
        self.slice_wire_bytes = 0
        self.sweeps = 0
        self.last_sweep_t: float | None = None
        self.sweep_time = 0.0
        self.planar_scans = 0
        self.perception_updates = 0
        self.robot_errors = 0
        self.latency_ms: collections.deque[float] = collections.deque(maxlen=LATENCY_WINDOW)
        self.verdict_ms: collections.deque[float] = collections.deque(maxlen=LATENCY_WINDOW)
        self.rate: collections.deque[tuple[float, int]] = collections.deque(maxlen=4096)

    def add_rate(self, t: float, samples: int) -> None:
        with self._lock:
            self.rate.append((t, samples))

    def add_latency(self, ms: float) -> None:
        with self._lock:
            self.latency_ms.append(ms)

    def add_verdict(self, ms: float) -> None:
        with self._lock:
            self.verdict_ms.append(ms)


def session_stats(session: RobotSession) -> SessionStats:
    """The counters of `session`, its decoder's and its link's, as one `SessionStats`."""
    counters = session.counters
    d = session.dispatch.decoder.stats
    with session._lock:  # the link thread appends to these deques
        latency = np.array(counters.latency_ms, dtype=float)
        verdict = np.array(counters.verdict_ms, dtype=float)
        rate = list(counters.rate)
        robot_link = session.reports.robot_link
    p50, p99 = np.percentile(latency, [50, 99]) if len(latency) else (0.0, 0.0)
    v50, v99 = np.percentile(verdict, [50, 99]) if len(verdict) else (0.0, 0.0)
    now = session._now
    recent = [(t, n) for t, n in rate if t > now - RATE_WINDOW_S]
    span = min(RATE_WINDOW_S, max(now - recent[0][0], 1e-9)) if recent else 0.0
    latest = session.planar.get()
    last = session._last_frame_t
    lidar = getattr(session.link, "lidar_stats", lambda: None)()
    security = session.link_security
    samples = counters.samples
    loss_bursts = session.dispatch.loss_bursts
    return SessionStats(
        frames=d.frames, frames_lost=d.lost_frames, frames_corrupt=d.bad_frames,
        frames_unknown=d.unknown_frames, discarded_bytes=d.discarded_bytes,
        bytes_received=d.bytes, slices=counters.slices, samples=samples,
        points=counters.points_stored, sweeps=counters.sweeps,
        planar_scans=counters.planar_scans,
        planar_points=0 if latest is None else len(latest.xyz),
        perception_updates=counters.perception_updates,
        bytes_per_sample_wire=counters.slice_wire_bytes / samples if samples else 0.0,
        latency_ms_p50=float(p50), latency_ms_p99=float(p99),
        verdict_ms_p50=float(v50), verdict_ms_p99=float(v99),
        sweep_time_s=counters.sweep_time,
        slices_per_s=len(recent) / span if span else 0.0,
        samples_per_s=sum(n for _, n in recent) / span if span else 0.0,
        robot_errors=counters.robot_errors,
        loss_bursts=0 if loss_bursts is None else loss_bursts.bursts,
        since_last_frame_s=math.inf if last is None else max(0.0, now - last),
        lidar_mode=lidar.mode if lidar else "",
        lidar_samples_per_s=lidar.samples_per_s if lidar else 0.0,
        link_secured=security is not None,
        link_accepted=security.stats.accepted if security else 0,
        link_refused={k: v for k, v in security.stats.as_dict().items() if k != "accepted"}
        if security else {},
        robot_refused={} if robot_link is None else {
            k: getattr(robot_link, k) for k in ("bad_tag", "replayed", "too_old", "unsecured")},
    )
