"""The benchmarks, in the order they run, and the runner that isolates them.

Each entry names a module of this package with a ``run(ctx)`` function.  Modules are
imported when their benchmark runs, so a benchmark whose backend piece has not landed yet
(or that needs a library this machine lacks) is reported "not available: <reason>" and the
rest of the suite still runs.
"""
from __future__ import annotations

import importlib
import os
import time
import traceback

from .measure import Context, NotAvailable, Result

# name → (module, title)
BENCHMARKS: dict[str, tuple[str, str]] = {
    "reconstruct": (
        "bench.b_reconstruct",
        "Reconstruction throughput vs the paper's formula per point",
    ),
    "a1parse": (
        "bench.b_a1parse",
        "A1 host parser vs the PyPI rplidar library, 64-byte and 4 KB reads",
    ),
    "decode": ("bench.b_decode", "Wire decode throughput, clean and with 1 % corruption"),
    "wire": ("bench.b_wire", "Bytes on the wire per sample vs the paper's 8"),
    "latency": (
        "bench.b_latency",
        "End-to-end latency: slice frame on a pty → points and obstacle verdict",
    ),
    "perception": ("bench.b_perception", "Obstacle extraction time per sweep vs point count"),
    "coverage": (
        "bench.b_coverage",
        "Time until every vertical band is seen: linear vs interlaced",
    ),
    "view3d": ("bench.b_view3d", "3D view frame rate and GUI-thread stall while streaming (Xvfb)"),
    "cpu": ("bench.b_cpu", "Terminal CPU while streaming and while nothing changes (Xvfb)"),
    "startup": ("bench.b_startup", "Terminal start-up: launch → window shown → first live points"),
    "aead": ("bench.b_aead", "Keyed link in the gateway: frames/s opened and sealed vs unsecured"),
    "gateway": ("bench.b_gateway", "Gateway scale: robots at full link rate per gateway process"),
    "recording": (
        "bench.b_recording",
        "MCAP recording cost: CPU per robot at full link rate, with vs without",
    ),
    "accuracy": (
        "bench.b_accuracy",
        "Accuracy over the scan window vs the paper's 96–99.5 %, before/after calibration",
    ),
}

QUICK_DEFAULT = ("reconstruct", "decode", "wire", "latency", "perception", "coverage")
"""What `--quick` runs unless `--only` says otherwise: the benchmarks that fit in a minute."""


def select(only: str | None, quick: bool) -> list[str]:
    """Benchmark names to run; ValueError (one line) for an unknown name."""
    if only:
        names = [n.strip() for n in only.split(",") if n.strip()]
        unknown = [n for n in names if n not in BENCHMARKS]
        if unknown:
            raise ValueError(
                f"unknown benchmark {', '.join(unknown)} (known: {', '.join(BENCHMARKS)})"
            )
        return names
    return list(QUICK_DEFAULT if quick else BENCHMARKS)


def run_one(name: str, quick: bool, log=lambda text: None) -> Result:
    """Run one benchmark; never raises (a crash becomes status "failed" with its reason)."""
    module_name, title = BENCHMARKS[name]
    result = Result(name, title)
    ctx = Context(result, quick=quick, log=log)
    start = time.perf_counter()
    result.load_before = _load()
    try:
        module = importlib.import_module(module_name)
        module.run(ctx)
    except NotAvailable as exc:
        result.status, result.reason = "not available", str(exc)
    except ImportError as exc:
        result.status, result.reason = "not available", f"cannot import: {exc}"
    except Exception as exc:  # a bench bug must not hide the other benchmarks' figures
        result.status = "failed"
        result.reason = f"{type(exc).__name__}: {exc}"
        result.notes.append(traceback.format_exc(limit=6))
    result.seconds = time.perf_counter() - start
    result.load_after = _load()
    return result


def _load() -> float | None:
    """The 1-minute load average: how busy the machine was (other processes included)."""
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return None
