"""The bench's measuring kit: repeated timing, robust statistics, results, the machine.

Every figure the bench reports is a :class:`Stat` — the median of several repeats with its
spread (min, max and the inter-quartile range) — and every speed claim is a ratio against a
baseline measured in the same run, so the noise of a shared machine hits both sides alike.

A benchmark is a function ``run(ctx: Context) -> None`` that fills ``ctx.result`` (a
:class:`Result`) with metrics, ratios, goals and notes.  When a piece it needs is missing it
raises :class:`NotAvailable` with the reason; the suite reports that and goes on.
"""
from __future__ import annotations

import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np


class NotAvailable(Exception):
    """A measurement cannot be taken here (a module has not landed, no X server, …)."""


# ---------------------------------------------------------------------------------------------
# Statistics
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Stat:
    """A median over repeats with its spread.  ``n`` = number of repeats."""

    median: float
    q1: float
    q3: float
    min: float
    max: float
    n: int
    unit: str

    @classmethod
    def of(cls, samples: Iterable[float], unit: str) -> Stat:
        values = sorted(float(v) for v in samples)
        if not values:
            raise ValueError("a statistic of no samples")
        q1, q3 = (np.percentile(values, [25, 75]) if len(values) > 1 else (values[0], values[0]))
        return cls(
            statistics.median(values),
            float(q1),
            float(q3),
            values[0],
            values[-1],
            len(values),
            unit,
        )

    @classmethod
    def exact(cls, value: float, unit: str) -> Stat:
        """A value that is computed, not measured (no spread)."""
        return cls(value, value, value, value, value, 1, unit)

    def as_dict(self) -> dict:
        return {"median": self.median, "q1": self.q1, "q3": self.q3, "min": self.min,
                "max": self.max, "n": self.n, "unit": self.unit}

    def text(self) -> str:
        """"12.3 M points/s [11.9 … 12.6, n=7]" — the median with min … max."""
        if self.n == 1 or self.min == self.max:
            return f"{fmt(self.median)} {self.unit}".rstrip()
        return f"{fmt(self.median)} {self.unit} [{fmt(self.min)} … {fmt(self.max)}, n={self.n}]"


def fmt(x: float) -> str:
    """A number in 3 significant figures, with k / M / G for large values: 52.1 M, 0.734."""
    if x is None or not math.isfinite(x):
        return str(x)
    # Round to 3 figures first, so 999 600 is "1 M", not "1e+03 k".  "k" from 10 000 on
    # (4096 reads better than "4.1 k"), and a k is always 1000.
    a = abs(float(f"{x:.3g}"))
    for threshold, div, suffix in ((1e9, 1e9, " G"), (1e6, 1e6, " M"), (1e4, 1e3, " k")):
        if a >= threshold:
            return f"{x / div:.3g}{suffix}"
    if a >= 100 or float(x).is_integer():
        return f"{x:.0f}"
    return f"{x:.3g}"


def percentiles(values, qs=(50, 99)) -> list[float]:
    v = np.asarray(list(values), dtype=float)
    return [float(x) for x in np.percentile(v, qs)] if v.size else [math.nan for _ in qs]


# ---------------------------------------------------------------------------------------------
# Timing
# ---------------------------------------------------------------------------------------------

Clock = Callable[[], float]


def time_call(fn: Callable[[], object], number: int = 1, clock: Clock = time.perf_counter) -> float:
    """Seconds per call of ``fn`` over ``number`` back-to-back calls.

    ``clock``: wall time (perf_counter) by default; ``time.thread_time`` counts only the CPU
    time of the calling thread, so on a shared machine the time the OS gives to other
    processes is left out (for single-threaded, CPU-bound code)."""
    start = clock()
    for _ in range(number):
        fn()
    return (clock() - start) / number


def calibrate(fn: Callable[[], object], min_time: float = 0.05, max_number: int = 1 << 20,
              clock: Clock = time.perf_counter) -> int:
    """How many back-to-back calls of ``fn`` take at least ``min_time`` (timer noise ≪ 1 %)."""
    number = 1
    while number < max_number:
        if time_call(fn, number, clock) * number >= min_time:
            return number
        number *= 2
    return number


def repeat(fn: Callable[[], object], repeats: int, min_time: float = 0.05,
           clock: Clock = time.perf_counter) -> list[float]:
    """Seconds per call, one figure per repeat, after one warm-up call."""
    fn()
    number = calibrate(fn, min_time, clock=clock)
    return [time_call(fn, number, clock) for _ in range(repeats)]


def paired(
    fast: Callable[[], object],
    slow: Callable[[], object],
    repeats: int,
    min_time: float = 0.05,
    clock: Clock = time.perf_counter,
) -> tuple[list[float], list[float]]:
    """Interleaved timing of two functions: (fast seconds, slow seconds) per repeat.

    Each repeat times one then the other back to back, so a burst of load from another
    process hits both; the per-repeat ratio is then fair even on a busy machine.
    """
    fast()
    slow()
    n_fast, n_slow = calibrate(fast, min_time, clock=clock), calibrate(slow, min_time, clock=clock)
    fast_s, slow_s = [], []
    for _ in range(repeats):
        fast_s.append(time_call(fast, n_fast, clock))
        slow_s.append(time_call(slow, n_slow, clock))
    return fast_s, slow_s


# ---------------------------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------------------------

@dataclass
class Goal:
    text: str            # "p99 ≤ 2 ms"
    measured: float
    target: float
    higher_is_better: bool
    unit: str = ""

    @property
    def met(self) -> bool:
        if not math.isfinite(self.measured):
            return False
        return (
            self.measured >= self.target if self.higher_is_better else self.measured <= self.target
        )

    def as_dict(self) -> dict:
        return {"text": self.text, "measured": self.measured, "target": self.target,
                "higher_is_better": self.higher_is_better, "unit": self.unit, "met": self.met}


@dataclass
class Result:
    """What one benchmark found.  ``status``: "ok", "not available" or "failed"."""

    name: str
    title: str
    status: str = "ok"
    reason: str = ""
    metrics: dict[str, Stat] = field(default_factory=dict)
    goals: list[Goal] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    tables: dict[str, list[dict]] = field(default_factory=dict)
    seconds: float = 0.0
    load_before: float | None = None   # 1-minute load average when it started / ended
    load_after: float | None = None

    def metric(self, key: str, samples, unit: str) -> Stat:
        stat = Stat.of(samples, unit)
        self.metrics[key] = stat
        return stat

    def exact(self, key: str, value: float, unit: str) -> Stat:
        stat = Stat.exact(value, unit)
        self.metrics[key] = stat
        return stat

    def goal(
        self, text: str, measured: float, target: float, higher_is_better: bool, unit: str = ""
    ) -> Goal:
        g = Goal(text, float(measured), float(target), higher_is_better, unit)
        self.goals.append(g)
        return g

    def note(self, text: str) -> None:
        self.notes.append(text)

    def table(self, key: str, rows: list[dict]) -> None:
        self.tables[key] = rows

    def as_dict(self) -> dict:
        return {
            "name": self.name,
            "title": self.title,
            "status": self.status,
            "reason": self.reason,
            "seconds": round(self.seconds, 3),
            "load_before": self.load_before,
            "load_after": self.load_after,
            "metrics": {k: v.as_dict() for k, v in self.metrics.items()},
            "goals": [g.as_dict() for g in self.goals],
            "notes": list(self.notes),
            "tables": self.tables,
        }


@dataclass
class Context:
    """What a benchmark gets: the run's settings and its result to fill."""

    result: Result
    quick: bool = False
    log: Callable[[str], None] = lambda text: None

    def pick(self, quick, full):
        """The quick or the full value of a size, a repeat count, a duration."""
        return quick if self.quick else full


# ---------------------------------------------------------------------------------------------
# The machine
# ---------------------------------------------------------------------------------------------

def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def machine() -> dict:
    """CPU, cores, load, OS, Python and library versions: printed with every run."""
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count() or 0
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = []
    info = {
        "cpu": cpu_model(),
        "cores": os.cpu_count() or 0,
        "cores_usable": usable,
        "load_average": load,
        "os": f"{platform.system()} {platform.release()}",
        "python": platform.python_version(),
        "python_impl": platform.python_implementation(),
        "numpy": np.__version__,
    }
    for module in ("serial", "PySide6", "pyqtgraph"):
        try:
            mod = __import__(module)
            info[module if module != "serial" else "pyserial"] = getattr(mod, "__version__", "?")
        except Exception:  # an optional library missing is a fact, not an error
            info[module if module != "serial" else "pyserial"] = "not installed"
    info["executable"] = sys.executable
    info["commit"] = source_commit()
    return info


def source_commit() -> str:
    """The git commit of the code measured ("abc1234", "+dirty" if changed), or "unknown"."""
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    if head.returncode != 0:
        return "unknown"
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
