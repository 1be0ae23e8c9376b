"""`mirrorscan` — the command line.

    mirrorscan                                   the terminal (GUI) on the built-in virtual robot
    mirrorscan --link serial:///dev/rfcomm0      the terminal on a real robot
    mirrorscan --backend-process --rt-priority 20   links, perception, control in their own process
    mirrorscan --headless --link sim://demo --duration 20 --speed max --report out.json

All arguments are defined in `build_parser()` (one place: add new flags there). The GUI is
imported only when it is wanted, so the headless run works without Qt or a display.
"""
from __future__ import annotations

import argparse
import sys

from backend.links import DEFAULT_URI
from backend.realtime import check_priority


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"duration must be > 0 seconds, got {text!r}")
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mirrorscan",
        description="3D obstacle perception from a 2D LIDAR and a tilting mirror.",
        epilog="Links: sim://demo, sim://PATH/scene.json, serial:///dev/ttyUSB0?baud=115200, "
               "serial://COM5, /dev/rfcomm0, tcp://HOST:PORT, rplidar:///dev/ttyUSB0, replay://capture.bin",
    )
    parser.add_argument("--link", metavar="URI", help=f"robot link (default {DEFAULT_URI})")
    parser.add_argument("--headless", action="store_true", help="run the pipeline without the GUI")
    parser.add_argument("--robot-profile", type=_robot_profile, metavar="FILE",
                        help="the robot's size, rig, limits and minimum clearance (TOML; "
                             "docs/perception-control.md); default: the scene's robot for sim://, "
                             "else the profile last applied in the window, else the demo robot's")
    parser.add_argument("--duration", type=_positive_seconds, metavar="S",
                        help="headless: run this many link-clock seconds (simulated seconds for sim://)")
    sim = parser.add_argument_group("virtual robot (sim://) and replay")
    sim.add_argument("--scene", metavar="FILE", help="scene file for sim:// (default: the demo room)")
    sim.add_argument("--seed", type=int, metavar="N", help="random seed of the simulation (default 0)")
    sim.add_argument("--speed", metavar="X",
                     help="simulated/replayed seconds per wall second: 1 = real time (default), "
                          "20, or max = as fast as possible")
    out = parser.add_argument_group("headless output")
    out.add_argument("--report", metavar="FILE", help="write a JSON summary of the run")
    out.add_argument("--capture", metavar="FILE", help="record the raw link bytes (replay with replay://FILE)")
    out.add_argument("--points", metavar="FILE", help="save the final 3D points (odometry frame) as .npy")
    gui = parser.add_argument_group("terminal (GUI)")
    gui.add_argument("--screenshot", metavar="PNG", help="save a screenshot of the window (GL view included) and exit")
    gui.add_argument("--quit-after", type=_positive_seconds, metavar="S",
                     help="close the terminal after S wall-clock seconds (with --screenshot: when to take it; default 5)")
    gui.add_argument("--backend-process", action="store_true",
                     help="run links, perception and control in a process of their own (backend/process.py), "
                          "so the window's drawing does not share their interpreter (POSIX)")
    gui.add_argument("--rt-priority", type=_rt_priority, metavar="N",
                     help="with --backend-process: run each link's I/O thread at real-time priority N "
                          "(SCHED_FIFO 1-99; needs root, CAP_SYS_NICE or ulimit -r N)")
    auto = parser.add_argument_group("autonomous driving (backend.control)")
    auto.add_argument("--autonomous", action="store_true",
                      help="headless: drive in AUTO from the start (reactive avoidance); the report gains "
                           "collisions, clearance, distance, mode transitions, obstacles, detection latency")
    auto.add_argument("--goal", type=_goal_xy, metavar="X,Y",
                      help="with --autonomous: stop at this point, metres in the odometry frame "
                           "(x ahead of the start pose); default: keep heading along +x")
    return parser


def parse_args(argv=None) -> argparse.Namespace:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.headless and args.duration is None:
        parser.error("--headless needs --duration S")
    if args.goal is not None and not args.autonomous:
        parser.error("--goal only applies with --autonomous")
    if args.rt_priority is not None and not args.backend_process:
        parser.error("--rt-priority only applies with --backend-process")
    if args.headless and args.backend_process:
        parser.error("--backend-process is for the terminal; the headless run is a backend process already")
    if not args.headless:
        stray = [f"--{name}" for name in ("duration", "report", "capture", "points", "autonomous", "goal")
                 if getattr(args, name)]
        if stray:
            parser.error(f"{', '.join(stray)} only apply with --headless")
    return args


def display_problem() -> str | None:
    """Why a window cannot open here, or None. Qt aborts the process (no exception) when it
    finds no display, so this is checked first to give a one-line message instead."""
    import os

    if sys.platform.startswith("linux") and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or os.environ.get("QT_QPA_PLATFORM")):
        return "no display (DISPLAY is not set); use --headless, or run under xvfb-run"
    return None


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.headless:
        from backend.headless import run

        return run(args)
    problem = display_problem()
    if problem:
        print(f"mirrorscan: the terminal cannot start: {problem}", file=sys.stderr)
        return 1
    try:
        from app.window import run_terminal
    except Exception as exc:  # Qt missing, or the GUI not installed
        print(f"mirrorscan: the terminal cannot start ({type(exc).__name__}: {exc}); "
              f"--headless runs without it", file=sys.stderr)
        return 1
    try:
        return int(run_terminal(args) or 0)
    except Exception as exc:  # e.g. no display
        message = " ".join(str(exc).split()) or type(exc).__name__
        print(f"mirrorscan: the terminal failed: {message}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
