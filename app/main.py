"""`mirrorscan` — the command line.

    mirrorscan                                   the terminal (GUI) on the built-in virtual robot
    mirrorscan --link serial:///dev/rfcomm0      the terminal on a real robot
    mirrorscan --rt-priority 20                  the backend's link threads at real-time priority
    mirrorscan --in-process                      links, perception, control in the window's process
    mirrorscan --headless --link sim://demo --duration 20 --speed max --report /tmp/out.json
    mirrorscan calibrate --link sim://wall-near --link sim://wall-far --out rig.json
                                                 the rig's calibration (app/calibrate.py)

All arguments are defined in `build_parser()` (one place: add new flags there). Everything
the user typed is checked before anything starts — values, output paths, the link URI, the
display — and a problem is one line on stderr with exit code 2. The GUI is imported only when
it is wanted, so the headless run works without Qt or a display.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from pathlib import Path

from app.options import (
    SPEED_SCHEMES,
    LinkChoice,
    TerminalOptions,
    headless_options,
    link_choice,
    terminal_options,
)
from backend.links import DEFAULT_URI, SCHEMES, scheme_of
from backend.realtime import check_priority

MAX_QUIT_AFTER_S = 2_000_000  # a Qt timer counts milliseconds in a C int (≈ 24 days)


def _seconds(text: str, maximum: float = math.inf) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not math.isfinite(value):  # "1e400" parses as inf: no run lasts that long
        raise argparse.ArgumentTypeError(f"not a finite number of seconds: {text!r}")
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be more than 0 seconds, got {text!r}")
    if value > maximum:
        raise argparse.ArgumentTypeError(f"at most {maximum:,.0f} seconds, got {text!r}")
    return value


def _quit_after(text: str) -> float:
    return _seconds(text, MAX_QUIT_AFTER_S)


def _speed(text: str) -> float | str:
    """'max' (unpaced) or a factor > 0. The links also take 0 for unpaced; on the command line
    0 reads as "stopped", so it is refused rather than silently running flat out."""
    if text.strip().lower() == "max":
        return "max"
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(
            "expected a factor > 0 (1 = real time, 20 = 20× faster) or 'max' (as fast as "
            f"possible), got {text!r}"
        )
    return value


def _goal_xy(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres, got {text!r}") from None
    if not all(map(lambda v: abs(v) < 1e6, (x, y))):
        raise argparse.ArgumentTypeError(f"goal out of range: {text!r}")
    return x, y


def _rt_priority(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    try:
        return check_priority(value)
    except ValueError as exc:  # outside SCHED_FIFO's range
        raise argparse.ArgumentTypeError(str(exc)) from None


def _robot_profile(text: str):
    from backend.profile import ProfileError, RobotProfile

    try:
        return RobotProfile.load(text)
    except ProfileError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _foxglove_address(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected [HOST:]PORT, got {text!r}") from None
    if not 0 <= number <= 65535:
        raise argparse.ArgumentTypeError(f"port out of range (0-65535): {text!r}")
    return host.strip("[]") or "127.0.0.1", number


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        """One line, exit 2 (argparse would print the whole usage block first)."""
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def _links_epilog() -> str:
    """The link types, from the link registry (backend.links.SCHEMES)."""
    width = max(len(t.example) for t in SCHEMES.values())
    lines = [f"  {t.example:<{width}}  {t.what}" for t in SCHEMES.values()]
    return "\n".join(
        [
            "link types (--link URI; options in the query, e.g. sim://demo?seed=2; docs/links.md):",
            *lines,
            "  a bare /dev/… or COMn is a serial port",
            f"  {'zenoh://HOST:PORT/FLEET':<{width}}  "
            "the robots of a fleet on Zenoh (docs/fleet.md)",
        ]
    )


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="mirrorscan",
        description="3D obstacle perception from a 2D LIDAR and a tilting mirror.",
        epilog=_links_epilog(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--link", metavar="URI", help=f"robot link (default {DEFAULT_URI})")
    parser.add_argument("--headless", action="store_true", help="run the pipeline without the GUI")
    parser.add_argument("--robot-profile", type=_robot_profile, metavar="FILE",
                        help="the robot's size, rig, limits and minimum clearance (TOML; "
                             "docs/perception-control.md); default: the scene's robot for sim://, "
                             "else the profile last applied in the window, else the demo robot's")
    parser.add_argument(
        "--duration",
        type=_seconds,
        metavar="S",
        help="headless: run this many link-clock seconds (simulated seconds for sim://); "
        "a replay:// runs to the end of its capture without it",
    )
    sim = parser.add_argument_group("virtual robot (sim://) and replay")
    sim.add_argument(
        "--scene", metavar="FILE", help="scene file for sim:// (default: the demo room)"
    )
    sim.add_argument(
        "--seed", type=int, metavar="N", help="random seed of the simulation (default 0)"
    )
    sim.add_argument("--speed", type=_speed, metavar="X",
                     help="simulated/replayed seconds per wall second: 1 = real time (default), "
                          "20 = 20× faster, or max = as fast as possible")
    out = parser.add_argument_group("headless output")
    out.add_argument("--report", metavar="FILE", help="write a JSON summary of the run")
    out.add_argument("--capture", metavar="FILE", help="record the raw link bytes (replay with replay://FILE)")
    out.add_argument(
        "--points",
        metavar="FILE",
        help="save the final 3D points (odometry frame): FILE.ply (binary PLY: x y z t sweep) "
        "or FILE.npy (xyz array)",
    )
    live = parser.add_argument_group("recording and live view (docs/recording.md)")
    live.add_argument(
        "--record",
        metavar="FILE.mcap",
        help="record to MCAP: points, scan, frames, obstacles, telemetry, events and the raw "
        "link bytes (replay with replay://FILE.mcap, open in Foxglove)",
    )
    live.add_argument(
        "--foxglove",
        type=_foxglove_address,
        metavar="[HOST:]PORT",
        help="serve the same channels live to Foxglove (WebSocket, read-only; host 127.0.0.1 "
        "unless given)",
    )
    gui = parser.add_argument_group("terminal (GUI)")
    gui.add_argument(
        "--screenshot",
        metavar="FILE",
        help="save a screenshot of the window (GL view included) and exit; the suffix picks "
        "the image type (.png, .jpg, .webp, .bmp …)",
    )
    gui.add_argument(
        "--quit-after",
        type=_quit_after,
        metavar="S",
        help="close the terminal after S wall-clock seconds "
        "(with --screenshot: when to take it; default 5)",
    )
    where = gui.add_mutually_exclusive_group()
    where.add_argument(
        "--backend-process",
        action="store_true",
        default=None,
        help="run links, perception and control in a process of their own (backend/process.py), "
        "so the window's drawing does not share their interpreter: the default on "
        "Linux and macOS",
    )
    where.add_argument(
        "--in-process",
        action="store_true",
        help="run links, perception and control in the window's process (the default on "
        "Windows): what the rig calibration dialog needs",
    )
    gui.add_argument(
        "--rt-priority",
        type=_rt_priority,
        metavar="N",
        help="run each link's I/O thread in the backend process at real-time priority N "
        "(SCHED_FIFO 1-99; needs root, CAP_SYS_NICE or ulimit -r N)",
    )
    auto = parser.add_argument_group("autonomous driving (backend.control)")
    auto.add_argument(
        "--autonomous",
        action="store_true",
        help="headless: drive in AUTO from the start (reactive avoidance); the report gains "
        "collisions, clearance, distance, mode transitions, obstacles, detection latency",
    )
    auto.add_argument("--goal", type=_goal_xy, metavar="X,Y",
                      help="with --autonomous: stop at this point, metres in the odometry frame "
                           "(x ahead of the start pose); default: keep heading along +x")
    return parser


def output_problem(path: str) -> str | None:
    """Why `path` cannot be written, or None. Checked before a run, so that a typo in an output
    path costs a second, not the whole run. Nothing is left behind (a probe file is removed)."""
    target = Path(path)
    if target.is_dir():
        return "is a directory"
    parent = target.parent
    if not parent.exists():
        return f"no such directory {str(parent)!r}"
    if not parent.is_dir():
        return f"{str(parent)!r} is not a directory"
    try:
        if target.exists():
            with open(target, "ab"):  # writable, and left as it is
                pass
        else:
            fd, probe = tempfile.mkstemp(dir=parent, prefix=".mirrorscan-probe-")
            os.close(fd)
            os.unlink(probe)
    except OSError as exc:
        where = str(target) if target.exists() else f"in {str(parent)!r}"
        return f"cannot write {where}: {exc.strerror or exc}"
    return None


def screenshot_problem(path: str) -> str | None:
    """Why a screenshot cannot be saved as `path` (its suffix names the image type), or None."""
    from PySide6.QtGui import QImageWriter  # only for a screenshot; no display needed

    suffix = Path(path).suffix.lower().lstrip(".")
    known = sorted(bytes(f.data()).decode() for f in QImageWriter.supportedImageFormats())
    if suffix not in known:
        what = (
            f"unknown image type {'.' + suffix!r}" if suffix else "no suffix to name the image type"
        )
        return f"{what} (Qt writes: {', '.join('.' + k for k in known)})"
    return output_problem(path)


def backend_in_own_process(args) -> bool:
    """Where the terminal runs its backend: in a process of its own by default where the OS can
    pass it the sockets (POSIX), so the window's drawing never holds the interpreter lock the
    link thread needs (docs/performance.md, "Latency"); in the window's process with
    --in-process, for the headless run, and on Windows."""
    if args.headless or args.in_process:
        return False
    return bool(args.backend_process) or os.name == "posix"


def parse_args(argv=None) -> argparse.Namespace:
    parser = build_parser()
    args = parser.parse_args(argv)
    scheme = scheme_of(args.link or DEFAULT_URI)
    if args.headless and args.duration is None and scheme != "replay":
        parser.error(
            "--headless needs --duration S "
            "(only a replay:// ends by itself, at the end of its capture)"
        )
    if args.speed is not None and scheme not in SPEED_SCHEMES:
        parser.error("--speed only applies to sim://, avr:// and replay:// links")
    if args.goal is not None and not args.autonomous:
        parser.error("--goal only applies with --autonomous")
    if args.headless and (args.backend_process or args.in_process):
        parser.error(
            f"{'--backend-process' if args.backend_process else '--in-process'} "
            "is for the terminal; "
            "the headless run is a backend process already"
        )
    args.backend_process = backend_in_own_process(args)
    if args.rt_priority is not None and not args.backend_process:
        why = "--in-process" if args.in_process else "--headless" if args.headless else "this OS"
        parser.error(
            "--rt-priority needs the backend in its own process, "
            f"and {why} keeps it in the terminal's"
        )
    if args.headless and scheme.startswith("zenoh"):
        parser.error(
            "--headless runs one robot's pipeline; "
            "a fleet's robots are served by mirrorscan-gateway"
        )
    if not args.headless:
        stray = [
            f"--{name}"
            for name in ("duration", "report", "capture", "points", "autonomous", "goal")
            if getattr(args, name)
        ]
        if stray:
            parser.error(
                f"{', '.join(stray)} only appl{'y' if len(stray) > 1 else 'ies'} with --headless"
            )
    if args.capture and args.record:
        parser.error(
            "--capture and --record: choose one (the MCAP recording holds the raw link bytes too)"
        )
    if args.record and not args.record.lower().endswith(".mcap"):
        parser.error(f"--record {args.record}: the file must end in .mcap")
    for name in ("report", "capture", "points", "record"):
        path = getattr(args, name)
        if path:
            problem = output_problem(
                path
                if name != "points" or path.lower().endswith((".npy", ".ply"))
                else path + ".npy"
            )
            if problem:
                parser.error(f"--{name} {path}: {problem}")
    if args.screenshot:
        problem = screenshot_problem(args.screenshot)
        if problem:
            parser.error(f"--screenshot {args.screenshot}: {problem}")
    return args


def link_problem(link: LinkChoice) -> str | None:
    """Why the terminal's --link (with --scene/--seed/--speed) cannot be opened, or None: the
    link is created and closed again (no port is opened, no host contacted), so a typo fails
    here in one line instead of in the window's event log."""
    from backend.links import LinkError, open_link

    problem = link.problem()
    if problem:
        return problem
    if scheme_of(link.uri).startswith("zenoh"):  # a fleet (backend/fleet, docs/fleet.md)
        from backend.fleet.client import parse_uri
        try:
            parse_uri(link.uri)
        except LinkError as exc:
            return str(exc)
        return None
    try:
        open_link(link.uri, **link.kwargs()).close()
    except LinkError as exc:
        return str(exc)
    return None


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["pair"]:  # mirrorscan pair …: keys over USB (docs/security.md)
        from app.pair import main as pair_main

        return pair_main(argv[1:])
    if argv[:1] == ["calibrate"]:  # the rig's calibration: its own arguments (app/calibrate.py)
        from app.calibrate import main as calibrate_main

        return calibrate_main(argv[1:])
    args = parse_args(argv)
    if args.headless:
        from backend.headless import run

        problem = link_choice(args).problem()
        if problem:
            print(f"mirrorscan: {problem}", file=sys.stderr)
            return 2
        return run(headless_options(args))
    try:
        return _terminal(terminal_options(args))
    except KeyboardInterrupt:  # Ctrl+C while starting, before the window takes the signals over
        print("mirrorscan: interrupted while starting", file=sys.stderr)
        return 130


def _terminal(options: TerminalOptions) -> int:
    from app.display import display_problem

    problem = link_problem(options.link)
    if problem:
        print(f"mirrorscan: {problem}", file=sys.stderr)
        return 2
    problem = display_problem()
    if problem:
        print(
            f"mirrorscan: the terminal cannot start: {problem}; "
            "use --headless, or run under xvfb-run",
            file=sys.stderr,
        )
        return 2
    try:
        from app.window import run_terminal
    except Exception as exc:  # Qt missing, or the GUI not installed
        print(f"mirrorscan: the terminal cannot start ({type(exc).__name__}: {exc}); "
              f"--headless runs without it", file=sys.stderr)
        return 1
    try:
        return int(run_terminal(options) or 0)
    except Exception as exc:
        message = " ".join(str(exc).split()) or type(exc).__name__
        print(f"mirrorscan: the terminal failed: {message}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
