"""Express capsules, both formats: decoding (host), :class:`CapsuleWriter` (device).

Both capsule formats: byte 0 = 0xA0 | checksum low nibble, byte 1 = 0x50 | checksum high
nibble (checksum = XOR of bytes 2…end), u16 start angle q6 with bit 15 set in the first
capsule of a scan. Sample k of a capsule lies at start + k/n of the way to the next
capsule's start angle ("raw" angle, q16 degrees below), minus a per-sample compensation.
"""

from __future__ import annotations

import numpy as np

from ._protocol import CAPSULE_SAMPLES, Q6_TURN, ULTRA_SAMPLES, DataType

CAPSULE_QUALITY = 47  # capsules carry no quality: a return is given this one (as Slamtec's SDK)
_ULTRA_INVALID = (-512, 511)  # predicted-distance codes meaning "no return"
# Variable bit-scale coding of ultra capsules' 12-bit distances: (first code, first mm, shift).
_VBS = ((3328, 16384, 4), (1792, 4096, 3), (1280, 2048, 2), (512, 512, 1), (0, 0, 0))
_VBS_CODE_MAX = 4095
_VBS_MM_MAX = 16384 + ((_VBS_CODE_MAX - 3328) << 4)
# The ultra capsules' angle compensation, from the distance (constants as the SDK has them).
_OFFSET_FAR_RAD_Q16 = int(8 * 3.1415926535 * (1 << 16) / 180)
_OFFSET_NEAR_RAD_Q16 = int(7.5 * 3.1415926535 * (1 << 16) / 180.0)


def varbitscale_decode(code) -> tuple[np.ndarray, np.ndarray]:
    """(mm, scale shift) of 12-bit ultra-capsule distance codes."""
    code = np.asarray(code, dtype=np.int64)
    mm = np.zeros(code.shape, np.int64)
    shift = np.zeros(code.shape, np.int64)
    done = np.zeros(code.shape, bool)
    for first_code, first_mm, s in _VBS:
        hit = ~done & (code >= first_code)
        mm = np.where(hit, first_mm + ((code - first_code) << s), mm)
        shift = np.where(hit, s, shift)
        done |= hit
    return mm, shift


# varbitscale_decode of every 12-bit code, looked up by the host's decoder (two index
# operations instead of the loop's twenty-odd NumPy calls per capsule)
_VBS_MM, _VBS_SHIFT = varbitscale_decode(np.arange(_VBS_CODE_MAX + 1))


def varbitscale_encode(mm) -> np.ndarray:
    """The 12-bit codes nearest to distances in mm (clipped to what the code reaches)."""
    mm = np.clip(np.asarray(mm, dtype=np.int64), 0, _VBS_MM_MAX)
    code = np.zeros(mm.shape, np.int64)
    done = np.zeros(mm.shape, bool)
    for first_code, first_mm, s in _VBS:
        hit = ~done & (mm >= first_mm)
        step = 1 << s
        code = np.where(hit, first_code + (mm - first_mm + step // 2) // step, code)
        done |= hit
    return np.minimum(code, _VBS_CODE_MAX)


def ultra_angle_offset_q16(distance_q2) -> np.ndarray:
    """The angle (q16 degrees) a host subtracts from an ultra capsule sample's interpolated
    angle, as a function of its distance: the A1's optics see near targets at a different
    angle (≈ 1° at 0.2 m, ≈ 7.9° at 12 m). Integer steps as in Slamtec's SDK, to match it."""
    d = np.asarray(distance_q2, dtype=np.int64)
    k2 = 98361 // np.maximum(d, 1)
    rad = np.where(d >= 50 * 4, _OFFSET_FAR_RAD_Q16 - (k2 << 6) - (k2 * k2 * k2) // 98304,
                   _OFFSET_NEAR_RAD_Q16)
    return np.trunc(rad * 180 / 3.14159265).astype(np.int64)


def angle_offset_deg(distance_m) -> np.ndarray:
    """:func:`ultra_angle_offset_q16` in degrees for distances in metres (0 / NaN: none)."""
    d = np.nan_to_num(np.asarray(distance_m, dtype=np.float64), nan=0.0, posinf=0.0)
    return ultra_angle_offset_q16(np.round(np.clip(d, 0, 16.0) * 4000)) / 65536.0


def _capsule_checksum(rows: np.ndarray) -> np.ndarray:
    return np.bitwise_xor.reduce(rows[:, 2:], axis=1)


def _capsules_ok(rows: np.ndarray) -> np.ndarray:
    """Which (n, size) rows are whole capsules: sync nibbles and checksum."""
    got = (rows[:, 0] & 0x0F) | ((rows[:, 1] & 0x0F) << 4)
    return (
        ((rows[:, 0] >> 4) == 0xA) & ((rows[:, 1] >> 4) == 0x5) & (_capsule_checksum(rows) == got)
    )


def _start_q6(rows: np.ndarray) -> np.ndarray:
    return (rows[:, 2].astype(np.int64) | rows[:, 3].astype(np.int64) << 8) & 0x7FFF


def _first_flag(rows: np.ndarray) -> np.ndarray:
    return (rows[:, 3] & 0x80) != 0


def _wrap_q6(angle_q6: np.ndarray) -> np.ndarray:
    return np.where(
        angle_q6 < 0,
        angle_q6 + Q6_TURN,
        np.where(angle_q6 >= Q6_TURN, angle_q6 - Q6_TURN, angle_q6),
    )


def _raw_angles_q16(start: np.ndarray, nxt: np.ndarray, n: int) -> np.ndarray:
    """(m, n) raw angles (q16 degrees) of the samples of capsules with start angles `start`
    followed by capsules starting at `nxt` (q6), as a host interpolates them."""
    diff_q8 = (nxt - start) << 2
    diff_q8 = np.where(start > nxt, diff_q8 + (360 << 8), diff_q8)
    inc_q16 = (diff_q8 << 3) if n == CAPSULE_SAMPLES else (diff_q8 << 3) // 3
    return (start << 10)[:, None] + inc_q16[:, None] * np.arange(n)


def decode_capsules(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(angle_q6, distance_q2) of the samples of legacy capsules rows[:-1] (the last row only
    ends the interpolation), flattened in order."""
    start = _start_q6(rows)
    raw = _raw_angles_q16(start[:-1], start[1:], CAPSULE_SAMPLES)
    cab = rows[:-1, 4:].reshape(-1, 16, 5).astype(np.int64)
    d1 = cab[:, :, 0] | cab[:, :, 1] << 8
    d2 = cab[:, :, 2] | cab[:, :, 3] << 8
    off1 = (cab[:, :, 4] & 0xF) | ((d1 & 3) << 4)
    off2 = (cab[:, :, 4] >> 4) | ((d2 & 3) << 4)
    dist = np.stack((d1 & 0xFFFC, d2 & 0xFFFC), axis=2).reshape(len(raw), -1)
    off = np.stack((off1, off2), axis=2).reshape(len(raw), -1)
    angle = _wrap_q6((raw - (off << 13)) >> 10)
    return angle.ravel(), dist.ravel()


def decode_ultra_capsules(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(angle_q6, distance_q2) of the samples of ultra capsules rows[:-1] (the last row ends
    the interpolation and gives the last cabin's next distance), flattened in order."""
    start = _start_q6(rows)
    raw = _raw_angles_q16(start[:-1], start[1:], ULTRA_SAMPLES)
    b = rows[:, 4:].reshape(len(rows), 32, 4).astype(np.int64)
    word = b[:, :, 0] | b[:, :, 1] << 8 | b[:, :, 2] << 16 | b[:, :, 3] << 24
    code = word & 0xFFF
    code_next = np.concatenate((code[:-1, 1:], code[1:, :1]), axis=1)  # the following cabin's
    word = word[:-1]
    m1, s1 = _VBS_MM[code[:-1]], _VBS_SHIFT[code[:-1]]
    m2, s2 = _VBS_MM[code_next], _VBS_SHIFT[code_next]
    p1 = ((word >> 12) & 0x3FF) - (((word >> 12) & 0x200) << 1)  # signed 10 bits
    p2 = (word >> 22) - ((word >> 22 & 0x200) << 1)
    borrow = (m1 == 0) & (m2 != 0)  # an empty first sample: predict from the next cabin
    base1, s1 = np.where(borrow, m2, m1), np.where(borrow, s2, s1)
    low, high = _ULTRA_INVALID
    d1 = np.where((p1 == low) | (p1 == high), 0, base1 + p1 * (1 << s1))
    d2 = np.where((p2 == low) | (p2 == high), 0, m2 + p2 * (1 << s2))
    mm = np.stack((m1, d1, d2), axis=2).reshape(len(raw), -1)
    dist_q2 = np.where((mm > 0) & (mm <= 0xFFFF >> 2), mm << 2, 0)  # garbage → no return
    angle = _wrap_q6((raw - ultra_angle_offset_q16(dist_q2)) >> 10)
    return angle.ravel(), dist_q2.ravel()


class CapsuleWriter:
    """Device side of EXPRESS_SCAN: sample bearings and distances in, capsules out.

    ``data_type`` is ``DataType.EXPRESS_SCAN`` (legacy capsules: 32 samples, 1 mm, a per-sample
    angle compensation dθ of 0…7.875°) or ``DataType.ULTRA_SCAN`` (96 samples, variable-scale
    distances, the compensation left to the host's :func:`ultra_angle_offset_q16`). The
    sensor's raw angle of each sample is its bearing plus that compensation; a capsule goes
    out once the next one's first sample is known (its start angle ends the interpolation).
    """

    def __init__(self, data_type: int):
        if data_type not in (DataType.EXPRESS_SCAN, DataType.ULTRA_SCAN):
            raise ValueError(f"no capsules of type {data_type:#x}")
        self.data_type = data_type
        self.n = CAPSULE_SAMPLES if data_type == DataType.EXPRESS_SCAN else ULTRA_SAMPLES
        self.capsules = 0
        self._bearing = np.zeros(0, np.int64)  # q6
        self._dist = np.zeros(0, np.int64)  # q2

    def add(self, angle_q6, distance_q2) -> bytes:
        """Samples (bearing q6, distance q2) in; the capsules they complete out."""
        self._bearing = np.concatenate((self._bearing, np.asarray(angle_q6, np.int64)))
        self._dist = np.concatenate((self._dist, np.asarray(distance_q2, np.int64)))
        n = self.n
        k = (len(self._bearing) - 1) // n  # capsules whose successor's first sample is known
        if k <= 0:
            return b""
        take = np.arange(k)[:, None] * n + np.arange(n + 1)  # each with the next one's first
        rows = self._capsules(self._bearing[take], self._dist[take])
        self._bearing, self._dist = self._bearing[k * n :], self._dist[k * n :]
        return rows.tobytes()

    def _capsules(self, bearing: np.ndarray, dist_q2: np.ndarray) -> np.ndarray:
        """(k, size) capsule bytes from (k, n + 1) samples (the last of a row: the next one's
        first)."""
        mm = np.clip((dist_q2 + 2) >> 2, 0, 0x3FFF)
        ends = mm[:, [0, -1]]
        ultra = self.data_type == DataType.ULTRA_SCAN
        if ultra:  # the host compensates with the distance it decodes
            ends = varbitscale_decode(varbitscale_encode(ends))[0]
        raw_ends = (bearing[:, [0, -1]] << 10) + ultra_angle_offset_q16(ends << 2)
        start = ((raw_ends + 512) >> 10) % Q6_TURN
        if ultra:
            body = self._ultra_body(mm).view(np.uint8).reshape(len(mm), -1)
        else:
            raw = _raw_angles_q16(start[:, 0], start[:, 1], self.n)
            body = self._legacy_body(raw, bearing[:, :-1], mm[:, :-1])
        word = start[:, 0].copy()
        if self.capsules == 0:
            word[0] |= 0x8000  # the first capsule of the scan
        self.capsules += len(mm)
        rows = np.empty((len(mm), 4 + body.shape[1]), np.uint8)
        rows[:, 2], rows[:, 3], rows[:, 4:] = word & 0xFF, word >> 8, body
        cs = _capsule_checksum(rows)
        rows[:, 0], rows[:, 1] = 0xA0 | (cs & 0xF), 0x50 | (cs >> 4)
        return rows

    @staticmethod
    def _legacy_body(raw_q16: np.ndarray, bearing_q6: np.ndarray, mm: np.ndarray) -> np.ndarray:
        lag = (raw_q16 - (bearing_q6 << 10) + (180 << 16)) % (360 << 16) - (180 << 16)
        off = np.clip((lag + 4096) >> 13, 0, 63)  # dθ in q3, 0…7.875° as the SDK reads it
        word = (mm << 2) | (off >> 4)
        d1, d2, o1, o2 = word[:, 0::2], word[:, 1::2], off[:, 0::2], off[:, 1::2]
        cab = np.stack(
            (d1 & 0xFF, d1 >> 8, d2 & 0xFF, d2 >> 8, (o1 & 0xF) | (o2 & 0xF) << 4), axis=2
        )
        return cab.reshape(len(mm), -1).astype(np.uint8)

    @staticmethod
    def _ultra_body(mm: np.ndarray) -> np.ndarray:
        code = varbitscale_encode(mm[:, 0::3])  # 33 a row: its cabins' and the next one's first
        m, s = varbitscale_decode(code)
        m1, s1, m2, s2 = m[:, :-1], s[:, :-1], m[:, 1:], s[:, 1:]
        borrow = (m1 == 0) & (m2 != 0)
        base1, s1 = np.where(borrow, m2, m1), np.where(borrow, s2, s1)

        def predict(target, base, shift):
            step = 1 << shift
            p = np.floor_divide(target - base + step // 2, step)
            ok = (target > 0) & (p >= -511) & (p <= 510) & (base + p * step > 0)
            return np.where(ok, p, -512) & 0x3FF

        word = (
            code[:, :-1]
            | predict(mm[:, 1:-1:3], base1, s1) << 12
            | predict(mm[:, 2::3], m2, s2) << 22
        )
        return np.ascontiguousarray(word.astype("<u4"))


def _capsule_runs(seg: np.ndarray, size: int) -> tuple[list[tuple[int, int]], int, int]:
    """The runs of whole capsules in ``seg``: ([(offset, count)], bytes used, bytes dropped).

    Capsules follow each other; after a bad one the next offset whose sync nibbles and
    checksum pass is taken. A tail that may still become a capsule is left unused.
    """
    runs, i, dropped = [], 0, 0
    while len(seg) - i >= size:
        m = (len(seg) - i) // size
        ok = _capsules_ok(seg[i : i + m * size].reshape(m, size))
        good = int(np.argmin(ok)) if not ok.all() else m
        if good:
            runs.append((i, good))
            i += good * size
        if good == m:
            break
        bad, j = i, i + 1
        heads = np.flatnonzero((seg[i + 1 :] >> 4) == 0xA) + i + 1
        for j in heads.tolist():
            if j + size > len(seg):
                break  # may be a capsule still arriving
            if (seg[j + 1] >> 4) == 0x5 and _capsules_ok(seg[j : j + size][None])[0]:
                break
        else:
            j = len(seg)
        dropped += j - bad
        i = j
    return runs, i, dropped


# The SCAN-mode fast path (HostParser._fast_scan): a feed that is a run of whole, valid 5-byte
# samples after any leftover — what a serial read delivers nearly always — is checked and
