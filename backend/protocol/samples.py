"""The packed samples of SCAN_SLICE and PLANAR_SCAN: the one home of packing and unpacking.

A sample is 3 bytes, u24 LE: bits 0-13 distance in mm (0 = no return), bits 14-23 offset from
the message's ``beta_start_q6`` in 1/8 degree (docs/protocol.md).
"""

from __future__ import annotations

import numpy as np

SAMPLE_LEN = 3
SCAN_SLICE_MAX_SAMPLES = 81  # 10 + 3 * 81 = 253 <= 255
PLANAR_SCAN_MAX_SAMPLES = 83  # 6 + 3 * 83 = 255
DISTANCE_MAX_MM = 0x3FFF  # 14 bits
OFFSET_MAX_Q3 = 0x3FF  # 10 bits of 1/8 degree: 127.875 degrees
Q6_PER_Q3 = 8  # 1/8 degree = 8/64 degree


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


def unpack_samples(samples: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Unpack 3-byte samples into ``(distance_mm, offset_q3)``, both uint16 arrays."""
    if len(samples) % SAMPLE_LEN:
        raise ValueError(f"samples: {len(samples)} bytes is not a multiple of 3")
    raw = np.frombuffer(samples, dtype=np.uint8).reshape(-1, 3).astype(np.uint32)
    word = raw[:, 0] | (raw[:, 1] << 8) | (raw[:, 2] << 16)
    return (word & DISTANCE_MAX_MM).astype(np.uint16), (word >> 14).astype(np.uint16)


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
