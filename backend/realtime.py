"""Real-time scheduling for the threads that carry bytes → points → verdict → commands.

On a small machine the terminal's software GL rasteriser keeps every core busy; a link
thread at normal priority then waits for a core in the middle of a perception update, which
is what makes the verdict's p99 several milliseconds (docs/performance.md, "Latency").
Linux lets a thread run under SCHED_FIFO, ahead of every normal thread, when the process has
CAP_SYS_NICE (root) or an rtprio limit (`ulimit -r`, /etc/security/limits.conf). This is
opt-in (`--rt-priority N`): a FIFO thread that spun would starve normal threads on its core,
so the kernel's RT throttling (95 % of each second by default) stays the safety net.
"""
from __future__ import annotations

import os

MIN_PRIORITY = 1
MAX_PRIORITY = 99


def check_priority(priority: int) -> int:
    """`priority` if it is a SCHED_FIFO priority (1…99), else ValueError with the range."""
    if not MIN_PRIORITY <= int(priority) <= MAX_PRIORITY:
        raise ValueError(
            f"real-time priority must be {MIN_PRIORITY}…{MAX_PRIORITY}, got {priority}"
        )
    return int(priority)


def make_realtime(native_thread_id: int, priority: int) -> str | None:
    """Put one thread (its `threading.Thread.native_id`) under SCHED_FIFO at `priority`.

    Returns None when done, else one line saying why not (the thread keeps running as it was).
    """
    priority = check_priority(priority)
    if not hasattr(os, "sched_setscheduler"):
        return "real-time priority is not available on this system (Linux only)"
    try:
        os.sched_setscheduler(native_thread_id, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        return (
            f"real-time priority {priority} refused: it needs root, CAP_SYS_NICE or an rtprio "
            f"limit ≥ {priority} (ulimit -r); running at normal priority"
        )
    except OSError as exc:
        return (
            f"real-time priority {priority} failed: {exc.strerror or exc}; "
            "running at normal priority"
        )
    return None


def realtime_refusal(priority: int) -> str | None:
    """Why this process may not run a thread at `priority` (None if it may), found by trying
    it on a short-lived thread of its own."""
    import threading

    outcome: list[str | None] = []
    probe = threading.Thread(
        target=lambda: outcome.append(make_realtime(threading.get_native_id(), priority)),
        name="real-time probe",
    )
    probe.start()
    probe.join()
    return outcome[0]
