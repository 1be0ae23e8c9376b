"""Recording cost: CPU of one robot at the full link rate with an MCAP recording, against the
same run without one; and the live Foxglove server's cost with a viewer subscribed to every
channel while perception holds 100 k points, against the same run without the server.

Set-up: the virtual robot's uplink (demo scene, default config) captured once, then replayed
by a headless session (`replay://`, one child process per variant and repeat: decode,
reconstruction, store, 10 Hz perception, as the gateway runs them) paced so the bytes arrive
at 11 520 B/s, the 115 200-baud link's full rate. The recording variant adds
backend/mcap_recorder.py: the raw bytes, points, scan, frame tree, obstacles, telemetry and
log channels, zstd chunks flushed every 0.5 s. CPU is the child's process time (all its
threads) from the link's start to its end, as a share of one core; variants alternate, the
figures are medians.

Live part: the same stream at the same rate into a store that already holds 100 k points (a
terminal that has streamed for minutes), with `--serve` — the SDK's WebSocket server and
bench/foxglove_client.py (its own process) subscribed to every channel before the replay
starts — against the same run without the server. The points channel carries each stored
point once, so its cost follows the point rate, not the store's size.
"""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

from .measure import Context, NotAvailable

LINK_BYTES_S = 11_520       # 115 200 baud, 8N1
GOAL_EXTRA = 0.10           # ≤ 10 % more CPU per robot
LIVE_POINTS = 100_000       # the live Foxglove goal: at 100 k points


def _child(args: list[str]) -> dict:
    proc = subprocess.run([sys.executable, "-m", "bench.recording_worker", *args],
                          capture_output=True, text=True, timeout=600)
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if not lines:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"recording_worker exited {proc.returncode}: {tail}")
    return json.loads(lines[-1])


def _capture(path: Path, link_seconds: float) -> None:
    """The virtual robot's uplink (demo scene, seed 1) for `link_seconds` of its clock."""
    from backend.links import open_link
    from backend.session import RobotSession

    session = RobotSession(open_link("sim://demo", seed=1, speed="max"))
    session.start_capture(path)
    session.link.stop_at = link_seconds
    session.start()
    session.link.wait(600)
    session.stop()


def run(ctx: Context) -> None:
    try:
        import backend.mcap_recorder  # noqa: F401
    except ImportError as exc:
        raise NotAvailable(f"the foxglove extra: {exc}") from None
    from backend.recording import RX, read_capture

    r = ctx.result
    seconds = ctx.pick(10.0, 30.0)
    repeats = ctx.pick(3, 5)
    with tempfile.TemporaryDirectory() as tmp:
        capture = Path(tmp) / "uplink.mscap"
        _capture(capture, seconds * 1.8)   # the demo stream fills ≈ 58 % of the link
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
        # the live part: the same stream at the full link rate into a store that already holds
        # LIVE_POINTS points (older than perception's age, as in a terminal that has streamed
        # for minutes), with and without a viewer subscribed to every channel
        live: dict[str, list[dict]] = {"plain": [], "foxglove": []}
        for k in range(repeats):
            for key in live:
                ctx.log(f"live {key}, repeat {k + 1}/{repeats}")
                extra = ["--serve"] if key == "foxglove" else []
                live[key].append(
                    _child([str(capture), f"{speed:.4f}", "--prefill", str(LIVE_POINTS), *extra])
                )
    _live_figures(r, live)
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
    r.note(
        f"one robot per process, replay:// of the demo uplink at {speed:.2f}× = {LINK_BYTES_S} "
        "B/s, "
        f"{span:.0f} s per run, {repeats} repeats alternated; ratio = per-repeat pairs, median"
    )
    r.goal(
        f"recording ≤ {GOAL_EXTRA:.0%} more CPU per robot", ratio.median, 1 + GOAL_EXTRA, False, "×"
    )


def _live_figures(r, live: dict[str, list[dict]]) -> None:
    pct = {key: [100.0 * o["cpu_s"] / o["wall_s"] for o in outs] for key, outs in live.items()}
    plain = r.metric("live_cpu_pct_without_server", pct["plain"], "%")
    served = r.metric("live_cpu_pct_with_foxglove_viewer", pct["foxglove"], "%")
    ratio = r.metric("live_cpu_ratio_foxglove_over_plain",
                     sorted(f / p for f, p in zip(pct["foxglove"], pct["plain"], strict=True)), "×")
    r.metric("live_points_held_at_end", [o["points_held"] for o in live["foxglove"]], "")
    out = live["foxglove"][-1]
    r.exact("live_viewer_bytes_per_s", out["viewer_bytes"] / out["wall_s"], "B/s")
    r.exact("live_viewer_messages_per_s", out["viewer_messages"] / out["wall_s"], "/s")
    r.table("live Foxglove cost at 100 k points", [
        {"variant": "without the server", "CPU % of a core": plain},
        {"variant": "--foxglove, a viewer subscribed to every channel", "CPU % of a core": served},
    ])
    r.note(
        f"live: the same stream at the full link rate into a store already holding {LIVE_POINTS} "
        f"points; {len(live['plain'])} repeats alternated; the viewer runs in a process of its own "
        "and gets every new point once (the points channel carries each stored point once)"
    )
    r.goal(f"live Foxglove at {LIVE_POINTS // 1000} k points ≤ {GOAL_EXTRA:.0%} more CPU",
           ratio.median, 1 + GOAL_EXTRA, False, "×")
