"""The bench runs and emits its documented fields. No timing is asserted anywhere here."""
from __future__ import annotations

import json
import subprocess
import sys
import types

import pytest

from bench import report, suite
from bench.measure import NotAvailable, Stat

QUICK_SET = "reconstruct,decode,wire,coverage"


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """One `python -m bench --quick --only …` run shared by the tests below."""
    out = tmp_path_factory.mktemp("bench")
    json_path, md_path = out / "bench.json", out / "perf.md"
    md_path.write_text(
        f"# Perf\n\nprose stays\n\n{report.BEGIN_MARK}\nold\n{report.END_MARK}\n\ntail stays\n"
    )
    proc = subprocess.run(
        [sys.executable, "-m", "bench", "--quick", "--only", QUICK_SET, "--json", str(json_path),
         "--markdown", str(md_path)],
        capture_output=True, text=True, timeout=180,
    )
    return proc, json.loads(json_path.read_text()), md_path.read_text()


def test_quick_run_succeeds_and_describes_the_machine(quick_run):
    proc, doc, _ = quick_run
    assert proc.returncode == 0, proc.stderr
    machine = doc["machine"]
    for key in ("cpu", "cores", "python", "numpy"):
        assert machine[key], key
    assert machine["cores"] >= 1
    assert doc["quick"] is True
    assert machine["cpu"] in proc.stdout


def test_every_selected_benchmark_reports_figures_with_spread(quick_run):
    _, doc, _ = quick_run
    assert list(doc["benchmarks"]) == QUICK_SET.split(",")
    for name, result in doc["benchmarks"].items():
        assert result["status"] == "ok", (name, result["reason"])
        assert result["metrics"], name
        for key, m in result["metrics"].items():
            assert set(m) >= {"median", "q1", "q3", "min", "max", "n", "unit"}, (name, key)
            assert m["min"] <= m["median"] <= m["max"], (name, key)
        assert result["goals"], name
        for g in result["goals"]:
            assert isinstance(g["met"], bool) and g["text"]


def test_documented_fields_are_present(quick_run):
    _, doc, _ = quick_run
    b = doc["benchmarks"]
    rec = b["reconstruct"]["metrics"]
    assert {"reconstruct_points_per_s", "baseline_paper_points_per_s", "speedup_vs_paper"} <= set(
        rec
    )
    assert rec["speedup_vs_paper"]["n"] >= 3          # a ratio per repeat, not one number
    dec = b["decode"]["metrics"]
    assert {
        "clean_MB_per_s",
        "clean_samples_per_s",
        "corrupt_MB_per_s",
        "recovered_intact_frames",
    } <= set(dec)
    wire = b["wire"]["metrics"]
    # docs/protocol.md §5
    assert wire["bytes_per_sample_40deg"]["median"] == pytest.approx(108 / 30)
    assert wire["paper_samples_per_s_at_115200"]["median"] == 1440
    cov = b["coverage"]["metrics"]
    assert cov["interlaced_s"]["median"] < cov["linear_s"]["median"]


def test_markdown_is_spliced_between_the_markers(quick_run):
    _, _, md = quick_run
    assert md.startswith("# Perf\n\nprose stays") and md.rstrip().endswith("tail stays")
    assert "old" not in md.split(report.BEGIN_MARK)[1].split(report.END_MARK)[0]
    assert "### reconstruct" in md and "| benchmark | goal | measured | met |" in md


def test_unknown_benchmark_is_one_line_and_exit_2():
    proc = subprocess.run([sys.executable, "-m", "bench", "--only", "nosuch"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "unknown benchmark nosuch" in proc.stderr


def test_a_missing_piece_is_reported_not_raised(monkeypatch):
    def run(ctx):
        raise NotAvailable("backend.gadget has not landed")
    monkeypatch.setitem(sys.modules, "bench._fake", types.SimpleNamespace(run=run))
    monkeypatch.setitem(suite.BENCHMARKS, "fake", ("bench._fake", "a fake"))
    result = suite.run_one("fake", quick=True)
    assert result.status == "not available" and "has not landed" in result.reason
    assert "not available: backend.gadget" in report.text([result], _machine(), True)


def test_a_crashing_benchmark_is_reported_as_failed(monkeypatch):
    def run(ctx):
        raise ZeroDivisionError("oops")
    monkeypatch.setitem(sys.modules, "bench._boom", types.SimpleNamespace(run=run))
    monkeypatch.setitem(suite.BENCHMARKS, "boom", ("bench._boom", "a crash"))
    result = suite.run_one("boom", quick=True)
    assert result.status == "failed" and "ZeroDivisionError: oops" in result.reason


def test_stat_is_a_median_with_its_spread():
    s = Stat.of([5.0, 1.0, 3.0, 2.0, 4.0], "x")
    assert (s.median, s.min, s.max, s.n) == (3.0, 1.0, 5.0, 5)
    assert s.q1 == 2.0 and s.q3 == 4.0
    with pytest.raises(ValueError):
        Stat.of([], "x")


def _machine():
    from bench.measure import machine
    return machine()


def test_gateway_step_fails_when_perception_is_starved():
    """A step that keeps ingest in time by starving perception must not count as met."""
    from bench.b_gateway import meets_criteria
    step = {"frames_lost": 0, "slices_missing": 0, "robots_overrun": 0, "p99_ms": 1.0,
            "perception_hz_min": 6.2, "perception_hz_watched_min": float("nan")}
    assert meets_criteria(step, 5.0)                       # ingest only: no rate promised
    assert not meets_criteria(step, 5.0, (8.0, 0))         # promised 10 Hz, slowest got 6.2
    assert meets_criteria(dict(step, perception_hz_min=8.4), 5.0, (8.0, 0))
    watched = dict(step, perception_hz_min=1.1, perception_hz_watched_min=3.0)
    assert not meets_criteria(watched, 5.0, (0.8, 8.0))    # a watched robot below the full rate
    assert not meets_criteria(dict(step, p99_ms=5.2), 5.0)


def test_a_saved_run_renders_the_same_markdown(quick_run, tmp_path):
    _, doc, md = quick_run
    target = tmp_path / "perf.md"
    target.write_text(f"intro\n\n{report.BEGIN_MARK}\nstale\n{report.END_MARK}\n")
    saved = tmp_path / "run.json"
    saved.write_text(json.dumps(doc))
    assert report.main([str(saved), "--markdown", str(target)]) == 0
    inside = lambda text: text[text.index(report.BEGIN_MARK):text.index(report.END_MARK)]  # noqa: E731
    assert inside(target.read_text()) == inside(md)  # tables, spreads and goals survive the JSON
    assert "stale" not in target.read_text() and "| coverage |" in target.read_text()
    saved.write_text("{not json")
    assert report.main([str(saved), "--markdown", str(target)]) == 1


@pytest.mark.parametrize(
    "value, text",
    [
        (0.734, "0.734"),
        (4096, "4096"),
        (10_000, "10 k"),
        (65_500, "65.5 k"),
        (655_000, "655 k"),
        (999_600, "1 M"),
        (1_200_000, "1.2 M"),
        (52_100_000, "52.1 M"),
        (3.4e9, "3.4 G"),
        (-65_500, "-65.5 k"),
    ],
)
def test_fmt_scales_k_m_g_by_powers_of_a_thousand(value, text):
    from bench.measure import fmt

    assert fmt(value) == text


def test_readme_figures_are_the_benchs_claims_with_their_machine():
    import re
    from pathlib import Path

    from bench import claims

    readme = " ".join(
        Path(__file__).resolve().parent.parent.joinpath("README.md").read_text().split()
    )
    machines = {claims.EPYC: "AMD EPYC", claims.XEON: "Intel Xeon"}
    for c in claims.CLAIMS:
        text = " ".join(c.readme_text.split())
        assert text in readme, c
        # the machine is named in the same paragraph, before the figure
        before = readme[: readme.index(text)]
        assert machines[c.machine] in before[-900:], c
        assert re.search(rf"{re.escape(fmt_value(c.value))}", text), c


def fmt_value(value: float) -> str:
    return f"{value:g}"


def test_claims_are_printed_next_to_this_runs_figures():
    from bench import claims
    from bench.measure import Result

    r = Result("latency", "t")
    r.metric("verdict_p99_ms", [0.9, 1.0, 1.1], "ms")
    lines = claims.compare([r])
    line = next(x for x in lines if "verdict_p99_ms" in x)
    assert (
        "README 1.06 ms" in line
        and "this run 1 ms" in line
        and "holds here" in line
        and "EPYC" in line
    )
    r.metrics["verdict_p99_ms"] = Stat.of([3.0], "ms")
    assert "does NOT hold here" in next(x for x in claims.compare([r]) if "verdict_p99_ms" in x)
    assert claims.compare([]) == []


def test_gateway_fleet_splits_robots_over_processes():
    """processes=2 (one gateway per core): every robot is served by one of the two, all stored."""
    from bench.b_gateway import HUB_OPTIONS, run_fleet
    from bench.streams import capture, frame_spans

    stream, _ = capture(5.0)
    frames = [stream[a:b] for a, b in frame_spans(stream)]
    res = run_fleet(3, frames, 0.6, ingest_only=True, worker_options=HUB_OPTIONS, processes=2)
    assert res["robots"] == 3 and res["slices"] > 0
    assert res["frames_lost"] == 0 and res["slices_missing"] == 0
