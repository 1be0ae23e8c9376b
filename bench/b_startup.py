"""Terminal start-up: launch → window shown → first live points on screen.

The parent stamps time.perf_counter() (CLOCK_MONOTONIC) just before it starts the child
and the child stamps its marks on the same clock (bench/startup_worker.py), so the figures
include the interpreter's start, every import, Qt and GL set-up, connecting the default
link (the virtual robot, real time) and the first frame with points reaching the GL view.
Baseline, same run: an empty PySide6 window (`--bare`) — the floor of Python + Qt.
Under Xvfb (software GL) when there is no $DISPLAY; the X server itself is started before
the clock runs (xvfb-run wraps the child, so its start-up is included: noted as such).
"""
from __future__ import annotations

import json
import subprocess
import sys
import time

from .display import gui_command, gui_env, terminal_display
from .measure import Context


def launch(extra: list[str]) -> dict:
    argv, _ = gui_command([sys.executable, "-m", "bench.startup_worker", *extra])
    start = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=60, env=gui_env())
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if not lines:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"startup worker exited {proc.returncode}: {tail}")
    marks = json.loads(lines[-1])
    return {k: v - start for k, v in marks.items()}


def run(ctx: Context) -> None:
    display = terminal_display()
    r = ctx.result
    repeats = ctx.pick(2, 5)
    shown, points, floor = [], [], []
    for k in range(repeats):
        ctx.log(f"launch {k + 1}/{repeats}")
        bare = launch(["--bare"])
        full = launch([])
        floor.append(bare["shown"])
        shown.append(full["shown"])
        if "points" in full:
            points.append(full["points"])
    r.metric("bare_qt_window_shown_s", floor, "s")
    s = r.metric("window_shown_s", shown, "s")
    r.metric("window_shown_over_bare", [a / b for a, b in zip(shown, floor, strict=False)], "×")
    if not points:
        raise RuntimeError("the terminal never showed live points within 20 s")
    p = r.metric("first_points_s", points, "s")
    r.note(
        f"display: {display}; the clock starts before xvfb-run, so an X server start is included"
    )
    r.goal("launch → window shown ≤ 3 s", s.median, 3.0, False, "s")
    r.goal("launch → first live points on screen ≤ 3 s", p.median, 3.0, False, "s")
