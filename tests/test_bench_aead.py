"""bench/b_aead.py runs and reports its figures (frames/s opened and sealed, each with the
unsecured rate of the same run and a ratio per repeat). No timing is asserted."""

from __future__ import annotations

from bench import b_aead
from bench.measure import Context, Result


def test_aead_bench_reports_rates_and_ratios_per_repeat():
    result = Result("aead", "test")
    b_aead.run(Context(result, quick=True))
    doc = result.as_dict()
    metrics = doc["metrics"]
    for name in ("keyed", "all_authenticated"):
        for key in (
            f"uplink_{name}_frames_per_s",
            f"uplink_{name}_rate_vs_plain",
            f"uplink_{name}_robots_per_core",
            f"uplink_plain_frames_per_s ({name} run)",
        ):
            assert metrics[key]["n"] >= 3 and metrics[key]["median"] > 0, key
    assert metrics["uplink_keyed_rate_vs_plain"]["median"] < 1.5  # opening costs, never a speed-up
    assert {"downlink_plain_commands_per_s", "downlink_sealed_rate_vs_plain"} <= set(metrics)
    assert [g["text"] for g in doc["goals"]] == [
        "default keyed uplink keeps ≥ 50 % of the plain decode rate",
        "one core opens ≥ 100 robots' keyed uplink",
    ]
    assert "state/telemetry/config" in " ".join(doc["notes"])
