"""The host side's parser: the A1's byte stream -> events (descriptors, bodies, samples)."""

from __future__ import annotations

import numpy as np

from ._capsules import (
    CAPSULE_QUALITY,
    _capsule_runs,
    _first_flag,
    decode_capsules,
    decode_ultra_capsules,
)
from ._protocol import (
    _HEALTH,
    _INFO,
    _SAMPLERATE,
    _U32,
    CAPSULE_LEN,
    CONF_DATA_MAX,
    DESCRIPTOR_LEN,
    DESCRIPTOR_SYNC,
    EXPRESS_DESCRIPTOR,
    SAMPLE_LEN,
    SCAN_DESCRIPTOR,
    SYNC,
    ULTRA_DESCRIPTOR,
    ULTRA_LEN,
    DataType,
    Descriptor,
    DeviceHealth,
    DeviceInfo,
    HostEvent,
    LidarConf,
    SampleRate,
    ScanSamples,
    SendMode,
    encode_descriptor,
)
from ._scan import _aligned_samples, _sample_starts, decode_samples

_SINGLE_BODIES = {
    (_INFO.size, DataType.INFO),
    (_HEALTH.size, DataType.HEALTH),
    (_SAMPLERATE.size, DataType.SAMPLERATE),
}
_KNOWN_DESCRIPTORS = {
    SCAN_DESCRIPTOR: Descriptor(SAMPLE_LEN, SendMode.MULTIPLE, DataType.SCAN),
    EXPRESS_DESCRIPTOR: Descriptor(CAPSULE_LEN, SendMode.MULTIPLE, DataType.EXPRESS_SCAN),
    ULTRA_DESCRIPTOR: Descriptor(ULTRA_LEN, SendMode.MULTIPLE, DataType.ULTRA_SCAN),
    **{
        encode_descriptor(n, SendMode.SINGLE, t): Descriptor(n, SendMode.SINGLE, t)
        for n, t in _SINGLE_BODIES
    },
    **{
        encode_descriptor(4 + n, SendMode.SINGLE, DataType.LIDAR_CONF): Descriptor(
            4 + n, SendMode.SINGLE, DataType.LIDAR_CONF
        )
        for n in range(CONF_DATA_MAX + 1)
    },
}
# The responses the host parser understands, by their exact descriptor bytes: matching all 7
# bytes (not just A5 5A) keeps scan data that happens to contain A5 5A from being taken for one.
_DESCRIPTOR_PREFIXES = frozenset(
    pattern[:k] for pattern in _KNOWN_DESCRIPTORS for k in range(1, DESCRIPTOR_LEN)
)
# keyed by HostParser._scan (int | None; only capsule scans are looked up)
_CAPSULE_SIZE: dict[int | None, int] = {
    DataType.EXPRESS_SCAN: CAPSULE_LEN,
    DataType.ULTRA_SCAN: ULTRA_LEN,
}
_SCAN = DataType.SCAN  # a module global: looked up on every feed
_WRAP_Q6 = 180 * 64  # an angle falling back by more than this starts a new rotation


def _descriptor_prefix_start(buf: bytearray, pos: int) -> int:
    """Where a tail of ``buf`` that could be an incomplete known descriptor starts
    (``len(buf)`` if none)."""
    for start in range(max(pos, len(buf) - DESCRIPTOR_LEN + 1), len(buf)):
        if buf[start] == SYNC and bytes(buf[start:]) in _DESCRIPTOR_PREFIXES:
            return start
    return len(buf)


def _parse_body(data_type: int, body: bytes):
    if data_type == DataType.INFO:
        return DeviceInfo(*_INFO.unpack(body))
    if data_type == DataType.HEALTH:
        return DeviceHealth(*_HEALTH.unpack(body))
    if data_type == DataType.LIDAR_CONF:
        return LidarConf(_U32.unpack_from(body)[0], body[4:])
    return SampleRate(*_SAMPLERATE.unpack(body))


class HostParser:
    """The A1's byte stream -> events, for a host.

    Outside a scan, bytes before a known descriptor are dropped (counted in
    ``dropped_bytes``); a single-mode descriptor is followed by its body event. After a
    scan descriptor (SCAN, legacy express or ultra capsules) the bytes are that scan's until
    the next known descriptor or :meth:`reset` — call it after sending STOP or RESET so the
    tail of a scan (or the A1's boot banner) is not read as samples. Bytes that fail the
    format's checks are dropped and counted; a capsule lost that way takes the samples of
    the one before it along (they cannot be placed without it).
    """

    def __init__(self) -> None:
        self.dropped_bytes = 0
        self.samples = 0
        self._buf = bytearray()
        self._scan: int | None = None  # DataType of the scan in progress
        self._body: Descriptor | None = None  # waiting for this single response's body
        self._prev_capsule: np.ndarray | None = None
        self._last_angle: int | None = None

    @property
    def scanning(self) -> bool:
        return self._scan is not None

    @property
    def scan_type(self) -> int | None:
        """The DataType of the scan in progress (None outside a scan)."""
        return self._scan

    def reset(self) -> None:
        """Forget pending bytes and any scan in progress (not counted as dropped)."""
        self._buf.clear()
        self._begin(None)
        self._body = None

    def _begin(self, scan: int | None) -> None:
        self._scan = scan
        self._prev_capsule = None
        self._last_angle = None

    def feed(self, data: bytes) -> list[HostEvent]:
        """Consume ``data``; return the events it completed, in order."""
        buf = self._buf
        buf += data
        if self._scan == _SCAN and self._body is None:
            fast = self._fast_scan(buf)
            if fast is not None:
                return fast
        events: list[HostEvent] = []
        pos = 0
        while True:
            if self._body is not None:
                end = pos + self._body.length
                if end > len(buf):
                    break
                events.append(_parse_body(self._body.data_type, bytes(buf[pos:end])))
                self._body = None
                pos = end
                continue
            found = self._find_descriptor(buf, pos)
            if found >= 0:
                limit = found
            else:
                # Hold back a tail that may be the first bytes of a descriptor (even if it
                # could be the end of a sample: that sample just waits for the next feed).
                limit = _descriptor_prefix_start(buf, pos)
            if self._scan is not None:
                pos = self._take_scan(buf, pos, limit, events)
            else:
                self.dropped_bytes += limit - pos
                pos = limit
            if found < 0:
                break
            if self._scan is not None:  # a scan's leftovers before the new descriptor
                self.dropped_bytes += found - pos
            descriptor = _KNOWN_DESCRIPTORS[bytes(buf[found : found + DESCRIPTOR_LEN])]
            events.append(descriptor)
            multiple = descriptor.mode == SendMode.MULTIPLE
            self._begin(descriptor.data_type if multiple else None)
            self._body = None if multiple else descriptor
            pos = found + DESCRIPTOR_LEN
        del buf[:pos]
        return events

    def _fast_scan(self, buf: bytearray) -> list[HostEvent] | None:
        """A SCAN feed of whole valid samples and no descriptor (whole or a possible start of
        one in the tail): the same events and state as the general path, or None to take it."""
        if SYNC in buf and (  # no A5 at all: the usual case, one search
            DESCRIPTOR_SYNC in buf or buf.find(SYNC, max(0, len(buf) - (DESCRIPTOR_LEN - 1))) >= 0
        ):
            return None
        whole = len(buf) - len(buf) % SAMPLE_LEN
        if not whole:
            return []
        batch = _aligned_samples(buf, whole)
        if batch is None:
            return None
        del buf[:whole]
        self.samples += whole // SAMPLE_LEN
        return [batch]

    @staticmethod
    def _find_descriptor(buf: bytearray, pos: int) -> int:
        """Offset of the first known descriptor at or after ``pos``, or -1."""
        i = buf.find(DESCRIPTOR_SYNC, pos)
        while i >= 0:
            if bytes(buf[i : i + DESCRIPTOR_LEN]) in _KNOWN_DESCRIPTORS:
                return i
            i = buf.find(DESCRIPTOR_SYNC, i + 1)
        return -1

    def _take_scan(self, buf: bytearray, pos: int, limit: int, events: list[HostEvent]) -> int:
        """Take the scan data in buf[pos:limit]; return where the unused rest starts."""
        seg = np.frombuffer(bytes(buf[pos:limit]), dtype=np.uint8)
        if self._scan == DataType.SCAN:
            starts, used, dropped = _sample_starts(seg)
            self.dropped_bytes += dropped
            if starts.size:
                batch = decode_samples(seg[starts[:, None] + np.arange(SAMPLE_LEN)])
                events.append(batch)
                self.samples += len(batch)
            return pos + used
        size = _CAPSULE_SIZE[self._scan]
        runs, used, dropped = _capsule_runs(seg, size)
        self.dropped_bytes += dropped
        angles, dists, offset = [], [], 0
        for start, count in runs:
            if start != offset:  # bytes were lost before this run: its predecessor is unusable
                self._prev_capsule = None
            offset = start + count * size
            rows = seg[start:offset].reshape(count, size)
            if self._prev_capsule is not None:
                rows = np.concatenate((self._prev_capsule[None], rows))
            self._prev_capsule = rows[-1].copy()
            if len(rows) < 2:
                continue
            decode = decode_capsules if size == CAPSULE_LEN else decode_ultra_capsules
            a, d = decode(rows)
            keep = np.repeat(~_first_flag(rows[1:]), len(a) // (len(rows) - 1))
            angles.append(a[keep])
            dists.append(d[keep])
        if offset != used:  # bytes dropped after the last whole capsule
            self._prev_capsule = None
        if angles:
            self._emit_capsule_samples(np.concatenate(angles), np.concatenate(dists), events)
        return pos + used

    def _emit_capsule_samples(self, angle: np.ndarray, dist: np.ndarray, events: list) -> None:
        if not angle.size:
            return
        prev = np.concatenate(
            ([angle[0] if self._last_angle is None else self._last_angle], angle[:-1])
        )
        self._last_angle = int(angle[-1])
        events.append(ScanSamples(
            start_flag=angle < prev - _WRAP_Q6,
            quality=np.where(dist > 0, CAPSULE_QUALITY, 0).astype(np.uint8),
            angle_q6=angle.astype(np.uint16),
            distance_q2=dist.astype(np.uint16),
        ))
        self.samples += angle.size
