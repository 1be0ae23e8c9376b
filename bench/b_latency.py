"""End-to-end latency: last byte of a slice frame into a pty → points, verdict, reacting DRIVE.

A real `serial://` link (pyserial on the slave side of a pseudo-terminal) feeds a
`RobotSession`; the robot's side — writing the virtual robot's uplink into the master side and
reading the session's DRIVEs back — is a process of its own (bench/latency_robot.py), so its
stamps never wait for the interpreter of the process being timed. Per slice, from the robot's
stamp taken right *before* the `os.write` of the slice frame (a lower bound of its last byte's
arrival, so no figure can come out negative; the stamp after the write returned could be
later than the session's own stamps when the session's thread runs at real-time priority — the
"−0.97 ms" p50 of the RT runs before 2026-12-16):

* ``points`` — decoded and its 3D points stored;
* ``verdict`` — the first perception update over the rolling store (two sweeps and the planar
  scan) that includes the slice has published its verdict: the corridor part the arbiter
  decides on, with the session's own schedule (right after a batch with slices, ≥ 50 ms apart);
* ``obstacles`` — that update has finished: clusters, boxes and tracks too;
* ``drive`` — **slice → reacting DRIVE on the wire**: in AUTO, a slice showing an obstacle
  0.5–0.9 m ahead of the moving robot (fresh ground each trial, bench/latency_robot.py), to the
  read that brought the last byte of the first DRIVE computed from a verdict that includes it
  (an upper bound of its arrival). ``tick_`` is the same without reacting DRIVEs: the command
  waits for the next 20 Hz tick, as before 2026-12-16 — the same-run baseline.

Each variant runs in a child process: without the GUI, and with the terminal's main window
drawing the robot live (under Xvfb or $DISPLAY) as `mirrorscan` runs it — by default the
backend in a process of its own; `--in-process` (links, perception and control in the
window's process: what recording needs); and with the link thread at real-time priority
(`--rt-priority 20`; run only where the OS allows it, else a note says why). p50 and p99 are
taken per run; the figure is the median over runs with its spread. Reference: the paper's edge
gateway needed 7.42 ms of processing per scan (Table I), a figure from its machine.
"""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

import numpy as np

from .display import gui_command, gui_env
from .measure import Context, NotAvailable

PAPER_PROCESSING_MS = 7.42


RT_PRIORITY = 20  # SCHED_FIFO priority of the link thread in the "rt" variant

# (prefix, description, worker flags, GUI); the GUI variants are the terminal as a user runs it.
VARIANTS: tuple[tuple[str, str, list[str], bool], ...] = (
    ("", "without GUI", [], False),
    (
        "tick_",
        "without GUI, DRIVE on the 20 Hz tick only (no reacting DRIVE: the baseline)",
        ["--no-reactions"],
        False,
    ),
    (
        "gui_",
        "with GUI, default terminal (`mirrorscan`: backend in its own process)",
        ["--gui"],
        True,
    ),
    ("gui_inproc_", "with GUI, `mirrorscan --in-process`", ["--gui", "--in-process"], True),
    (
        "gui_rt_",
        f"with GUI, `mirrorscan --rt-priority {RT_PRIORITY}`",
        ["--gui", "--rt-priority", str(RT_PRIORITY)],
        True,
    ),
)
KEYS = (
    ("points_ms", "points"),
    ("verdict_ms", "verdict"),
    ("obstacles_ms", "obstacles"),
    ("drive_ms", "drive"),
)


def run_worker(flags: list[str], gui: bool, slices: int, trials: int, timeout: float) -> dict:
    argv = [
        sys.executable,
        "-m",
        "bench.latency_worker",
        "--slices",
        str(slices),
        "--trials",
        str(trials),
    ]
    env = None
    if gui:
        argv, _ = gui_command(argv + flags)
        env = gui_env()
    else:
        argv += flags
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=timeout, env=env)
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if not lines:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(
            f"latency worker{' (GUI)' if gui else ''} exited {proc.returncode}: {tail}"
        )
    result = json.loads(lines[-1])
    if "error" in result:
        raise RuntimeError(f"latency worker{' (GUI)' if gui else ''}: {result['error']}")
    return result


def run(ctx: Context) -> None:
    try:
        import serial  # noqa: F401

        from backend.session import RobotSession  # noqa: F401
    except ImportError as exc:
        raise NotAvailable(f"serial link or session: {exc}") from None
    r = ctx.result
    runs = ctx.pick(1, 3)
    slices = ctx.pick(40, 100)  # at 133 ms a slice: 5 s / 13 s a run
    trials = ctx.pick(15, 30)  # ≤ 14 rotations each, most take 3–5: ~ 8 s / 16 s a run
    variants = list(VARIANTS[:2])
    try:
        gui_command([])
        variants += VARIANTS[2:4]
        from backend.realtime import realtime_refusal

        refusal = realtime_refusal(RT_PRIORITY)
        if refusal is None:
            variants.append(VARIANTS[4])
        else:
            r.note(f"{VARIANTS[4][1]}: not run: {refusal}")
    except NotAvailable as exc:
        r.note(f"with GUI: not available: {exc}")
    per_run: dict[str, dict[str, list[np.ndarray]]] = {
        v[0]: {key: [] for key, _ in KEYS} for v in variants
    }
    extra: dict[str, dict[str, Any]] = {
        v[0]: {"write_us": [], "drive_slower": [], "store": None, "trials_moving": 0}
        for v in variants
    }
    for k in range(runs):  # runs outer, variants inner: all see the same machine load
        for variant in list(variants):
            prefix, what, flags, gui = variant
            ctx.log(f"{what}, run {k + 1}/{runs}, {slices} slices + {trials} drive trials")
            try:
                out = run_worker(flags, gui, slices, trials, timeout=240)
            except (RuntimeError, subprocess.TimeoutExpired, NotAvailable) as exc:
                if not gui:
                    raise
                r.note(f"{what}: not available: {exc}")
                variants.remove(variant)
                continue
            for key, _ in KEYS:
                per_run[prefix][key].append(np.asarray(out.get(key, ()), float))
            e = extra[prefix]
            e["write_us"] += out.get("write_us", [])
            e["drive_slower"] += out.get("drive_slower", [])
            e["store"] = out.get("store_points")
            e["trials_moving"] += out.get("trials_moving", 0)
    p99, p50 = {}, {}
    for prefix, what, _, _ in variants:
        for key, label in KEYS:
            runs_data = [v for v in per_run[prefix][key] if v.size]
            if not runs_data:
                continue
            p50[prefix + label] = r.metric(
                f"{prefix}{label}_p50_ms", [np.percentile(v, 50) for v in runs_data], "ms"
            ).median
            p99[prefix + label] = r.metric(
                f"{prefix}{label}_p99_ms", [np.percentile(v, 99) for v in runs_data], "ms"
            ).median
        e = extra[prefix]
        writes = np.asarray(e["write_us"], float)
        slower, reacting = sum(e["drive_slower"]), len(e["drive_slower"])
        writes_text = (
            f"{np.percentile(writes, 50):.0f} µs p50, {np.percentile(writes, 99):.0f} µs p99"
            if writes.size
            else "-"
        )
        r.note(
            f"{what}: {runs} run(s) × {slices} slices + {trials} drive trials "
            f"({e['trials_moving']} with the robot moving; {slower} of {reacting} reacting "
            f"DRIVEs slower, the rest a new arc); store of {e['store']} points when perception "
            f"runs; the robot's slice writes took {writes_text}"
        )

    r.goal("p99 slice → points stored ≤ 2 ms (no GUI)", p99["points"], 2.0, False, "ms")
    r.goal("p99 slice → verdict ≤ 1 ms (no GUI)", p99["verdict"], 1.0, False, "ms")
    if "drive" in p99:
        r.goal(
            "p99 slice → reacting DRIVE on the wire ≤ 3 ms (no GUI)", p99["drive"], 3.0, False, "ms"
        )
    if "drive" in p50 and "tick_drive" in p50:
        r.exact("tick_over_reacting_drive_p50", p50["tick_drive"] / p50["drive"], "×")
    if "gui_verdict" in p99:
        r.goal(
            "p99 slice → verdict ≤ 2 ms (GUI running, default terminal: `mirrorscan`)",
            p99["gui_verdict"],
            2.0,
            False,
            "ms",
        )
        r.exact("gui_over_no_gui_verdict_p99", p99["gui_verdict"] / p99["verdict"], "×")
    if "gui_drive" in p99:
        r.goal(
            "p99 slice → reacting DRIVE on the wire ≤ 3 ms "
            "(GUI running, default terminal: `mirrorscan`)",
            p99["gui_drive"],
            3.0,
            False,
            "ms",
        )
    if "gui_inproc_verdict" in p99 and "gui_verdict" in p99:
        r.exact(
            "gui_inproc_over_gui_verdict_p99", p99["gui_inproc_verdict"] / p99["gui_verdict"], "×"
        )
    if "gui_rt_drive" in p99:
        r.goal(
            "p99 slice → reacting DRIVE ≤ 3 ms "
            f"(GUI running: `mirrorscan --rt-priority {RT_PRIORITY}`)",
            p99["gui_rt_drive"],
            3.0,
            False,
            "ms",
        )
    r.exact("paper_processing_over_our_obstacles_p99", PAPER_PROCESSING_MS / p99["obstacles"], "×")
    r.note(
        f"paper: {PAPER_PROCESSING_MS} ms processing per scan on its gateway "
        "(its machine, not this run)"
    )
