"""Bytes on the wire per sample, framing included, vs the paper's 8 bytes of payload.

Computed by encoding real frames (not from the formula in docs/protocol.md §5, which this
checks): a SCAN_SLICE of n samples for windows of 10°, 16°, 40° and 50° at the A1's
≈ 267 samples a rotation (7.5 Hz), and the 360° planar scan in PLANAR_SCAN chunks.  Then
the samples per second that fit through the Uno's 115 200 baud link (11 520 B/s) for each,
against the paper's two floats per sample (8 B, no framing at all: 1440 samples/s).

Measured too: the virtual robot's default stream — its slice bytes per sample and the share
of the link it uses.  These are exact counts, not timings: no repeats, no spread.
"""
from __future__ import annotations

import numpy as np

from .measure import Context, NotAvailable
from .streams import SAMPLES_PER_ROTATION, capture

LINK_BYTES_PER_S = 11_520
PAPER_BYTES_PER_SAMPLE = 8          # two 4-byte floats, no framing
A1_SAMPLES_PER_S = 2_000


def slice_frame_bytes(n: int) -> int:
    from backend import protocol as p

    sl = p.ScanSlice.from_samples(0, 0, 0, 0, 0, np.arange(n) * 80, np.full(n, 1000))
    return len(p.encode(sl))


def run(ctx: Context) -> None:
    try:
        from backend import protocol as p
    except ImportError as exc:
        raise NotAvailable(f"backend.protocol: {exc}") from None
    r = ctx.result
    rows = []
    for window in (10, 16, 40, 50):
        n = round(SAMPLES_PER_ROTATION * window / 360)
        size = slice_frame_bytes(n)
        per_sample = size / n
        rows.append({"window": f"{window}°", "samples/slice": n, "frame bytes": size,
                     "bytes/sample": round(per_sample, 2),
                     "samples/s at 115200": round(LINK_BYTES_PER_S / per_sample),
                     "vs paper": f"{PAPER_BYTES_PER_SAMPLE / per_sample:.2f}×"})
        r.exact(f"bytes_per_sample_{window}deg", per_sample, "B")
    rows.append(
        {
            "window": "paper (2 floats)",
            "samples/slice": "—",
            "frame bytes": "—",
            "bytes/sample": PAPER_BYTES_PER_SAMPLE,
            "samples/s at 115200": LINK_BYTES_PER_S // PAPER_BYTES_PER_SAMPLE,
            "vs paper": "1×",
        }
    )
    r.table("slices", rows)

    # The planar rotation: 267 − 30 samples outside the default window in chunks of ≤ 83.
    planar_n = SAMPLES_PER_ROTATION - 30
    chunks = np.array_split(np.arange(planar_n), -(-planar_n // p.PLANAR_SCAN_MAX_SAMPLES))
    planar_bytes = sum(
        len(p.encode(p.PlanarScan.from_samples(0, k, 0, c * 80, np.full(c.size, 1000))))
        for k, c in enumerate(chunks)
    )
    r.exact("planar_bytes_per_sample", planar_bytes / planar_n, "B")

    default = r.metrics["bytes_per_sample_40deg"].median
    r.exact("default_window_samples_per_s_at_115200", LINK_BYTES_PER_S / default, "samples/s")
    r.exact("paper_samples_per_s_at_115200", LINK_BYTES_PER_S / PAPER_BYTES_PER_SAMPLE, "samples/s")
    r.exact("default_vs_paper_bytes", PAPER_BYTES_PER_SAMPLE / default, "×")

    seconds = ctx.pick(10.0, 30.0)
    stream, source = capture(seconds)
    decoder = p.Decoder()
    messages = decoder.feed(stream)
    slices = [m for m in messages if isinstance(m, p.ScanSlice)]
    slice_bytes = sum(len(p.encode(m)) for m in slices)
    slice_samples = sum(m.n_samples for m in slices)
    r.exact("robot_slice_bytes_per_sample", slice_bytes / max(1, slice_samples), "B")
    r.exact("robot_stream_bytes_per_s", len(stream) / seconds, "B/s")
    util = r.exact("robot_link_utilisation", len(stream) / seconds / LINK_BYTES_PER_S * 100, "%")
    r.note(f"robot stream: {source}")

    r.goal("default window fits the A1's 2000 samples/s through 115200 baud",
           LINK_BYTES_PER_S / default, A1_SAMPLES_PER_S, True, "samples/s")
    r.goal("default stream leaves headroom on the link (≤ 80 % used)", util.median, 80, False, "%")
