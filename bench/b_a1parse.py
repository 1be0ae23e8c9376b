"""The A1 host parser (`backend.rplidar.HostParser`) against the PyPI `rplidar` library.

The stream: seeded SCAN-mode samples (5 bytes each) behind a scan descriptor, fed in reads of
64 bytes (a USB-serial adapter's packet at the A1's 115 200 baud) and of 4096 bytes; clean, and
with 1 % of the bytes replaced by garbage (the resync rule then drops and re-finds samples).

Baselines in the same run, timed interleaved in CPU time of the measuring thread:

* **rplidar (PyPI)** — the library's own sample decoder, `rplidar._process_scan`, on every
  5 bytes of the same reads (its serial reads and generator left out: the strictest form of
  the library; on garbage it raises where ours resyncs, so it is timed on the clean stream);
* **general path** — our parser with its aligned-run fast path switched off (the parser of
  before issue 18: the resync rule's NumPy passes for every read).

Goal (issue 18): ≥ 10× the library at 64-byte reads.
"""

from __future__ import annotations

import time

import numpy as np

from .measure import Context, NotAvailable, paired

READ_SIZES = (64, 4096)


def sample_stream(n: int, seed: int = 5, garbage: float = 0.0) -> bytes:
    from backend import rplidar

    rng = np.random.default_rng(seed)
    data = bytearray(
        rplidar.encode_samples(
            rng.random(n) < 0.004,
            rng.integers(0, 64, n),
            rng.integers(0, 23040, n),
            rng.integers(0, 65536, n),
        )
    )
    if garbage:
        hits = rng.choice(len(data), int(len(data) * garbage), replace=False)
        for i, b in zip(hits.tolist(), rng.integers(0, 256, hits.size).tolist(), strict=True):
            data[i] = b
    return bytes(data)


def run(ctx: Context) -> None:
    try:
        import rplidar as pypi_rplidar

        from backend import rplidar
    except ImportError as exc:
        raise NotAvailable(f"needs backend.rplidar and the PyPI rplidar library: {exc}") from None
    process_scan = pypi_rplidar._process_scan
    r = ctx.result
    repeats = ctx.pick(5, 9)
    n = ctx.pick(4_000, 20_000)

    class GeneralOnly(rplidar.HostParser):
        def _fast_scan(self, buf):
            return None

    def ours(parser_cls, chunks):
        def go():
            parser = parser_cls()
            parser.feed(rplidar.SCAN_DESCRIPTOR)
            for chunk in chunks:
                parser.feed(chunk)
            return parser

        return go

    def library(chunks):
        def go():
            pending, out = b"", []
            for chunk in chunks:
                pending += chunk
                whole = len(pending) - len(pending) % 5
                for i in range(0, whole, 5):
                    out.append(process_scan(pending[i : i + 5]))
                pending = pending[whole:]
            return out

        return go

    rows = []
    for garbage in (0.0, 0.01):
        data = sample_stream(n, garbage=garbage)
        for size in READ_SIZES:
            chunks = [data[i : i + size] for i in range(0, len(data), size)]
            tag = f"{size}B{'_garbage' if garbage else ''}"
            fast, general = ours(rplidar.HostParser, chunks), ours(GeneralOnly, chunks)
            got, want = fast(), general()
            if (got.samples, got.dropped_bytes) != (want.samples, want.dropped_bytes):
                raise AssertionError(f"fast path and general path disagree at {tag}")
            fast_s, general_s = paired(fast, general, repeats, clock=time.thread_time)
            r.metric(f"us_per_read_{tag}", [s / len(chunks) * 1e6 for s in fast_s], "µs")
            vs_general = r.metric(
                f"vs_general_path_{tag}",
                [g / f for f, g in zip(fast_s, general_s, strict=True)],
                "×",
            )
            row = {
                "read": f"{size} B",
                "garbage": f"{garbage:.0%}",
                "µs / read": float(np.median(fast_s)) / len(chunks) * 1e6,
                "vs general path": vs_general,
            }
            if not garbage:
                if len(library(chunks)()) != got.samples:
                    raise AssertionError("the library decoded another number of samples")
                fast_s2, lib_s = paired(fast, library(chunks), repeats, clock=time.thread_time)
                vs_lib = r.metric(
                    f"vs_rplidar_{tag}",
                    [lib / f for f, lib in zip(fast_s2, lib_s, strict=True)],
                    "×",
                )
                r.metric(f"rplidar_us_per_read_{tag}", [s / len(chunks) * 1e6 for s in lib_s], "µs")
                row["vs rplidar (PyPI)"] = vs_lib
                if size == 64:
                    r.goal(
                        "≥ 10× the PyPI rplidar library at 64-byte reads",
                        vs_lib.median,
                        10,
                        True,
                        "×",
                    )
            rows.append(row)
    r.table("reads", rows)
    r.note(
        "timed in CPU time of the measuring thread (time.thread_time); the library's figure is "
        "its per-sample decoder only, without its 5-byte serial reads"
    )
