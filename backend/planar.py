"""The latest complete 360° planar rotation of one robot, built into points on demand.

The link thread files each PLANAR_SCAN chunk as it came (:meth:`PlanarRotations.add`, with the
pose it arrived with); a rotation is published whole when a chunk of the next rotation arrives
or a chunk is flagged last. Its points — one unpack, one ``Mount.planar_from_samples``,
``to_odom`` per run of chunks that arrived with the same pose — are built by the first
:meth:`~PlanarRotations.get` after a new rotation, on the reader's thread.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from backend import protocol as p
from backend.geometry import Mount, to_odom

_Q6_F32 = np.float32(math.pi / (180.0 * 64.0))  # 1/64 degree → radians
_MM_F32 = np.float32(0.001)

Pose = tuple[float, float, float]
Chunk = tuple[bytes, int, Pose]  # (samples, beta_start_q6, pose at arrival)


@dataclass(frozen=True)
class Scan:
    """One complete planar rotation.  Its arrays are read-only, so it is shared, never copied."""

    xyz: np.ndarray  # (N, 3) float32
    t: float  # capture time of the rotation's first chunk, link clock
    rotation: int  # the LIDAR's rotation counter


class PlanarRotations:
    """The latest complete planar rotation, kept as the robot sent it; points on demand.

    ``get()`` → :class:`Scan` (read-only float32 points in the odometry frame)
    or None; ``clear()``. A rotation nobody reads (a fleet robot between two perception
    updates, the 6–12 rotations a second no view draws) costs no reconstruction at all. The
    points are bit for bit those that building each chunk as it came would give.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._latest: Scan | None = None
        self._raw: tuple[list[Chunk], Mount, float, int] | None = None  # published, not built
        # the rotation being collected (link thread only)
        self._chunks: list[Chunk] = []
        self._rotation: int | None = None
        self._t = 0.0

    def add(
        self,
        samples: bytes,
        beta_start_q6: int,
        pose: Pose,
        rotation: int,
        t: float,
        last: bool,
        mount: Mount,
    ) -> bool:
        """File one chunk of a rotation (link thread); True if a rotation was published."""
        published = False
        if self._rotation is not None and rotation != self._rotation:
            self._publish(mount)
            published = True
        if self._rotation is None:
            self._rotation, self._t = int(rotation), float(t)
        self._chunks.append((samples, beta_start_q6, pose))
        if last:
            self._publish(mount)
            published = True
        return published

    def _publish(self, mount: Mount) -> None:
        chunks, self._chunks = self._chunks, []
        rotation, self._rotation = self._rotation, None
        assert rotation is not None
        self.publish(chunks, mount, self._t, rotation)

    def publish(self, chunks: list[Chunk], mount: Mount, t: float, rotation: int) -> None:
        """A complete rotation: [(samples, beta_start_q6, pose at arrival), …] (link thread)."""
        with self._lock:
            self._raw = (chunks, mount, float(t), int(rotation))

    def get(self) -> Scan | None:
        """The latest complete rotation (built now if new), or None before the first one."""
        with self._lock:
            raw, self._raw = self._raw, None
            if raw is not None:
                self._latest = Scan(rotation_points(raw[0], raw[1]), raw[2], raw[3])
            return self._latest

    def clear(self) -> None:
        """Forget the published rotation and the one being collected."""
        with self._lock:
            self._raw = None
            self._latest = None
        self._chunks = []
        self._rotation = None


def rotation_points(chunks: list[Chunk], mount: Mount) -> np.ndarray:
    """Odometry-frame points (read-only float32 (N, 3)) of a rotation's planar chunks."""
    beta_q6, distance_mm, kept_per_chunk = p.unpack_chunks([(c[0], c[1]) for c in chunks])
    beta = beta_q6.astype(np.float32) * _Q6_F32
    distance = distance_mm.astype(np.float32) * _MM_F32
    robot_xyz = mount.planar_from_samples(beta, distance)
    pose = chunks[0][2]
    if all(c[2] == pose for c in chunks):
        xyz = to_odom(robot_xyz, *pose)
    else:  # the pose changed during the rotation: each run of chunks with its own
        kept = np.cumsum([0, *kept_per_chunk])
        parts, k = [], 0
        while k < len(chunks):
            j = k
            while j < len(chunks) and chunks[j][2] == chunks[k][2]:
                j += 1
            parts.append(to_odom(robot_xyz[kept[k] : kept[j]], *chunks[k][2]))
            k = j
        xyz = np.concatenate(parts)
    xyz = np.ascontiguousarray(xyz, dtype=np.float32).reshape(-1, 3)
    xyz.flags.writeable = False
    return xyz
