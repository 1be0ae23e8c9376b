"""The packed samples of SCAN_SLICE and PLANAR_SCAN: the one home of packing and unpacking.

A sample is 3 bytes, u24 LE: bits 0-13 distance in mm (0 = no return), bits 14-23 offset from
the message's ``beta_start_q6`` in 1/8 degree (docs/protocol.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

SAMPLE_LEN = 3
SCAN_SLICE_MAX_SAMPLES = 81  # 10 + 3 * 81 = 253 <= 255
PLANAR_SCAN_MAX_SAMPLES = 83  # 6 + 3 * 83 = 255
DISTANCE_MAX_MM = 0x3FFF  # 14 bits
OFFSET_MAX_Q3 = 0x3FF  # 10 bits of 1/8 degree: 127.875 degrees
Q6_PER_Q3 = 8  # 1/8 degree = 8/64 degree
_U32_LE = np.dtype("<u4")


def pack_samples(distance_mm, offset_q3) -> bytes:
    """Pack per-sample distances (mm) and beta offsets (1/8 degree) into 3-byte samples.

    Raises ValueError when the arrays differ in length or a value does not fit its bits.
    """
    distance = np.asarray(distance_mm).ravel()
    offset = np.asarray(offset_q3).ravel()
    if distance.shape != offset.shape:
        raise ValueError(f"samples: {distance.size} distances but {offset.size} offsets")
    if distance.size == 0:
        return b""
    if distance.min() < 0 or distance.max() > DISTANCE_MAX_MM:
        raise ValueError(f"samples: distance_mm must be within 0..{DISTANCE_MAX_MM}")
    if offset.min() < 0 or offset.max() > OFFSET_MAX_Q3:
        raise ValueError(f"samples: offset_q3 must be within 0..{OFFSET_MAX_Q3}")
    word = distance.astype(np.uint32) | (offset.astype(np.uint32) << 14)
    # Little-endian u32 with the top byte cut off is exactly the u24 LE layout.
    return word.astype("<u4").view(np.uint8).reshape(-1, 4)[:, :3].tobytes()


def _words(samples: bytes) -> np.ndarray:
    """The samples as little-endian u32 words (the top byte 0): three byte-slice copies, the
    cheapest spread NumPy offers. The one place 3-byte samples are taken apart."""
    if len(samples) % SAMPLE_LEN:
        raise ValueError(f"samples: {len(samples)} bytes is not a multiple of 3")
    words = bytearray(4 * (len(samples) // SAMPLE_LEN))
    words[0::4] = samples[0::3]
    words[1::4] = samples[1::3]
    words[2::4] = samples[2::3]
    return np.frombuffer(words, _U32_LE)


def unpack_samples(samples: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Unpack 3-byte samples into ``(distance_mm, offset_q3)``, both uint16 arrays."""
    word = _words(samples)
    return (word & DISTANCE_MAX_MM).astype(np.uint16), (word >> 14).astype(np.uint16)


def unpack_returns(
    samples: bytes, beta_start_q6: int | np.ndarray = 0
) -> tuple[np.ndarray, np.ndarray]:
    """``(beta_q6, distance_mm)`` of the samples with a return (distance > 0): absolute beta
    in 1/64 degree (int32) and mm (uint32), no-return samples dropped.

    ``beta_start_q6``: the message's, or an int32 array with one start per sample.
    """
    word = _words(samples)
    distance_mm = word & DISTANCE_MAX_MM
    hit = distance_mm > 0
    if int(np.count_nonzero(hit)) < word.size:
        word = word[hit]
        distance_mm = distance_mm[hit]
        if isinstance(beta_start_q6, np.ndarray):
            beta_start_q6 = beta_start_q6[hit]
    beta_q6 = (word >> 14).view(np.int32)  # < 2**18: the same value as int32
    beta_q6 *= Q6_PER_Q3
    beta_q6 += beta_start_q6
    return beta_q6, distance_mm


def unpack_chunks(chunks: Sequence[tuple[bytes, int]]) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """:func:`unpack_returns` of several messages at once, each ``(samples, beta_start_q6)``
    (a rotation's planar chunks), and how many returns each message gave."""
    samples = chunks[0][0] if len(chunks) == 1 else b"".join([c[0] for c in chunks])
    counts = [len(c[0]) // SAMPLE_LEN for c in chunks]
    starts = np.repeat(np.array([c[1] for c in chunks], np.int32), counts)
    hits = np.concatenate(([0], np.cumsum((_words(samples) & DISTANCE_MAX_MM) > 0)))
    bounds = np.cumsum([0, *counts])
    kept = (hits[bounds[1:]] - hits[bounds[:-1]]).tolist()
    beta_q6, distance_mm = unpack_returns(samples, starts)
    return beta_q6, distance_mm, kept


def _samples_from_beta(beta_q6, distance_mm, max_samples: int) -> tuple[int, bytes]:
    """(beta_start_q6, packed samples) for absolute betas; offsets rounded to 1/8 degree."""
    beta = np.asarray(beta_q6, dtype=np.int64).ravel()
    distance = np.asarray(distance_mm).ravel()
    if beta.size > max_samples:
        raise ValueError(f"samples: {beta.size} samples, at most {max_samples} fit")
    if beta.size == 0:
        return 0, b""
    beta_start = int(beta[0])
    offset = (beta - beta_start + Q6_PER_Q3 // 2) // Q6_PER_Q3
    if offset.min() < 0:
        raise ValueError("samples: beta must not fall below the first sample's beta")
    if offset.max() > OFFSET_MAX_Q3:
        raise ValueError(
            "samples: beta span exceeds 127.875 degrees "
            f"({(int(beta.max()) - beta_start) / 64:.3f} degrees)"
        )
    return beta_start, pack_samples(distance, offset)
