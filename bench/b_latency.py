"""End-to-end latency: last byte of a slice frame written to a pty → points and obstacle verdict.

A real `serial://` link (pyserial on the slave side of a pseudo-terminal) feeds a
`RobotSession`; the bench writes the virtual robot's uplink into the master side and times
every slice (bench/latency_worker.py has the details).  Three figures per slice:

* ``points`` — decoded and its 3D points stored;
* ``verdict`` — the first perception update over the rolling store (two sweeps and the
  planar scan) that includes the slice has published its verdict: the corridor part the
  arbiter decides on (clearance, blocking columns), with the session's own schedule (right
  after a batch with slices, ≥ 50 ms apart);
* ``obstacles`` — that update has finished: clusters, boxes and tracks too.  Until
  2026-12-13 05:00 UTC the verdict was published only here, and ``verdict`` timed this.

Each variant runs in a child process: without the GUI, and with the terminal's main window
drawing the robot live (under Xvfb or $DISPLAY) in three set-ups — one process (`mirrorscan`),
the backend in a process of its own (`--backend-process`), and that with the link thread at
real-time priority (`--rt-priority 20`; run only where the OS allows it, else a note says why).  p50 and p99 are taken per run; the figure
is the median over runs with its spread.  Reference: the paper's edge gateway needed
7.42 ms of processing per scan (Table I), a figure from its machine, not this run.
"""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from .display import gui_command, gui_env
from .harness import Context, NotAvailable

PAPER_PROCESSING_MS = 7.42


RT_PRIORITY = 20  # SCHED_FIFO priority of the link thread in the "process_rt" variant

# (prefix, description, worker flags); None = no GUI.  The GUI variants are the terminal as a
# user runs it: `mirrorscan` (one process), `--backend-process`, and with `--rt-priority`.
VARIANTS = (
    ("", "without GUI", None),
    ("gui_", "with GUI, one process", ["--gui"]),
    ("gui_process_", "with GUI, backend in its own process", ["--gui", "--backend-process"]),
    ("gui_process_rt_", f"with GUI, backend process, link thread at RT priority {RT_PRIORITY}",
     ["--gui", "--backend-process", "--rt-priority", str(RT_PRIORITY)]),
)


def run_worker(flags: list[str] | None, slices: int, timeout: float) -> dict:
    argv = [sys.executable, "-m", "bench.latency_worker", "--slices", str(slices)]
    env = None
    gui = flags is not None
    if gui:
        argv, _ = gui_command(argv + flags)
        env = gui_env()
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=timeout, env=env)
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if not lines:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"latency worker{' (GUI)' if gui else ''} exited {proc.returncode}: {tail}")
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
    slices = ctx.pick(40, 150)  # at 133 ms a slice: 5 s / 20 s a run
    variants = [VARIANTS[0]]
    try:
        gui_command([])
        variants += VARIANTS[1:3]
        from backend.realtime import realtime_refusal
        refusal = realtime_refusal(RT_PRIORITY)
        if refusal is None:
            variants.append(VARIANTS[3])
        else:
            r.note(f"{VARIANTS[3][1]}: not run: {refusal}")
    except NotAvailable as exc:
        r.note(f"with GUI: not available: {exc}")
    keys = (("points_ms", "points"), ("verdict_ms", "verdict"), ("obstacles_ms", "obstacles"))
    per_run = {prefix: {key: [] for key, _ in keys} for prefix, _, _ in variants}
    store = {}
    for k in range(runs):  # runs outer, variants inner: all see the same machine load
        for variant in list(variants):
            prefix, what, flags = variant
            ctx.log(f"{what}, run {k + 1}/{runs}, {slices} slices")
            try:
                out = run_worker(flags, slices, timeout=120)
            except (RuntimeError, subprocess.TimeoutExpired, NotAvailable) as exc:
                if flags is None:
                    raise
                r.note(f"{what}: not available: {exc}")
                variants.remove(variant)
                continue
            for key, _ in keys:
                per_run[prefix][key].append(np.asarray(out.get(key, ()), float))
            store[prefix] = out.get("store_points")
    p99 = {}
    for prefix, what, _ in variants:
        for key, label in keys:
            runs_data = [v for v in per_run[prefix][key] if v.size]
            if not runs_data:
                continue
            r.metric(f"{prefix}{label}_p50_ms", [np.percentile(v, 50) for v in runs_data], "ms")
            stat = r.metric(f"{prefix}{label}_p99_ms", [np.percentile(v, 99) for v in runs_data], "ms")
            p99[prefix + label] = stat.median
        r.note(f"{what}: {runs} run(s) × {slices} slices, store of "
               f"{store.get(prefix)} points (two sweeps + planar) when perception runs")

    r.goal("p99 slice → points stored ≤ 2 ms (no GUI)", p99["points"], 2.0, False, "ms")
    r.goal("p99 slice → points + verdict ≤ 2 ms (no GUI)", p99["verdict"], 2.0, False, "ms")
    if "gui_verdict" in p99:
        r.goal("p99 slice → points + verdict ≤ 2 ms (GUI running, one process: `mirrorscan`)",
               p99["gui_verdict"], 2.0, False, "ms")
        r.exact("gui_over_no_gui_p99", p99["gui_verdict"] / p99["verdict"], "×")
    if "gui_process_verdict" in p99:
        r.exact("gui_process_over_gui_p99", p99["gui_process_verdict"] / p99["gui_verdict"], "×")
    if "gui_process_rt_verdict" in p99:
        r.goal(f"p99 slice → points + verdict ≤ 2 ms (GUI running: `mirrorscan --backend-process "
               f"--rt-priority {RT_PRIORITY}`)", p99["gui_process_rt_verdict"], 2.0, False, "ms")
        r.exact("gui_process_rt_over_gui_p99", p99["gui_process_rt_verdict"] / p99["gui_verdict"], "×")
    r.exact("paper_processing_over_our_obstacles_p99", PAPER_PROCESSING_MS / p99["obstacles"], "×")
    r.note(f"paper: {PAPER_PROCESSING_MS} ms processing per scan on its gateway (its machine, not this run)")
