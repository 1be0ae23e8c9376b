"""SCAN-mode samples on the host: the resync rule (general path) and the aligned fast path."""

from __future__ import annotations

import numpy as np

from ._protocol import Q6_TURN, SAMPLE_LEN, ScanSamples


def decode_samples(rows: np.ndarray) -> ScanSamples:
    """A :class:`ScanSamples` from an (n, 5) uint8 array of sample bytes."""
    return ScanSamples(
        start_flag=(rows[:, 0] & 1).astype(bool),
        quality=rows[:, 0] >> 2,
        angle_q6=(rows[:, 1].astype(np.uint16) | rows[:, 2].astype(np.uint16) << 8) >> 1,
        distance_q2=rows[:, 3].astype(np.uint16) | rows[:, 4].astype(np.uint16) << 8,
    )


def _sample_starts(seg: np.ndarray) -> tuple[np.ndarray, int, int]:
    """Apply the resync rule to ``seg``: (sample start offsets, bytes used, bytes dropped).

    A sample may start at offset i when ((b[i] ^ b[i] >> 1) & 1) == 1, b[i+1] & 1 == 1 and
    its angle is below 360° (b[i+2] < 0xB4); an offset that fails drops one byte. Runs of
    good samples are taken in one step, so the per-sample work is NumPy's.
    """
    n_full = len(seg) - (SAMPLE_LEN - 1)  # offsets with a whole sample behind them
    if n_full <= 0:
        return np.empty(0, dtype=np.intp), 0, 0
    b0, b1, b2 = seg[:n_full], seg[1 : n_full + 1], seg[2 : n_full + 2]
    valid = (((b0 ^ (b0 >> 1)) & 1) == 1) & ((b1 & 1) == 1) & (b2 < (Q6_TURN << 1) >> 8)
    runs, i, dropped = [], 0, 0
    while i < n_full:
        aligned = valid[i:n_full:SAMPLE_LEN]
        first_bad = int(np.argmin(aligned)) if not aligned.all() else len(aligned)
        runs.append(np.arange(i, i + SAMPLE_LEN * first_bad, SAMPLE_LEN))
        if first_bad == len(aligned):
            i += SAMPLE_LEN * first_bad
            break
        bad = i + SAMPLE_LEN * first_bad
        later = np.flatnonzero(valid[bad + 1 :])
        i = bad + 1 + int(later[0]) if later.size else n_full
        dropped += i - bad
    return np.concatenate(runs) if runs else np.empty(0, dtype=np.intp), i, dropped


# The SCAN-mode fast path (HostParser._fast_scan): a feed that is a run of whole, valid 5-byte
# samples after any leftover — what a serial read delivers nearly always — is checked and
# decoded with bytes methods, one big-integer shift and three frombuffers: a fixed handful of C
# calls whatever its size, instead of the resync rule's dozen NumPy passes (see _sample_starts).
def _table(value) -> bytes:
    return bytes(value(b) for b in range(256))


_BAD = 2  # what _START_OR_BAD gives a byte 0 that fails the check (S = !S)
_START_OR_BAD = _table(lambda b: b & 1 if (b ^ (b >> 1)) & 1 else _BAD)
_QUALITY_OF = _table(lambda b: b >> 2)
_ANGLE_HIGH_BAD = _table(lambda b: int(b >= (Q6_TURN << 1) >> 8))  # 1: angle of 360° or more
_FAST_SAMPLES_MAX = 8192  # longer runs take the general path (NumPy pays off there anyway)


def _repeated(item: bytes) -> int:
    return int.from_bytes(item * _FAST_SAMPLES_MAX, "little")


# Masks over the samples' (angle word, distance) u16 pairs read as one little-endian integer.
_ANGLE_Q6_BITS = _repeated(b"\xff\x7f\0\0")  # bits 0-14 of each angle word
_DISTANCE_BITS = _repeated(b"\0\0\xff\xff")
_CHECK_BITS = _repeated(b"\1\0\0\0")  # the check bit C of each angle word
_U1, _U2, _BOOL = np.dtype(np.uint8), np.dtype("<u2"), np.dtype(np.bool_)
_new = object.__new__


def _aligned_samples(buf: bytearray, whole: int) -> ScanSamples | None:
    """The samples of ``buf[:whole]`` (whole 5-byte samples) if every one passes the resync
    rule's checks, else None (then the caller takes the general path).

    Byte 0's checks, start flag and quality come from translate tables; dropping byte 0 of
    every sample leaves (angle word, distance) u16 pairs, and one shift of them read as one
    big integer, masked, gives q6 = word >> 1 in place (the check bit C, bit 0 of each word,
    is 1 in all of them: one popcount). Pairs, start flags and qualities go into one buffer,
    read by three frombuffers."""
    n = whole // SAMPLE_LEN
    if n > _FAST_SAMPLES_MAX:
        return None
    flags = buf[0:whole:SAMPLE_LEN]
    start = flags.translate(_START_OR_BAD)
    if _BAD in start or 1 in buf[2:whole:SAMPLE_LEN].translate(_ANGLE_HIGH_BAD):
        return None
    pairs = buf[:whole]
    del pairs[0::SAMPLE_LEN]
    words = int.from_bytes(pairs, "little")
    if (words & _CHECK_BITS).bit_count() != n:
        return None
    q6_and_distance = (words >> 1) & _ANGLE_Q6_BITS | words & _DISTANCE_BITS
    out = bytearray(q6_and_distance.to_bytes(4 * n, "little"))
    out += start
    out += flags.translate(_QUALITY_OF)
    values = np.frombuffer(out, _U2, 2 * n)
    # Filled in directly: the frozen dataclass's __init__ would cost more than the decoding.
    batch = _new(ScanSamples)
    fields = batch.__dict__
    fields["start_flag"] = np.frombuffer(out, _BOOL, n, 4 * n)
    fields["quality"] = np.frombuffer(out, _U1, n, 5 * n)
    fields["angle_q6"] = values[0::2]
    fields["distance_q2"] = values[1::2]
    return batch
