"""SCAN-mode samples on the host: the resync rule (general path) and the aligned fast path."""

from __future__ import annotations

import re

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



# decoded with bytes methods and one structured frombuffer, a handful of C calls whatever its
# size, instead of the resync rule's dozen NumPy passes (see _sample_starts for the rule).
def _byte_set(test) -> bytes:
    return bytes(b for b in range(256) if test(b))


_OK_BYTE0 = _byte_set(lambda b: ((b ^ (b >> 1)) & 1) == 1)  # start flag ≠ its inverse
_OK_BYTE1 = _byte_set(lambda b: b & 1 == 1)  # the check bit
_OK_BYTE2 = _byte_set(lambda b: b < (Q6_TURN << 1) >> 8)  # angle below 360°
_START_OF = bytes(b & 1 for b in range(256))
_QUALITY_OF = bytes(b >> 2 for b in range(256))


def _byte_class(allowed: bytes) -> bytes:
    return b"[" + b"".join(re.escape(bytes([b])) for b in allowed) + b"]"


# whole samples, each passing the three checks: one C-level match for a whole run
_VALID_RUN = re.compile(
    b"(?:" + _byte_class(_OK_BYTE0) + _byte_class(_OK_BYTE1) + _byte_class(_OK_BYTE2) + b"..)*", re.DOTALL
)


_SHIFT_RIGHT = bytes(b >> 1 for b in range(256))
_BIT0_TO_BIT7 = bytes((b & 1) << 7 for b in range(256))


def _aligned_samples(run: bytes) -> ScanSamples | None:
    """The samples of ``run`` (whole 5-byte samples) if every one passes the resync rule's
    checks, else None (then the caller takes the general path).

    C-level byte operations only, no NumPy arithmetic: dropping byte 0 of every sample
    leaves (angle word, distance) as little-endian u16 pairs; the angle word's bytes are
    replaced by q6 = word >> 1 (its low byte takes bit 0 of the high byte: one big-integer
    OR), and flags and qualities come from translate tables."""
    if _VALID_RUN.fullmatch(run) is None:
        return None
    n = len(run) // SAMPLE_LEN
    flags, hi = run[0::SAMPLE_LEN], run[2::SAMPLE_LEN]
    words = bytearray(run)
    del words[0::SAMPLE_LEN]
    low = int.from_bytes(run[1::SAMPLE_LEN].translate(_SHIFT_RIGHT), "little")
    low |= int.from_bytes(hi.translate(_BIT0_TO_BIT7), "little")
    words[0::4] = low.to_bytes(n, "little")
    words[1::4] = hi.translate(_SHIFT_RIGHT)
    pairs = np.frombuffer(words, "<u2")
    batch = object.__new__(ScanSamples)  # the frozen dataclass's __init__ costs more than the rest
    batch.__dict__.update(
        start_flag=np.frombuffer(bytearray(flags.translate(_START_OF)), np.bool_),
        quality=np.frombuffer(bytearray(flags.translate(_QUALITY_OF)), np.uint8),
        angle_q6=pairs[0::2],
        distance_q2=pairs[1::2],
    )
    return batch
