"""The A1 host parser (`backend.rplidar.HostParser`) against the PyPI `rplidar` library.

The stream: seeded SCAN-mode samples (5 bytes each) behind a scan descriptor, fed in reads of
64 bytes (a USB-serial adapter's packet at the A1's 115 200 baud) and of 4096 bytes; clean, and
with 1 % of the bytes replaced by garbage (the resync rule then drops and re-finds samples).

Baselines in the same run, timed interleaved in CPU time of the measuring thread:

* **rplidar (PyPI)** — the library's own sample decoder, `rplidar._process_scan`, on every
  5 bytes of the same reads (its serial reads and generator left out: the strictest form of
  the library; on garbage it raises where ours resyncs, so it is timed on the clean stream);
* **general path** — our parser with its aligned-run fast path switched off (the parser of
  before issue 18: the resync rule's NumPy passes for every read);
* **floors** — what any parser returning NumPy arrays pays per read, whatever it decodes:
  one Python call that moves the whole samples out of a bytearray and wraps them in one
  ``np.frombuffer`` (``floor_1_array``), or in the four arrays of a ScanSamples
  (``floor_4_arrays``: three frombuffers and two slices, as the fast path makes them). Their
  ratio to the library bounds what the fast path can reach.

Capsule scans (legacy express, ultra) are timed at 64-byte reads too: µs per read and per
sample (the PyPI library does not decode capsules, so there is no baseline in the same run).

Goal (issue 18): ≥ 10× the library at 64-byte reads.
"""

from __future__ import annotations

import time

import numpy as np

from .measure import Context, NotAvailable, paired, repeat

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


def capsule_stream(data_type: int, n: int, seed: int = 5) -> bytes:
    from backend import rplidar

    rng = np.random.default_rng(seed)
    writer = rplidar.CapsuleWriter(data_type)
    angle = (np.arange(n) * 23040 // 400) % 23040  # 400 samples a turn
    return writer.add(angle, rng.integers(200, 40_000, n))


class _Floor:
    """The per-read work a parser that returns NumPy arrays cannot avoid (see the docstring)."""

    def __init__(self, arrays: int):
        self._buf = bytearray()
        self._arrays = arrays

    def feed(self, data: bytes) -> list:
        buf = self._buf
        buf += data
        whole = len(buf) - len(buf) % 5
        out = buf[:whole]
        del buf[:whole]
        n = whole // 5
        if self._arrays == 1:
            return [np.frombuffer(out, np.uint8)]
        values = np.frombuffer(out, "<u2", 2 * n)
        return [np.frombuffer(out, np.bool_, n, 4 * n), np.frombuffer(out, np.uint8, n, 4 * n),
                values[0::2], values[1::2]]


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

    def floor(arrays, chunks):
        def go():
            parser = _Floor(arrays)
            for chunk in chunks:
                parser.feed(chunk)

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
                    for arrays in (1, 4):
                        floor_s, lib_s2 = paired(floor(arrays, chunks), library(chunks), repeats,
                                                 clock=time.thread_time)
                        key = f"floor_{arrays}_array{'s' if arrays > 1 else ''}"
                        row[f"{key} vs rplidar"] = r.metric(
                            f"{key}_vs_rplidar_64B",
                            [lib / f for f, lib in zip(floor_s, lib_s2, strict=True)],
                            "×",
                        )
                    r.goal(
                        "≥ 10× the PyPI rplidar library at 64-byte reads",
                        vs_lib.median,
                        10,
                        True,
                        "×",
                    )
            rows.append(row)
    r.table("reads", rows)
    capsule_rows = []
    for data_type, name in ((rplidar.DataType.EXPRESS_SCAN, "express"),
                            (rplidar.DataType.ULTRA_SCAN, "ultra")):
        data = capsule_stream(data_type, n)
        chunks = [data[i : i + 64] for i in range(0, len(data), 64)]

        def capsules(data_type=data_type, chunks=chunks):
            parser = rplidar.HostParser()
            parser.feed(rplidar.SCAN_DESCRIPTORS[data_type])
            for chunk in chunks:
                parser.feed(chunk)
            return parser

        samples = capsules().samples
        seconds = repeat(capsules, repeats, clock=time.thread_time)
        per_read = r.metric(f"us_per_read_64B_{name}", [s / len(chunks) * 1e6 for s in seconds],
                            "µs")
        per_sample = r.metric(f"ns_per_sample_64B_{name}", [s / samples * 1e9 for s in seconds],
                              "ns")
        capsule_rows.append({"capsules": name, "µs / read": per_read.median,
                             "ns / sample": per_sample.median})
    r.table("capsule reads (64 B)", capsule_rows)
    r.note(
        "timed in CPU time of the measuring thread (time.thread_time); the library's figure is "
        "its per-sample decoder only, without its 5-byte serial reads"
    )
