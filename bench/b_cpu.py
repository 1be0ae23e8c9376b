"""CPU used by the terminal while a robot streams and while nothing changes (Xvfb, software GL).

The real window (bench/idle_worker.py) on a robot served on a local TCP socket at its real
pace — the virtual robot's uplink recorded first, so no simulation runs in the terminal's
process — then silent but connected.  CPU is the terminal process's (all its threads, the
software rasteriser's included, the robot's sending thread taken out) as a share of one core.

Baseline, same run: the same window drawing every frame the pump builds (``--always-draw``,
as before the scene gate in app/scene.py), which is what drew 30 frames a second on an
unchanged picture.  One child process per variant and repeat, repeats the outer loop.
"""
from __future__ import annotations

from .b_view3d import child
from .display import terminal_display
from .measure import Context

IDLE_GOAL_PCT = 5.0


def run(ctx: Context) -> None:
    display = terminal_display()
    r = ctx.result
    seconds = ctx.pick(3.0, 4.0)
    repeats = ctx.pick(1, 3)
    runs: dict[str, list[dict]] = {"gated": [], "always_draw": []}
    for k in range(repeats):
        for key in runs:
            ctx.log(f"{key}, repeat {k + 1}/{repeats}")
            args = ["--seconds", str(seconds)] + (["--always-draw"] if key == "always_draw" else [])
            runs[key].append(child("bench.idle_worker", args, timeout=120))
    rows = []
    for key, outs in runs.items():
        for phase in ("streaming", "idle"):
            cpu = r.metric(f"{phase}_cpu_pct{'' if key == 'gated' else '_always_draw'}",
                           [o[phase]["terminal_cpu_pct"] for o in outs], "%")
            scenes = r.metric(f"{phase}_scenes_per_s{'' if key == 'gated' else '_always_draw'}",
                              [o[phase]["scenes_per_s"] for o in outs], "/s")
            middle = sorted(outs, key=lambda o: o[phase]["terminal_cpu_pct"])[len(outs) // 2][phase]
            rows.append(
                {
                    "variant": "terminal" if key == "gated" else "baseline: draw every frame",
                    "phase": phase,
                    "CPU % of a core": cpu,
                    "scenes drawn /s": scenes,
                    "busiest threads (median run)": ", ".join(
                        f"{name} {pct:g}"
                        for name, pct in list(middle["threads_cpu_pct"].items())[:4]
                    ),
                }
            )
    r.table("terminal CPU", rows)
    for part in ("display", "link"):
        r.metric(f"idle_{part}_cpu_pct", [o["idle"][f"{part}_cpu_pct"] for o in runs["gated"]], "%")
        r.metric(
            f"streaming_{part}_cpu_pct",
            [o["streaming"][f"{part}_cpu_pct"] for o in runs["gated"]],
            "%",
        )
    idle, base = r.metrics["idle_cpu_pct"].median, r.metrics["idle_cpu_pct_always_draw"].median
    if idle > 0:
        r.exact("idle_cpu_baseline_over_terminal", base / idle, "×")
    r.note(
        f"display: {display}; GL area {runs['gated'][0].get('gl_size')} px in the 1280×800 window, "
        f"{runs['gated'][0].get('points_drawn')} points drawn (the demo room, 20 s decay); idle = "
        "connected, "
        f"nothing received for ≥ 2 s (link LOST)"
    )
    r.goal(f"idle (nothing new) ≤ {IDLE_GOAL_PCT:g} % of a core", idle, IDLE_GOAL_PCT, False, "%")
    r.goal(f"idle, drawing threads (GUI, frame pump, rasteriser) ≤ {IDLE_GOAL_PCT:g} % of a core",
           r.metrics["idle_display_cpu_pct"].median, IDLE_GOAL_PCT, False, "%")
    r.note(
        "display = GUI thread + frame pump + llvmpipe threads; link = the link thread (decoding, "
        "the session's timers, and perception: 1 Hz on a silent robot's ageing store)"
    )
