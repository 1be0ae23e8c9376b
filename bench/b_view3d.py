"""3D view frame rate and GUI-thread stall while streaming, at 10 k / 100 k / 1 M points.

The terminal's real window (bench/view3d_worker.py) runs on the live virtual robot with N extra
scene-like points in the session's store (measured once they have aged out of perception's 6 s
window, as a long-running store's points have; view3d_worker --fresh for the old set-up where
perception also chewed all N), fed by a `replay://` capture of the virtual robot at its real pace
(the simulation does not run in the terminal's process), under Xvfb (Mesa llvmpipe: software GL on
the CPU) or $DISPLAY.  Frame rate = frames the GL widget swapped per second; stall = how late a 5 ms
timer on the GUI thread fired (max and p99) — the longest a click or key waited.

Level of detail: the frame builder decimates to `FrameSettings.point_budget` points (app/frames.py)
off the GUI thread.  Variants: the default budget (30 k since issue 18) at each size, the earlier
default of 100 k at 100 k, and no LOD at 100 k and 1 M (the baselines LOD is measured against).  A
second baseline is a bare GLScatterPlotItem of the same point count at the same widget size
(bench/gl_baseline_worker.py): the toolkit's own cost, without the terminal around it. One child
process per variant; the machine's load shows up in both alike.
"""
from __future__ import annotations

import json
import subprocess
import sys

from .display import gui_command, gui_env, terminal_display
from .measure import Context

VARIANTS = [  # (key, store points, point budget: None = the terminal's default, 0 = no LOD)
    ("10k", 10_000, None),
    ("100k", 100_000, None),
    ("100k_budget100k", 100_000, 100_000),  # the default before issue 18
    ("100k_no_lod", 100_000, 0),
    ("1M", 1_000_000, None),
    ("1M_no_lod", 1_000_000, 0),
]


def child(module: str, args: list[str], timeout: float) -> dict:
    argv, _ = gui_command([sys.executable, "-m", module, *args])
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=timeout, env=gui_env())
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if not lines:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"{module} exited {proc.returncode}: {tail}")
    out = json.loads(lines[-1])
    if "error" in out:
        raise RuntimeError(f"{module}: {out['error']}")
    return out


def mid(outs: list[dict], key: str) -> str:
    """The median of one worker figure over the repeats, as text ("?" where none had it)."""
    values = sorted(o[key] for o in outs if o.get(key) is not None)
    return f"{values[len(values) // 2]:.1f}" if values else "?"


def run(ctx: Context) -> None:
    display = terminal_display("widgets.view3d")
    r = ctx.result
    r.note(f"display: {display}")
    seconds = ctx.pick(2.0, 4.0)
    repeats = ctx.pick(1, 3)
    variants = VARIANTS[:3] if ctx.quick else VARIANTS
    # Repeats are the outer loop, so every variant sees the same spread of machine load.
    runs: dict[str, list[dict]] = {key: [] for key, _, _ in variants}
    bare: dict[str, list[dict]] = {"10k": [], "100k": []}
    gl_size = "1000x700"
    for k in range(repeats):
        for key, n, budget in variants:
            args = ["--points", str(n), "--seconds", str(seconds)]
            if budget is not None:
                args += ["--budget", str(budget)]
            ctx.log(f"terminal, {key}, repeat {k + 1}/{repeats}")
            out = child("bench.view3d_worker", args, timeout=120)
            gl_size = out.get("gl_size", gl_size)
            runs[key].append(out)
        for key in bare:
            ctx.log(f"bare GLScatterPlotItem, {key}, repeat {k + 1}/{repeats}")
            n = int(key[:-1]) * 1000
            bare[key].append(
                child(
                    "bench.gl_baseline_worker",
                    ["--points", str(n), "--seconds", str(seconds), "--size", gl_size],
                    timeout=90,
                )
            )
    rows, fps_of = [], {}
    for key, _, _ in variants:
        fps = r.metric(f"fps_{key}", [o["fps"] for o in runs[key]], "fps")
        stall = r.metric(f"stall_max_ms_{key}", [o["stall_max_ms"] for o in runs[key]], "ms")
        r.metric(f"stall_p99_ms_{key}", [o["stall_p99_ms"] for o in runs[key]], "ms")
        fps_of[key] = fps.median
        rows.append(
            {
                "variant": key,
                "store": runs[key][0]["store_points"],
                "drawn": runs[key][0]["drawn_points"],
                "fps": fps,
                "stall max (ms)": stall,
                "GUI thread CPU %": sorted(o["gui_thread_cpu_pct"] for o in runs[key])[
                    len(runs[key]) // 2
                ],
                "paint / swap p50 (ms)": "{} / {}".format(
                    *(mid(runs[key], f) for f in ("paint_ms_p50", "swap_ms_p50"))
                ),
                "frame block max (ms)": mid(runs[key], "frame_block_ms_max"),
                "process CPU %": sorted(o["process_cpu_pct"] for o in runs[key])[
                    len(runs[key]) // 2
                ],
            }
        )
    for key, outs in bare.items():
        fps = r.metric(f"bare_gl_fps_{key}", [o["fps"] for o in outs], "fps")
        stall = r.metric(f"bare_gl_stall_max_ms_{key}", [o["stall_max_ms"] for o in outs], "ms")
        rows.append(
            {
                "variant": f"bare GL {key}",
                "store": outs[0]["points"],
                "drawn": outs[0]["points"],
                "fps": fps,
                "stall max (ms)": stall,
                "GUI thread CPU %": "",
                "process CPU %": "",
                "paint / swap p50 (ms)": "",
                "frame block max (ms)": "",
            }
        )
        if key in fps_of and fps.median > 0:
            r.exact(f"terminal_over_bare_fps_{key}", fps_of[key] / fps.median, "×")
        if f"stall_max_ms_{key}" in r.metrics and stall.median > 0:  # same run, same load
            r.exact(
                f"terminal_over_bare_stall_{key}",
                r.metrics[f"stall_max_ms_{key}"].median / stall.median,
                "×",
            )
    r.table("frame rate and stall", rows)
    r.note(
        f"GL area {gl_size} px in the 1280×800 window; the frame pump builds ≤ 30 frames/s and fps "
        "counts the "
        "GL window's own swaps, so 30 is the ceiling (the bare QOpenGLWidget baseline also swaps "
        "on window "
        f"re-compositions)"
    )
    for size in ("100k", "1M"):
        if f"{size}_no_lod" in fps_of and fps_of[f"{size}_no_lod"] > 0:
            r.exact(f"lod_speedup_at_{size}", fps_of[size] / fps_of[f"{size}_no_lod"], "×")

    # Judged on the default level of detail (issue 18), not on the best variant.
    r.goal(
        "≥ 20 fps at 100 k points with the default level of detail",
        fps_of.get("100k", 0.0),
        20,
        True,
        "fps",
    )
    r.goal(
        "GUI-thread stall ≤ 50 ms at 100 k points with the default level of detail",
        r.metrics["stall_max_ms_100k"].median if "stall_max_ms_100k" in r.metrics else float("nan"),
        50,
        False,
        "ms",
    )
    # Every variant with the default LOD, held to the same stall bound; the no-LOD variants and
    # the earlier 100 k budget are baselines, like the bare GLScatterPlotItem.
    defaults = [k for k, _, budget in variants if budget is None]
    worst_stall = max(r.metrics[f"stall_max_ms_{k}"].median for k in defaults)
    r.goal(
        "GUI-thread stall ≤ 50 ms (worst size with the default level of detail)",
        worst_stall,
        50,
        False,
        "ms",
    )
