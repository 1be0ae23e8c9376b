"""HostParser's SCAN fast path (aligned runs of 5-byte samples) against its general path.

The same seeded streams — valid samples, samples with garbage spliced in, descriptors in the
middle — are fed in random chunk sizes to a parser with the fast path and to one without it;
every event, every array (values and dtype), the dropped-byte and sample counters must match.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from backend import rplidar
from backend.rplidar import HostParser, ScanSamples, _host, _scan


class GeneralOnly(HostParser):
    def _fast_scan(self, buf):  # the resync rule's path for every feed
        return None


def stream(seed: int, n: int, garbage: float, descriptors: bool) -> bytes:
    rng = np.random.default_rng(seed)
    data = rplidar.encode_samples(
        rng.random(n) < 0.01,
        rng.integers(0, 64, n),
        rng.integers(0, 23040, n),
        rng.integers(0, 65536, n),
    )
    pieces, i = [rplidar.SCAN_DESCRIPTOR], 0
    while i < len(data):
        step = int(rng.integers(1, 400))
        pieces.append(data[i : i + step])
        i += step
        if rng.random() < garbage:
            pieces.append(rng.integers(0, 256, int(rng.integers(1, 9)), dtype=np.uint8).tobytes())
        if descriptors and rng.random() < 0.05:
            pieces.append(rplidar.SCAN_DESCRIPTOR if rng.random() < 0.7 else b"\xa5\x5a\x05")
    return b"".join(pieces)


def feed_all(parser: HostParser, data: bytes, seed: int) -> list:
    rng = np.random.default_rng(seed + 1)
    events, i = [], 0
    while i < len(data):
        step = int(rng.choice([1, 3, 5, 7, 64, 64, 64, 200, 4096]))
        events += parser.feed(data[i : i + step])
        i += step
    return events


def same_events(a: list, b: list) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert type(x) is type(y)
        if isinstance(x, ScanSamples):
            for name in ("start_flag", "quality", "angle_q6", "distance_q2"):
                u, v = getattr(x, name), getattr(y, name)
                assert u.dtype == v.dtype and u.flags.writeable == v.flags.writeable, name
                np.testing.assert_array_equal(u, v, err_msg=name)
        else:
            assert x == y


def merged(events: list) -> list:
    """Consecutive sample batches joined: the fast path may cut batches where the other
    path does not only if the samples inside are the same; compare those too."""
    out: list = []
    for e in events:
        if isinstance(e, ScanSamples) and out and isinstance(out[-1], ScanSamples):
            p = out[-1]
            out[-1] = ScanSamples(
                *(
                    np.concatenate((getattr(p, f), getattr(e, f)))
                    for f in ("start_flag", "quality", "angle_q6", "distance_q2")
                )
            )
        else:
            out.append(e)
    return out


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 3000),
    garbage=st.sampled_from([0.0, 0.05, 0.5]),
    descriptors=st.booleans(),
)
def test_fast_path_gives_the_general_paths_events_and_counters(seed, n, garbage, descriptors):
    data = stream(seed, n, garbage, descriptors)
    fast, general = HostParser(), GeneralOnly()
    a, b = feed_all(fast, data, seed), feed_all(general, data, seed)
    same_events(a, b)  # the same feeds cut batches at the same places
    assert (fast.samples, fast.dropped_bytes, fast.scan_type) == (
        general.samples,
        general.dropped_bytes,
        general.scan_type,
    )
    assert bytes(fast._buf) == bytes(general._buf)


def test_fast_path_is_taken_for_aligned_reads_and_decodes_exactly():
    rng = np.random.default_rng(7)
    n = 600
    start, quality = rng.random(n) < 0.02, rng.integers(0, 64, n)
    angle, dist = rng.integers(0, 23040, n), rng.integers(0, 65536, n)
    data = rplidar.encode_samples(start, quality, angle, dist)
    parser = HostParser()
    parser.feed(rplidar.SCAN_DESCRIPTOR)
    calls = []
    real = _host._aligned_samples
    _host._aligned_samples = lambda buf, whole: calls.append(whole) or real(buf, whole)
    try:
        events = [e for i in range(0, len(data), 64) for e in parser.feed(data[i : i + 64])]
    finally:
        _host._aligned_samples = real
    assert calls  # reads without an A5 byte went the fast way
    batch = merged(events)
    assert len(batch) == 1 and parser.dropped_bytes == 0
    np.testing.assert_array_equal(batch[0].start_flag, start)
    np.testing.assert_array_equal(batch[0].quality, quality)
    np.testing.assert_array_equal(batch[0].angle_q6, angle)
    np.testing.assert_array_equal(batch[0].distance_q2, dist)


def test_an_invalid_sample_in_an_aligned_read_falls_back_to_the_resync_rule():
    good = rplidar.encode_samples([False] * 4, [10] * 4, [100, 200, 300, 400], [4, 8, 12, 16])
    bad = bytearray(good)
    bad[5] = 0b11  # sample 1: start flag equal to its inverse
    parser = HostParser()
    parser.feed(rplidar.SCAN_DESCRIPTOR)
    assert _scan._aligned_samples(bad, len(bad)) is None
    events = parser.feed(bytes(bad))
    assert parser.dropped_bytes > 0
    angles = np.concatenate([e.angle_q6 for e in events if isinstance(e, ScanSamples)])
    assert 100 in angles and 400 in angles and 200 not in angles


# Each corruption makes one sample fail one check of the resync rule (docs/rplidar.md).
CORRUPT = {
    "start_equals_inverse": lambda b: (0, (b[0] & ~0b11) | (0b11 if b[0] & 1 else 0)),
    "check_bit_clear": lambda b: (1, b[1] & 0xFE),
    "angle_360_or_more": lambda b: (2, max(b[2], 0xB4)),
}


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 60),
    chunk_sizes=st.lists(st.integers(1, 64), min_size=1, max_size=12),
    corruptions=st.lists(
        st.tuples(st.integers(0, 59), st.sampled_from(sorted(CORRUPT))), max_size=3
    ),
)
def test_small_reads_with_one_bad_field_match_the_general_path(seed, n, chunk_sizes, corruptions):
    rng = np.random.default_rng(seed)
    data = bytearray(
        rplidar.encode_samples(
            rng.random(n) < 0.1,
            rng.integers(0, 64, n),
            rng.integers(0, 23040, n),
            rng.integers(0, 65536, n),
        )
    )
    for index, kind in corruptions:
        if index < n:
            offset, value = CORRUPT[kind](data[5 * index : 5 * index + 5])
            data[5 * index + offset] = value
    fast, general = HostParser(), GeneralOnly()
    a, b = fast.feed(rplidar.SCAN_DESCRIPTOR), general.feed(rplidar.SCAN_DESCRIPTOR)
    i, k = 0, 0
    while i < len(data):
        step = chunk_sizes[k % len(chunk_sizes)]
        a += fast.feed(bytes(data[i : i + step]))
        b += general.feed(bytes(data[i : i + step]))
        i, k = i + step, k + 1
    same_events(a, b)
    assert (fast.samples, fast.dropped_bytes) == (general.samples, general.dropped_bytes)
    assert bytes(fast._buf) == bytes(general._buf)
