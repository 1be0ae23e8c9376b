"""Child process of the CPU benchmark: the terminal's window on a robot that streams, then falls
silent.

    python -m bench.idle_worker [--seconds 4] [--always-draw]

The robot is the virtual robot's uplink (demo scene), recorded first and then served at its
real pace on a local TCP socket that the terminal connects to as ``tcp://127.0.0.1:PORT`` —
so no simulation runs in the measured process, as with a real robot.  Two phases:

* **streaming** — the robot sends as it scans (≈ 8 slices and 7.5 planar rotations a second);
* **idle** — the robot stops sending but stays connected: nothing new arrives (the link turns
  LOST after 1.5 s; its clock and the "link lost 3.2 s" label go on).  Measured from 2 s
  after the last byte.

For each phase: ``terminal_cpu_pct`` — CPU time of the terminal in this process (GUI thread,
link and frame-pump threads, Mesa llvmpipe's rasteriser threads, which run in-process; the
robot's sending thread taken out) as a share of one core; ``display_cpu_pct`` the part of it
that draws (GUI thread, frame pump, llvmpipe), ``link_cpu_pct`` the link thread's (the
session: decoding, perception, timers); ``process_cpu_pct`` with the robot's thread;
``gui_thread_cpu_pct``; ``threads_cpu_pct`` per thread (name: share, those ≥ 0.5 %);
``scenes_per_s`` (frames whose drawables were uploaded) and ``frames_per_s`` (frames shown,
status included).

``--always-draw`` is the baseline: the scene gate's key (app.scene.scene_key) is replaced
by one that never repeats, so every frame is built and drawn as before the gate — the cost
of drawing at the pump's 30 Hz whether or not anything changed.  Prints one JSON line.
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import socket
import sys
import tempfile
import threading
import time

STEP_S = 0.01


def robot_chunks(seconds: float) -> list[bytes]:
    """The virtual robot's uplink in STEP_S steps (demo scene, its default config)."""
    from backend.sim import VirtualRobot, load_scene

    robot = VirtualRobot(load_scene("demo"), seed=0)
    return [robot.step(STEP_S) for _ in range(int(round(seconds / STEP_S)))]


class PacedRobot:
    """Serves ``chunks`` to one TCP client at real pace, then stays connected and silent."""

    def __init__(self, chunks: list[bytes]):
        self._chunks = chunks
        self._server = socket.create_server(("127.0.0.1", 0))
        self.port = self._server.getsockname()[1]
        self.silent_since: float | None = None  # time.monotonic() of the last byte sent
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="paced robot", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        self._server.settimeout(15)
        conn, _ = self._server.accept()
        with conn:
            start = time.monotonic()
            for k, chunk in enumerate(self._chunks):
                if self._stop.is_set():
                    return
                delay = start + k * STEP_S - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                if chunk:
                    conn.sendall(chunk)
            self.silent_since = time.monotonic()
            self._stop.wait()  # connected, silent (what the terminal sends is not read)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self._server.close()


def thread_ticks() -> dict[str, int]:
    """CPU clock ticks (user + system) of each of this process's threads, by "name/tid"."""
    ticks = {}
    python_names = {t.native_id: t.name for t in threading.enumerate()}
    python_names[threading.main_thread().native_id] = "GUI thread"
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                stat = f.read()
        except OSError:
            continue  # the thread ended
        name = python_names.get(int(tid)) or stat[stat.index("(") + 1:stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2:].split()
        ticks[f"{name}/{tid}"] = int(fields[11]) + int(fields[12])
    return ticks


def thread_shares(
    before: dict, after: dict, elapsed: float, floor: float = 0.5
) -> dict[str, float]:
    """Per thread name (threads of one name summed), % of one core, those ≥ ``floor``."""
    hz = os.sysconf("SC_CLK_TCK")
    shares: dict[str, float] = {}
    for key, ticks in after.items():
        name = key.rsplit("/", 1)[0].split(" ")[0]  # "link tcp://…" → "link"
        shares[name] = shares.get(name, 0.0) + 100 * (ticks - before.get(key, 0)) / hz / elapsed
    return {
        name: round(pct, 1)
        for name, pct in sorted(shares.items(), key=lambda kv: -kv[1])
        if pct >= floor
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument(
        "--always-draw", action="store_true", help="baseline: draw every frame, as before the gate"
    )
    args = ap.parse_args(argv)

    import app.scene
    from app.settings import Settings
    from app.window import DEFAULT_SIZE, MainWindow, freeze_startup_heap, make_application
    from bench.view3d_worker import spin

    if args.always_draw:
        counter = itertools.count()
        app.scene.scene_key = lambda snapshot, settings: ((next(counter),), ())

    warm_s = 3.0
    robot = PacedRobot(robot_chunks(warm_s + args.seconds + 0.5))
    qt_app = make_application()
    settings_file = tempfile.NamedTemporaryFile(suffix=".ini", delete=False)
    settings_file.close()
    window = MainWindow(settings=Settings(settings_file.name))
    window.persist = False
    window.resize(*DEFAULT_SIZE)
    window.show()
    freeze_startup_heap()  # as app.window.run_terminal does
    out: dict = {"always_draw": args.always_draw}

    def measure(seconds: float) -> dict:
        scenes, frames = window.scenes_drawn, window.frames_drawn
        threads = thread_ticks()
        start, thread_cpu, process_cpu = (
            time.perf_counter(),
            time.thread_time(),
            time.process_time(),
        )
        spin(seconds)
        elapsed = time.perf_counter() - start
        process_pct = 100 * (time.process_time() - process_cpu) / elapsed
        after = thread_ticks()
        robot_pct = sum(thread_shares({k: v for k, v in threads.items() if k.startswith("paced")},
                                      {k: v for k, v in after.items() if k.startswith("paced")},
                                      elapsed, floor=0.0).values())
        every = thread_shares(threads, after, elapsed, floor=0.0)
        display = sum(
            pct
            for name, pct in every.items()
            if name in ("GUI", "frame") or name.startswith("llvmpipe")
        )
        return {"terminal_cpu_pct": process_pct - robot_pct,
                "display_cpu_pct": display,
                "link_cpu_pct": every.get("link", 0.0),
                "process_cpu_pct": process_pct,
                "gui_thread_cpu_pct": 100 * (time.thread_time() - thread_cpu) / elapsed,
                "threads_cpu_pct": thread_shares(threads, after, elapsed),
                "scenes_per_s": (window.scenes_drawn - scenes) / elapsed,
                "frames_per_s": (window.frames_drawn - frames) / elapsed}

    try:
        window.connect_robot(f"tcp://127.0.0.1:{robot.port}")
        terminal = window.terminal
        if not spin(15, lambda: terminal.current() is not None and window.view3d.point_count > 0):
            raise RuntimeError("the terminal did not show the robot's points in 15 s")
        spin(warm_s - 1.0)  # first uploads, shader compiles
        out["streaming"] = measure(args.seconds)
        if not spin(args.seconds + 10, lambda: robot.silent_since is not None):
            raise RuntimeError("the robot did not finish sending")
        silent_since = robot.silent_since
        assert silent_since is not None  # spin waited for it
        spin(max(0.0, silent_since + 2.0 - time.monotonic()))
        out["idle"] = measure(args.seconds)
        current = terminal.current()
        assert current is not None  # connected above
        out["idle"]["link_state"] = current.session.link_state.value
        out["points_drawn"] = window.view3d.point_count
        out["gl_size"] = f"{window.view3d.gl.width()}x{window.view3d.gl.height()}"
    except Exception as exc:  # the parent reports it as "failed: …"
        out["error"] = f"{type(exc).__name__}: {exc}"
    finally:
        window.close()
        qt_app.processEvents()
        robot.close()
        os.unlink(settings_file.name)
    print(json.dumps(out), flush=True)
    return 0 if "error" not in out else 1


if __name__ == "__main__":
    sys.exit(main())
