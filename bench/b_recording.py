"""Recording cost: CPU of one robot at the full link rate with an MCAP recording, against the
same run without one.

Set-up: the virtual robot's uplink (demo scene, default config) captured once, then replayed
by a headless session (`replay://`, one child process per variant and repeat: decode,
reconstruction, store, 10 Hz perception, as the gateway runs them) paced so the bytes arrive
at 11 520 B/s, the 115 200-baud link's full rate. The recording variant adds
backend/mcap_recorder.py: the raw bytes, points, scan, frame tree, obstacles, telemetry and
log channels, zstd chunks flushed every 0.5 s. CPU is the child's process time (all its
threads) from the link's start to its end, as a share of one core; variants alternate, the
figures are medians.
"""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

from .harness import Context, NotAvailable

LINK_BYTES_S = 11_520       # 115 200 baud, 8N1
GOAL_EXTRA = 0.10           # ≤ 10 % more CPU per robot


def _child(args: list[str]) -> dict:
    proc = subprocess.run([sys.executable, "-m", "bench.recording_worker", *args],
                          capture_output=True, text=True, timeout=600)
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if not lines:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"recording_worker exited {proc.returncode}: {tail}")
    return json.loads(lines[-1])


def run(ctx: Context) -> None:
    try:
        import backend.mcap_recorder  # noqa: F401
    except ImportError as exc:
        raise NotAvailable(f"the foxglove extra: {exc}") from None
    from backend.links import open_link
    from backend.recording import RX, read_capture
    from backend.session import RobotSession

    r = ctx.result
    seconds = ctx.pick(10.0, 30.0)
    repeats = ctx.pick(3, 5)
    with tempfile.TemporaryDirectory() as tmp:
        capture = Path(tmp) / "uplink.mscap"
        session = RobotSession(open_link("sim://demo", seed=1, speed="max"))
        session.start_capture(capture)
        session.link.stop_at = seconds * 1.8   # the demo stream fills ≈ 58 % of the link
        session.start()
        session.link.wait(300)
        session.stop()
        chunks = read_capture(capture, RX)
        span = chunks[-1].t - chunks[0].t
        rate = sum(len(c.data) for c in chunks) / span
        speed = LINK_BYTES_S / rate
        ctx.log(f"capture {span:.1f} s at {rate:.0f} B/s: replayed at {speed:.2f}×")
        runs: dict[str, list[dict]] = {"plain": [], "mcap": []}
        for k in range(repeats):
            for key in runs:
                ctx.log(f"{key}, repeat {k + 1}/{repeats}")
                extra = ["--record", str(Path(tmp) / f"run{k}.mcap")] if key == "mcap" else []
                runs[key].append(_child([str(capture), f"{speed:.4f}", *extra]))
    pct = {key: [100.0 * o["cpu_s"] / o["wall_s"] for o in outs] for key, outs in runs.items()}
    plain = r.metric("cpu_pct_without_recording", pct["plain"], "%")
    mcap = r.metric("cpu_pct_with_mcap", pct["mcap"], "%")
    ratios = sorted(m / p for m, p in zip(pct["mcap"], pct["plain"], strict=False))
    ratio = r.metric("cpu_ratio_mcap_over_plain", ratios, "×")
    last = runs["mcap"][-1]
    r.exact("link_bytes_per_s", runs["plain"][-1]["bytes"] / runs["plain"][-1]["wall_s"], "B/s")
    r.exact("mcap_bytes_per_link_byte", last["file_bytes"] / max(1, last["bytes"]), "×")
    r.table("recording cost", [
        {"variant": "without recording", "CPU % of a core": plain},
        {"variant": "with --record FILE.mcap", "CPU % of a core": mcap},
    ])
    r.note(f"one robot per process, replay:// of the demo uplink at {speed:.2f}× = {LINK_BYTES_S} B/s, "
           f"{span:.0f} s per run, {repeats} repeats alternated; ratio = per-repeat pairs, median")
    r.goal(f"recording ≤ {GOAL_EXTRA:.0%} more CPU per robot", ratio.median, 1 + GOAL_EXTRA, False, "×")
