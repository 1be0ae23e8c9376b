"""Child process of the latency benchmark: a real serial:// session on a pty, timed per slice.

    python -m bench.latency_worker --slices 200 [--gui]

Prints one JSON line: per-slice latencies in ms, measured from the moment `os.write` of a
slice frame's last byte to the pty's master side returns, to

* ``points``: the session has decoded the frame and stored the slice's 3D points (on the
  link's thread; bench/timed.py says how it is stamped);
* ``verdict``: the first perception update that includes the slice has published its
  verdict — the corridor part the arbiter reads (clearance, blocking columns) — with the
  session's own schedule;
* ``obstacles``: that update has finished (clusters, boxes, tracks: what ``verdict`` timed
  before 2026-12-13 05:00 UTC, when the verdict was published at the end), with the
  session's own schedule (today: right after a batch with slices, at most every 50 ms, and a
  100 ms tick as a floor).

With ``--gui`` the terminal's main window (app.window.MainWindow) shows the robot live on the
GUI thread while this runs — by default the terminal embeds the backend in one process, so
its drawing competes with the link thread for the interpreter; with ``--backend-process``
(and ``--rt-priority N``) the backend runs in a child process, as ``mirrorscan
--backend-process`` runs it, and the stamps are fetched from there at the end.  The feeder writes the virtual robot's
uplink frame by frame: other frames are written 3 ms ahead of each slice so that every timed
write carries exactly one slice frame; slices come at the A1's real cadence, one per
rotation (133 ms at 7.5 Hz, ± 5 ms), so the session's perception schedule meets the data
rate it meets on a robot.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import sys
import tempfile
import threading
import time
import tty

from bench.streams import capture, frame_spans

SLICE_TYPE = 0x10
PREFILL_S = 6.0   # robot stream fed untimed first, so the store holds two sweeps
STREAM_S = 30.0   # then this much more of it, repeated as needed


class Feeder:
    """Writes a robot stream into the pty master, one timed slice frame at a time."""

    def __init__(self, master: int, stream: bytes):
        self.master = master
        spans = frame_spans(stream)
        self.frames = [(stream[a:b], stream[a + 3] == SLICE_TYPE) for a, b in spans]
        self.pos = 0
        self.rng = random.Random(5)

    def write(self, data: bytes) -> float:
        view = memoryview(data)
        while view:
            n = os.write(self.master, view)
            view = view[n:]
        return time.perf_counter()

    def prefill(self, n_frames: int) -> None:
        end = min(n_frames, len(self.frames))
        while self.pos < end:
            self.write(self.frames[self.pos][0])
            self.pos += 1
            time.sleep(0.0005)

    def timed_slices(self, session, count: int) -> list[tuple[float, int]]:
        """(write time, slice number) for `count` slices.  In this process each slice is
        waited for until stored; in a backend process (a RemoteSession) asking would load
        the process being timed, so slices are numbered on from the count before the first,
        and `latencies` checks that none was lost."""
        remote = hasattr(session, "fetch")
        number = session.fetch("slice_count") if remote else None
        written = []
        while len(written) < count:
            if self.pos >= len(self.frames):
                self.pos = 0  # the stream repeats; seq jumps once (counted as lost, harmless)
            frame, is_slice = self.frames[self.pos]
            self.pos += 1
            if not is_slice:
                self.write(frame)
                continue
            time.sleep(0.003)
            if remote:
                number += 1
                written.append((self.write(frame), number))
            else:
                session.slice_stored.clear()
                expected = session.slice_count + 1
                t_written = self.write(frame)
                if session.slice_stored.wait(1.0):
                    written.append((t_written, expected))
            time.sleep(self.rng.uniform(0.125, 0.135))  # + the 3 ms above: one slice a rotation
        time.sleep(0.25)  # let the scheduled perception catch up with the last slices
        return written


def stamps(session) -> tuple[list[float], list[tuple[int, float]], list[tuple[int, float]]]:
    """The TimedSession's (stored_at, verdicts, updates) — here, or fetched from the backend
    process (time.perf_counter is the system-wide monotonic clock, so the stamps compare)."""
    if hasattr(session, "fetch"):
        return session.fetch("stored_at"), session.fetch("verdicts"), session.fetch("updates")
    return list(session.stored_at), list(session.verdicts), list(session.updates)


def latencies(session, written) -> tuple[list[float], list[float], list[float]]:
    """ms from each slice's write to: its points stored; the verdict of the first perception
    update that includes it; that update's end (obstacle boxes and tracks)."""
    points, verdict, obstacles = [], [], []
    stored_at, verdicts, updates = stamps(session)
    if written and len(stored_at) < written[-1][1]:
        raise RuntimeError(f"{written[-1][1]} slices written, {len(stored_at)} stored")
    for t_written, k in written:
        stored = stored_at[k - 1]
        points.append((stored - t_written) * 1000)
        for stamps_of, out in ((verdicts, verdict), (updates, obstacles)):
            done = next((t for included, t in stamps_of if included >= k and t >= stored), None)
            if done is not None:
                out.append((done - t_written) * 1000)
    return points, verdict, obstacles


def drain(master: int, stop: threading.Event) -> None:
    """Read (and drop) what the session sends to the robot, so its writes never block."""
    import select
    while not stop.is_set():
        ready, _, _ = select.select([master], [], [], 0.05)
        if ready:
            try:
                os.read(master, 4096)
            except OSError:
                return


def measure(slices: int, gateway_connect) -> dict:
    master, slave = os.openpty()
    tty.setraw(slave)
    port = os.ttyname(slave)
    stop = threading.Event()
    threading.Thread(target=drain, args=(master, stop), daemon=True).start()
    stream, source = capture(PREFILL_S + STREAM_S)
    feeder = Feeder(master, stream)
    session = gateway_connect(f"serial://{port}")
    try:
        deadline = time.monotonic() + 5
        while session.link.state.value != "connected" and time.monotonic() < deadline:
            time.sleep(0.01)
        feeder.prefill(int(len(feeder.frames) * PREFILL_S / (PREFILL_S + STREAM_S)))
        time.sleep(0.2)
        points, verdict, obstacles = latencies(session, feeder.timed_slices(session, slices))
        snap = session.snapshot(points=True)
        return {
            "source": source, "port": port, "points_ms": points, "verdict_ms": verdict, "obstacles_ms": obstacles,
            "store_points": len(snap.points) if snap.points is not None else 0,
            "frames_lost": snap.stats.frames_lost, "frames_corrupt": snap.stats.frames_corrupt,
        }
    finally:
        stop.set()
        session.stop()
        os.close(master)
        os.close(slave)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--slices", type=int, default=200)
    ap.add_argument("--gui", action="store_true")
    ap.add_argument("--backend-process", action="store_true",
                    help="with --gui: the terminal's backend in its own process (mirrorscan --backend-process)")
    ap.add_argument("--rt-priority", type=int, help="with --backend-process: as mirrorscan --rt-priority")
    args = ap.parse_args(argv)
    from bench.timed import TimedGateway

    if not args.gui:
        with TimedGateway() as gateway:
            result = measure(args.slices, gateway.connect)
        print(json.dumps(result))
        return 0

    from PySide6 import QtCore

    from app.settings import Settings
    from app.terminal import Terminal
    from app.window import MainWindow, freeze_startup_heap, make_application

    app = make_application()
    settings_file = tempfile.NamedTemporaryFile(suffix=".ini", delete=False)
    settings_file.close()
    if args.backend_process:
        from backend.process import BackendProcess
        gateway = BackendProcess(gateway_factory="bench.timed:TimedGateway", rt_priority=args.rt_priority)
    else:
        gateway = TimedGateway()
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
            out.update(measure(args.slices, connect))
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
