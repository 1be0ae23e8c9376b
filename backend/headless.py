"""The headless run: the whole pipeline on one link with no GUI, for tests, benchmarks and
servers. `mirrorscan --headless --link URI --duration S …` (arguments: app/main.py).

Exit codes: 0 done; 2 bad input (one line on stderr: URI, port, scene, capture header or rig,
an unwritable output); 3 a replay that ran to its end but had to skip damaged parts of the
capture (stderr and the report's `capture_skipped_bytes` say how much).

The duration is in *link-clock* seconds: simulated seconds for sim:// (so `--speed max` runs
20 simulated seconds in a few real ones, byte-for-byte the same as at `--speed 1`), recorded
seconds for replay://, wall seconds for serial:// and tcp://. The link ends its own thread
when its clock reaches the end (Link.stop_at), so nothing here races the simulation. Without
a duration (replay:// only; app/main.py enforces it) the replay runs to the end of its capture.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from backend.autonomy import engage_autonomy
from backend.gateway import Gateway
from backend.links import DEFAULT_URI, LinkError
from backend.points_export import save_points
from backend.profile import RobotProfile
from backend.recording import CaptureError
from backend.session import RobotSession

PROGRESS_PERIOD_S = 1.0  # wall seconds between progress lines
EXIT_DAMAGED = 3         # replayed to the end, but damaged parts of the capture were skipped


class UsageError(Exception):
    """Bad input from the user (URI, port, scene, file); one line, exit code 2."""


@dataclass(frozen=True)
class HeadlessOptions:
    """One headless run, as the command line chose it (app/options.py builds it)."""

    uri: str = DEFAULT_URI
    link_options: dict = field(default_factory=dict)  # open_link's options for that URI
    duration: float | None = None  # link-clock seconds; None: a replay to its end
    profile: RobotProfile | None = None
    capture: str | None = None  # raw link bytes to this file
    record: str | None = None  # FILE.mcap
    foxglove: tuple[str, int] | None = None  # serve live at (host, port)
    autonomous: bool = False
    goal: tuple[float, float] | None = None
    report: str | None = None  # JSON summary
    points: str | None = None  # final points, .ply or .npy


def open_publisher(record: str | None, serve: tuple[str, int] | None, sessions):
    """The --record FILE.mcap / --foxglove [HOST:]PORT output for these sessions, or None
    (CaptureError, one line, if the file or the port cannot be opened)."""
    if not record and serve is None:
        return None
    try:
        from backend.mcap_recorder import Publisher
    except ImportError as exc:
        raise UsageError(
            "--record/--foxglove need the foxglove extra "
            f"(pip install 'mirrorscan[foxglove]'): {exc}"
        ) from None
    publisher = Publisher(record=record, serve=serve)
    for session in sessions:
        publisher.attach(session, {"argv": sys.argv[1:]})
    return publisher


def report(session: RobotSession, wall_s: float, duration_s: float) -> dict:
    """The JSON summary of a run."""
    s = session.stats()
    config = session.config_state()
    return {
        "uri": session.link.uri,
        "duration_s": round(duration_s, 3),
        "wall_s": round(wall_s, 3),
        "frames": s.frames,
        "samples": s.samples,
        "points": s.points,
        "points_kept": len(session.points),
        "slices": s.slices,
        "sweeps": s.sweeps,
        "planar_scans": s.planar_scans,
        "planar_points": s.planar_points,
        "frames_lost": s.frames_lost,
        "frames_corrupt": s.frames_corrupt,
        "frames_unknown": s.frames_unknown,
        "discarded_bytes": s.discarded_bytes,
        "bytes_received": s.bytes_received,
        "bytes_per_sample_wire": round(s.bytes_per_sample_wire, 4),
        "latency_ms": {"p50": round(s.latency_ms_p50, 4), "p99": round(s.latency_ms_p99, 4)},
        "verdict_latency_ms": {
            "p50": round(s.verdict_ms_p50, 4),
            "p99": round(s.verdict_ms_p99, 4),
        },
        "sweep_time_s": round(s.sweep_time_s, 4),
        "slices_per_s": round(s.slices_per_s, 3),
        "samples_per_s": round(s.samples_per_s, 2),
        "robot_errors": s.robot_errors,
        "loss_bursts": s.loss_bursts,
        "capture_skipped_bytes": getattr(session.link, "skipped_bytes", 0),  # replay:// only
        "link_state": session.link_state.value,
        "link_events": [
            {"t": round(e.t, 3), "text": e.text} for e in session.events.recent("link")
        ],
        "config_applied": None
        if config.applied is None
        else {
            "config_id": config.applied_id,
            "clamped": list(config.clamped.names()),
            **{name: int(getattr(config.applied, name)) for name in config.applied.FIELD_NAMES},
        },
        "events": dict(session.events.counts),
    }


def _progress(session: RobotSession, end_t: float | None, start_t: float) -> str:
    s = session.stats()
    t = session.link.clock() - start_t
    total = "" if end_t is None else f"/{end_t - start_t:.1f}"
    return (f"mirrorscan: {t:6.1f}{total} s  frames {s.frames}  points {s.points}"
            f"  lost {s.frames_lost}  corrupt {s.frames_corrupt}  {session.link_state.value}")


def run(args: HeadlessOptions, out=None) -> int:
    """Run headless per the options; returns the process exit code.
    Progress and errors go to `out` (default: stderr)."""
    out = out or sys.stderr
    gateway = Gateway()
    try:
        session = gateway.connect(args.uri, start=False, profile=args.profile, **args.link_options)
        if args.capture:
            session.start_capture(args.capture, {"argv": sys.argv[1:]})
        publisher = open_publisher(args.record, args.foxglove, [session])
        link = session.link
        start_t = link.clock()
        link.stop_at = None if args.duration is None else start_t + args.duration
        monitor = engage_autonomy(session, goal=args.goal) if args.autonomous else None
        started_wall = time.perf_counter()
        session.start()
    except (LinkError, CaptureError, UsageError) as exc:
        gateway.close()
        print(f"mirrorscan: {exc}", file=out)
        return 2

    interactive = getattr(out, "isatty", lambda: False)()
    try:
        while not link.wait(PROGRESS_PERIOD_S):
            line = _progress(session, link.stop_at, start_t)
            print(
                ("\r" + line) if interactive else line,
                end="" if interactive else "\n",
                file=out,
                flush=True,
            )
    except KeyboardInterrupt:
        print("\nmirrorscan: interrupted", file=out)
    wall_s = time.perf_counter() - started_wall
    duration_s = link.clock() - start_t
    gateway.close()  # stops the link thread and closes the capture
    if publisher is not None:
        publisher.close()
    print(
        ("\r" if interactive else "")
        + _progress(session, link.stop_at, start_t)
        + f"  ({wall_s:.1f} s wall)",
        file=out,
    )

    try:
        if args.report:
            summary = report(session, wall_s, duration_s)
            if monitor is not None:
                summary["autonomy"] = monitor.report()
            Path(args.report).write_text(json.dumps(summary, indent=2) + "\n")
        if args.points:
            save_points(args.points, session.points.snapshot())
    except OSError as exc:
        print(f"mirrorscan: cannot write output: {exc.strerror or exc} ({exc.filename})", file=out)
        return 2
    damaged = getattr(link, "damage_summary", lambda: "")()
    if damaged:
        print(f"mirrorscan: {damaged}", file=out)
        return EXIT_DAMAGED
    return 0
