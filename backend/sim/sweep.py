"""The mirror's sweep orders (docs/protocol.md §4), the one definition the firmware mirrors in C.

Positions are αᵢ = alpha_min + i·step, i = 0 … N−1, N = ⌊(max − min)/step⌋ + 1.  A sweep order
is a cyclic sequence of position indices; :func:`sweep_sequence` returns one period of it with a
flag on each position that starts a new sweep (SCAN_SLICE flag bit0).
"""
from __future__ import annotations

LINEAR = 0
BACK_AND_FORTH = 1
INTERLACED = 2


def position_count(alpha_min_cdeg: int, alpha_max_cdeg: int, alpha_step_cdeg: int) -> int:
    """N = ⌊(max − min)/step⌋ + 1 (1 when the window is a single angle)."""
    return (alpha_max_cdeg - alpha_min_cdeg) // alpha_step_cdeg + 1


def bit_reverse(k: int, bits: int) -> int:
    """`k` with its lowest `bits` bits in reverse order: bit_reverse(1, 3) == 4."""
    r = 0
    for _ in range(bits):
        r = (r << 1) | (k & 1)
        k >>= 1
    return r


def sweep_sequence(n: int, order: int) -> list[tuple[int, bool]]:
    """One period of the cyclic position sequence as (index, starts_a_sweep) pairs.

    - LINEAR: 0, 1, …, N−1 (a sweep starts at 0);
    - BACK_AND_FORTH: 0 … N−1, N−2 … 1 (a new sweep starts at each end: at 0 and at N−1);
    - INTERLACED: bitreverse(k, B) for k = 0 … 2ᴮ−1, B = ⌈log₂ N⌉, skipping indices ≥ N, so
      any prefix of a sweep is spread over the whole window (N = 5 → 0, 4, 2, 1, 3).
    Any other order is treated as LINEAR (the firmware clamps it to 0 anyway).
    """
    if n < 1:
        raise ValueError(f"sweep of {n} positions")
    if order == BACK_AND_FORTH and n > 1:
        down = list(range(n - 2, 0, -1))
        return [(i, i in (0, n - 1)) for i in range(n)] + [(i, False) for i in down]
    if order == INTERLACED:
        bits = (n - 1).bit_length()  # ⌈log₂ n⌉ for n ≥ 1
        indices = [bit_reverse(k, bits) for k in range(1 << bits)]
        return [(i, k == 0) for k, i in enumerate(i for i in indices if i < n)]
    return [(i, i == 0) for i in range(n)]


class Sweep:
    """Walks a sweep sequence position by position (what the firmware does each rotation)."""

    def __init__(self, n: int, order: int):
        self.n = n
        self.order = order
        self._sequence = sweep_sequence(n, order)
        self._k = 0

    @property
    def index(self) -> int:
        """The position index currently commanded."""
        return self._sequence[self._k][0]

    @property
    def starts_sweep(self) -> bool:
        """Whether the current position is the first of a sweep."""
        return self._sequence[self._k][1]

    def advance(self) -> int:
        """Go to the next position; returns its index."""
        self._k = (self._k + 1) % len(self._sequence)
        return self.index
