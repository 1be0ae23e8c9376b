"""Child process of the latency benchmark: a real serial:// session on a pty, timed per slice.

    python -m bench.latency_worker --slices 150 --trials 40 [--no-reactions] [--gui [--in-process]]

Opens a pty, connects a stamping session (bench/timed.py) to its slave side, and starts the
robot's side (bench/latency_robot.py: a process of its own, writing the virtual robot's
uplink into the master side and reading the DRIVEs back). When the robot says ``phase drive``
this process engages AUTO. Prints one JSON line: per-slice latencies in ms, from the robot's
stamp right before the `os.write` of a slice frame (see bench/latency_robot.py for why before)
to

* ``points``: the session has decoded the frame and stored the slice's 3D points;
* ``verdict``: the first perception update that includes the slice has published its
  verdict — the corridor part the arbiter reads (clearance, blocking columns) — with the
  session's own schedule (right after a batch with slices, at most every 50 ms, and a 100 ms
  tick as a floor);
* ``obstacles``: that update has finished (clusters, boxes, tracks);
* ``drive`` (the drive trials' obstacle slices): the robot read the last byte of the first
  DRIVE computed from a verdict that includes the slice — matched by frame seq with the
  session's log of DRIVEs sent; ``drive_sent`` is the session's own stamp of handing it to the
  link, ``drive_verdict`` the verdict of those slices.

With ``--gui`` the terminal's main window (app.window.MainWindow) shows the robot live on the
GUI thread while this runs, with the backend where the terminal puts it by default — in a
child process where the OS allows it (the stamps are fetched from there at the end) — or,
with ``--in-process``, in this process, where its drawing competes with the link thread for
the interpreter. ``--no-reactions`` turns the reacting DRIVE off (the command waits for the
20 Hz tick): the baseline.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
import tty
from pathlib import Path

_ROOT = str(Path(__file__).resolve().parent.parent)  # so the robot process imports this tree

SLICES_PER_TRIAL_MAX = 14  # a drive trial: the teleport rotation, ≤ 12 clear ones, the obstacle


def stamps(session) -> dict:
    """The TimedSession's stamps — here, or fetched from the backend process
    (time.perf_counter is the system-wide monotonic clock, so the stamps compare)."""
    names = ("stored_at", "verdicts", "updates", "drives_sent")
    if hasattr(session, "fetch"):
        return {name: session.fetch(name) for name in names}
    return {name: list(getattr(session, name)) for name in names}


def first_after(pairs, k: int, t0: float):
    """The first stamp of (slices included, t) pairs that includes slice k and is after t0."""
    return next((t for included, t in pairs if included >= k and t >= t0), None)


def latencies(robot: dict, got: dict) -> dict:
    """ms from each timed slice's write (the robot's stamp before `os.write`) to: its points
    stored; the first verdict including it; that update's end; and, for the drive trials'
    obstacle slices, the first DRIVE on the wire computed from a verdict including it."""
    stored_at, verdicts, updates = got["stored_at"], got["verdicts"], got["updates"]
    if len(stored_at) < robot["slices"]:
        raise RuntimeError(f"{robot['slices']} slices written, {len(stored_at)} stored")
    out: dict = {
        key: []
        for key in (
            "points_ms",
            "verdict_ms",
            "obstacles_ms",
            "write_us",
            "drive_verdict_ms",
            "drive_ms",
            "drive_sent_ms",
            "drive_slower",
        )
    }
    drive_slices = {}
    for k, before, after, phase in robot["timed"]:
        out["write_us"].append((after - before) * 1e6)
        if phase == "drive":
            drive_slices[k] = before
            done = first_after(verdicts, k, before)
            if done is not None:
                out["drive_verdict_ms"].append((done - before) * 1000)
            continue
        out["points_ms"].append((stored_at[k - 1] - before) * 1000)
        for pairs, key in ((verdicts, "verdict_ms"), (updates, "obstacles_ms")):
            done = first_after(pairs, k, stored_at[k - 1])
            if done is not None:
                out[key].append((done - before) * 1000)
    wire = robot["drives"]  # (t read, seq, speed, turn, mode)
    for k, speed_before in robot["trials"]:
        before = drive_slices[k]
        sent = next(
            ((seq, t) for seq, t, included in got["drives_sent"] if included >= k and t >= before),
            None,
        )
        if sent is None:
            continue
        seq, t_sent = sent
        read = next((d for d in wire if d[1] == seq and d[0] >= t_sent), None)
        if read is None:
            continue
        out["drive_ms"].append((read[0] - before) * 1000)
        out["drive_sent_ms"].append(
            (t_sent - before) * 1000
        )  # the session's stamp: DRIVE handed to the OS
        out["drive_slower"].append(
            bool(abs(read[2]) < abs(speed_before) or (read[2] == 0 == read[3]))
        )
    return out


def measure(slices: int, trials: int, gateway_connect) -> dict:
    master, slave = os.openpty()
    tty.setraw(slave)
    port = os.ttyname(slave)
    session = gateway_connect(f"serial://{port}")
    robot = None
    try:
        deadline = time.monotonic() + 5
        while session.link.state.value != "connected" and time.monotonic() < deadline:
            time.sleep(0.01)
        robot = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "bench.latency_robot",
                str(master),
                "--slices",
                str(slices),
                "--trials",
                str(trials),
            ],
            pass_fds=(master,),
            stdout=subprocess.PIPE,
            text=True,
            cwd=_ROOT,
        )
        assert robot.stdout is not None
        line = robot.stdout.readline()
        if line.strip() != "phase drive":
            raise RuntimeError(f"the robot process said {line.strip()!r} (exit {robot.wait()})")
        session.arbiter.engage_auto(session.link.clock())
        lines = [line for line in robot.stdout.read().splitlines() if line.startswith("{")]
        robot.wait(30)
        if not lines:
            raise RuntimeError(f"the robot process printed nothing (exit {robot.returncode})")
        result = json.loads(lines[-1])
        if "error" in result:
            raise RuntimeError(f"the robot process: {result['error']}")
        snap = session.snapshot(points=True)
        out = latencies(result, stamps(session))
        out.update(
            {
                "source": result["source"],
                "port": port,
                "trials": len(result["trials"]),
                "trials_moving": sum(1 for _, v in result["trials"] if v > 0),
                "mode_at_end": snap.mode.value,
                "store_points": len(snap.points) if snap.points is not None else 0,
                "frames_lost": snap.stats.frames_lost,
                "frames_corrupt": snap.stats.frames_corrupt,
            }
        )
        return out
    finally:
        if robot is not None and robot.poll() is None:
            robot.kill()
            robot.wait()
        session.stop()
        os.close(master)
        os.close(slave)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--slices", type=int, default=200)
    ap.add_argument(
        "--trials", type=int, default=30, help="drive trials (an obstacle each) after the slices"
    )
    ap.add_argument(
        "--no-reactions",
        action="store_true",
        help="DRIVE on the 20 Hz tick only (the session before reacting DRIVEs): a baseline",
    )
    ap.add_argument("--gui", action="store_true")
    ap.add_argument(
        "--in-process",
        action="store_true",
        help="with --gui: the backend in the window's process (mirrorscan --in-process); the "
        "default is the terminal's: its own process where the OS allows it",
    )
    ap.add_argument("--rt-priority", type=int, help="with --gui: as mirrorscan --rt-priority")
    args = ap.parse_args(argv)
    from bench.timed import TimedGateway

    if not args.gui:
        with TimedGateway(drive_reactions=not args.no_reactions) as gateway:
            result = measure(args.slices, args.trials, gateway.connect)
        print(json.dumps(result))
        return 0

    from PySide6 import QtCore

    from app.settings import Settings
    from app.terminal import Terminal
    from app.window import MainWindow, freeze_startup_heap, make_application

    app = make_application()
    settings_file = tempfile.NamedTemporaryFile(suffix=".ini", delete=False)
    settings_file.close()
    if not args.in_process and os.name == "posix":  # as app.main.backend_in_own_process
        from backend.process import BackendProcess

        gateway = BackendProcess(
            gateway_factory="bench.timed:TimedGateway",
            rt_priority=args.rt_priority,
            drive_reactions=not args.no_reactions,
        )
    else:
        gateway = TimedGateway(drive_reactions=not args.no_reactions)
    terminal = Terminal(gateway=gateway)
    window = MainWindow(terminal=terminal, settings=Settings(settings_file.name))
    window.persist = False
    window.show()
    freeze_startup_heap()  # as app.window.run_terminal does
    out: dict = {}

    def connect(uri):
        window.connect_robot(uri)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            sessions = terminal.gateway.sessions
            if sessions and sessions[0].link.running:
                return sessions[0]
            time.sleep(0.01)
        raise RuntimeError("the terminal did not connect the pty robot within 10 s")

    def work():
        try:
            frames_before = window.frames_drawn
            out.update(measure(args.slices, args.trials, connect))
            out["gui_frames_drawn"] = window.frames_drawn - frames_before
        except Exception as exc:  # reported to the parent, which says "failed: …"
            out["error"] = f"{type(exc).__name__}: {exc}"
        finally:
            finished.set()

    finished = threading.Event()
    threading.Thread(target=work, daemon=True).start()
    poll = QtCore.QTimer()
    poll.timeout.connect(lambda: finished.is_set() and app.quit())
    poll.start(50)
    app.exec()
    window.close()
    os.unlink(settings_file.name)
    print(json.dumps(out))
    return 0 if "error" not in out else 1


if __name__ == "__main__":
    sys.exit(main())
