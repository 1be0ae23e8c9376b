"""The figures README.md quotes, with the machine each was measured on.

`python -m bench` prints them next to this run's values for the benchmarks it ran, so a user
sees at once which claims hold on their machine.  tests/test_bench.py checks that every
claim's text is in README.md (whitespace aside) in the paragraph that names its machine, so
the two cannot drift apart: a README figure changes here and there together.
"""

from __future__ import annotations

from dataclasses import dataclass

from .measure import Result, fmt

EPYC = (
    "AMD EPYC, 2 cores, Mesa llvmpipe (2026-12-13 04:58 UTC, "
    "docs/results/bench-2026-12-13T0458.json)"
)
XEON = "Intel Xeon 2.00 GHz, 2 cores (2026-12-16, load 8–11 from other work on the machine)"


@dataclass(frozen=True)
class Claim:
    benchmark: str
    metric: str
    value: float
    unit: str
    readme_text: str  # as it stands in README.md
    machine: str
    higher_is_better: bool = False


CLAIMS = [
    Claim("latency", "points_p99_ms", 0.55, "ms", "stored 0.55 ms (p99)", EPYC),
    Claim("latency", "verdict_p50_ms", 0.63, "ms", "0.63 ms (p50)", EPYC),
    Claim("latency", "verdict_p99_ms", 1.06, "ms", "1.06 ms (p99)", EPYC),
    Claim("latency", "obstacles_p99_ms", 1.9, "ms", "1.9 ms (p99)", EPYC),
    Claim("latency", "gui_verdict_p99_ms", 2.8, "ms", "2.8 ms in one process", EPYC),
    Claim("latency", "gui_process_rt_verdict_p99_ms", 1.2, "ms", "1.2 ms with", EPYC),
    Claim("gateway", "max_robots_hub_perception_1hz", 150, "robots", "150 robots", EPYC, True),
    Claim("view3d", "fps_1M", 28, "fps", "28–30 fps at 1 M", EPYC, True),
    Claim("view3d", "stall_max_ms_1M", 43, "ms", "more than 43 ms", EPYC),
    Claim("reconstruct", "vs_numpy_out_1M", 2.8, "×", "2.8× plain NumPy", XEON, True),
    Claim("a1parse", "vs_rplidar_64B", 3.1, "×", "3.1× the PyPI `rplidar`", XEON, True),
]


def compare(results: list[Result]) -> list[str]:
    """Lines: each README figure of a benchmark that ran, its machine, and this run's value."""
    ran = {r.name: r for r in results if r.status == "ok"}
    rows = [c for c in CLAIMS if c.benchmark in ran]
    if not rows:
        return []
    lines = ["README.md's figures next to this run's (the README names the machine of each):"]
    for c in rows:
        stat = ran[c.benchmark].metrics.get(c.metric)
        if stat is None:
            now, verdict = "not measured in this run", ""
        else:
            holds = stat.median >= c.value if c.higher_is_better else stat.median <= c.value
            now = f"{fmt(stat.median)} {stat.unit}"
            verdict = "holds here" if holds else "does NOT hold here"
        lines.append(
            f"   {c.benchmark}.{c.metric}: README {fmt(c.value)} {c.unit} on {c.machine}; "
            f"this run {now}{' — ' + verdict if verdict else ''}"
        )
    return lines
