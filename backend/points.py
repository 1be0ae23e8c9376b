"""Bounded, thread-safe point storage.

* :class:`PointBuffer` — a ring buffer of points in the odometry frame: preallocated NumPy
  arrays, so memory stays flat however long the robot runs.  The link thread appends; the GUI
  or perception thread takes copies with :meth:`PointBuffer.snapshot`.

Point kinds: :data:`KIND_MIRRORED` (3D, via the mirror) and :data:`KIND_PLANAR` (scan plane).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

KIND_MIRRORED = 0
KIND_PLANAR = 1


@dataclass(frozen=True)
class PointSet:
    """Points and their per-point attributes, all of the same length; the arrays are copies."""

    xyz: np.ndarray  # (N, 3) float32, odometry frame, metres
    t: np.ndarray  # (N,) float64, capture time on the link clock, seconds
    sweep: np.ndarray  # (N,) uint32, sweep counter
    kind: np.ndarray  # (N,) uint8, KIND_MIRRORED or KIND_PLANAR
    #: how many points these were strided from (snapshot's max_points); None = not strided
    strided_from: int | None = None

    def __len__(self) -> int:
        return len(self.t)

    @property
    def represented(self) -> int:
        """Points this set stands for: its own length, or what it was strided from."""
        return len(self) if self.strided_from is None else self.strided_from

    def select(self, mask: np.ndarray | slice) -> PointSet:
        return PointSet(self.xyz[mask], self.t[mask], self.sweep[mask], self.kind[mask])

    @classmethod
    def empty(cls) -> PointSet:
        return cls(
            np.empty((0, 3), np.float32), np.empty(0, np.float64),
            np.empty(0, np.uint32), np.empty(0, np.uint8),
        )


class PointBuffer:
    """A ring buffer of at most ``capacity`` points; the oldest are overwritten first.

    Times are expected to arrive in order (the session appends as samples are decoded);
    :meth:`drop_older_than` relies on that, :meth:`snapshot` does not.
    """

    def __init__(self, capacity: int):
        if capacity < 1:
            raise ValueError(f"capacity must be at least 1, got {capacity}")
        self.capacity = int(capacity)
        self._xyz: np.ndarray = np.zeros((self.capacity, 3), np.float32)
        self._t: np.ndarray = np.zeros(self.capacity, np.float64)
        self._sweep: np.ndarray = np.zeros(self.capacity, np.uint32)
        self._kind: np.ndarray = np.zeros(self.capacity, np.uint8)
        self._start = 0  # index of the oldest point
        self._len = 0
        self.appended = 0  # points ever stored (never reset: a recorder's increment, newest())
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return self._len

    def append(self, xyz, t, sweep=0, kind=KIND_MIRRORED) -> None:
        """Append N points; ``t``, ``sweep`` and ``kind`` are scalars or length-N arrays.

        A batch larger than the capacity keeps only its newest ``capacity`` points.
        """
        xyz = np.asarray(xyz, dtype=np.float32).reshape(-1, 3)
        n = len(xyz)
        if n == 0:
            return
        # Conversions outside the lock: the critical section is copies only.  Scalars (the
        # session's case: one t, sweep and kind per slice) become NumPy scalars of the
        # column's dtype and are written as fills, not broadcast to views first.
        t = (
            np.float64(t)
            if isinstance(t, (int, float))
            else np.broadcast_to(np.asarray(t, dtype=np.float64), (n,))
        )
        sweep = (np.uint32(sweep) if isinstance(sweep, int)
                 else np.broadcast_to(np.asarray(sweep, dtype=np.uint32), (n,)))
        kind = (np.uint8(kind) if isinstance(kind, int)
                else np.broadcast_to(np.asarray(kind, dtype=np.uint8), (n,)))
        if n > self.capacity:
            xyz = xyz[n - self.capacity:]
            t, sweep, kind = (a if a.ndim == 0 else a[n - self.capacity:] for a in (t, sweep, kind))
            n = self.capacity
        with self._lock:
            end = (self._start + self._len) % self.capacity
            first = min(n, self.capacity - end)  # up to the end of the arrays, then wrap to 0
            for dst, src in (
                (self._xyz, xyz),
                (self._t, t),
                (self._sweep, sweep),
                (self._kind, kind),
            ):
                if src.ndim == 0:
                    dst[end:end + first] = src
                    if first < n:
                        dst[:n - first] = src
                    continue
                dst[end:end + first] = src[:first]
                if first < n:
                    dst[:n - first] = src[first:]
            overflow = max(0, self._len + n - self.capacity)
            self._start = (self._start + overflow) % self.capacity
            self._len = min(self._len + n, self.capacity)
            self.appended += n

    def newest(self, n: int) -> PointSet:
        """Copies of the newest `n` points (fewer if fewer are stored), oldest first: a
        recorder's increment, without copying the whole store."""
        with self._lock:
            n = max(0, min(int(n), self._len))
            end = (self._start + self._len) % self.capacity or self.capacity
            begin = end - n
            if begin >= 0:  # the usual case: one slice copy per column
                xyz, t, sweep, kind = (
                    a[begin:end].copy() for a in (self._xyz, self._t, self._sweep, self._kind)
                )
            else:
                xyz, t, sweep, kind = (np.concatenate((a[begin:], a[:end]))
                                       for a in (self._xyz, self._t, self._sweep, self._kind))
            return PointSet(xyz, t, sweep, kind)

    def _ordered(self, array: np.ndarray) -> np.ndarray:
        """Copy of the stored part of ``array``, oldest first.  Caller holds the lock."""
        end = self._start + self._len
        if end <= self.capacity:
            return array[self._start:end].copy()
        return np.concatenate((array[self._start:], array[:end - self.capacity]))

    def snapshot(self, max_age: float | None = None, now: float | None = None,
                 kind: int | None = None, max_points: int | None = None,
                 then: PointSet | None = None) -> PointSet:
        """Copies of the stored points, oldest first.

        Args:
            max_age: keep only points with t ≥ now − max_age (seconds).
            now: the reference time for max_age; default the newest point's time.
            kind: keep only points of this kind.
            max_points: copy at most about this many of the points in the age window, evenly
                strided and always keeping the newest — a viewer's level of detail taken
                under the lock, so a million-point store is never copied whole for a frame.
            then: points to append after the stored ones (e.g. perception's planar rotation),
                in the same copy — as concatenating the two sets, with one copy of the store
                fewer.  ``kind`` filters them too.
        """
        with self._lock:
            n = self._len
            first = 0
            if max_age is not None and n:
                reference = self._t[(self._start + n - 1) % self.capacity] if now is None else now
                first = self._first_at_or_after(reference - max_age)
            count = n - first
            stride = 1
            if max_points is not None and count > max(1, max_points):
                stride = -(-count // max(1, max_points))
            begin = first + (count - 1) % stride if count else n
            if then is None or not len(then):
                xyz, t, sweep, kinds = (self._strided(a, begin, stride)
                                        for a in (self._xyz, self._t, self._sweep, self._kind))
                points = PointSet(xyz, t, sweep, kinds, strided_from=count if stride > 1 else None)
            else:
                xyz, t, sweep, kinds = (
                    self._strided(a, begin, stride, tail)
                    for a, tail in (
                        (self._xyz, then.xyz),
                        (self._t, then.t),
                        (self._sweep, then.sweep),
                        (self._kind, then.kind),
                    )
                )
                points = PointSet(
                    xyz, t, sweep, kinds, strided_from=count + len(then) if stride > 1 else None
                )
        if kind is not None and len(points):
            return points.select(points.kind == kind)
        return points

    def _strided(
        self, array: np.ndarray, begin: int, stride: int, tail: np.ndarray | None = None
    ) -> np.ndarray:
        """Copy of logical elements begin, begin+stride, … < len: basic slices of the (at most
        two) ring segments, so no index array is built; ``tail`` appended.  Caller holds the
        lock."""
        head_len = min(self._len, self.capacity - self._start)   # logical [0, head_len) → head
        parts = []
        if begin < head_len:
            parts.append(array[self._start + begin:self._start + head_len:stride])
        if self._len > head_len:
            # first logical index of the progression that falls in the wrapped part
            tail_begin = (
                begin if begin >= head_len else begin + -(-(head_len - begin) // stride) * stride
            )
            if tail_begin < self._len:
                parts.append(array[tail_begin - head_len:self._len - head_len:stride])
        if tail is not None:
            parts.append(tail)
        if not parts:
            return array[:0].copy()
        return parts[0].copy() if len(parts) == 1 else np.concatenate(parts)

    def _first_at_or_after(self, t0: float) -> int:
        """Logical index of the oldest point with t ≥ t0 (times are stored in order).
        Caller holds the lock."""
        end = self._start + self._len
        if end <= self.capacity:
            return int(np.searchsorted(self._t[self._start:end], t0, side="left"))
        head = self._t[self._start:]
        if len(head) and head[-1] >= t0:
            return int(np.searchsorted(head, t0, side="left"))
        return len(head) + int(np.searchsorted(self._t[:end - self.capacity], t0, side="left"))

    def drop_older_than(self, t: float) -> int:
        """Forget the oldest points while their time is < t; returns how many were dropped."""
        with self._lock:
            end = self._start + self._len
            segments = (
                [self._t[self._start:end]] if end <= self.capacity
                else [self._t[self._start:], self._t[:end - self.capacity]]
            )
            dropped = 0
            for segment in segments:
                newer = np.flatnonzero(segment >= t)
                if len(newer):
                    dropped += int(newer[0])
                    break
                dropped += len(segment)
            self._start = (self._start + dropped) % self.capacity
            self._len -= dropped
            return dropped

    def clear(self) -> None:
        with self._lock:
            self._start = 0
            self._len = 0
