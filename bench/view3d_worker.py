"""Child process of the 3D view benchmark: the terminal's window with N points in the store.

    python -m bench.view3d_worker --points 100000 [--budget 100000] [--seconds 4]

Runs the real terminal (app.window.MainWindow on app.terminal.Terminal) on a robot that keeps
streaming at its real pace — a `replay://` capture of the virtual robot (so the simulation
does not run in the terminal's process, as with a real robot; ``--sim`` runs `sim://demo`
in-process instead) — adds N scene-like points to the
session's store (bench.b_perception.scene_cloud, stamped now so the 20 s display decay keeps
them), waits until they are older than the perception window (``max_age_s``, 6 s: perception
looks only at the last seconds of data, which a robot fills with ≤ 2000 points/s, so the
N points stand for a long-running store the view draws but perception no longer reads;
``--fresh`` measures right after the injection instead, with perception chewing all N points
on the link thread at 10–20 Hz), warms up for a second, then measures for ``--seconds``:

* ``fps`` — frames the GL view actually swapped per second (``View3D.gl.frameSwapped``: of the
  QOpenGLWindow since 4995652; a QOpenGLWidget's signal also fired for every re-composition of
  the window by another panel's repaint, so before that the figure could exceed the 30 Hz pump);
* ``stall_max_ms`` / ``stall_p99_ms`` — how late a 5 ms precise timer on the GUI thread
  fires: the longest the event loop was blocked (input would have waited that long);
* ``paint_ms_p50`` / ``swap_ms_p50`` / ``frame_block_ms_max`` — where a frame's time goes on
  the GUI thread: pyqtgraph's ``paintGL`` (the items' GL calls; llvmpipe bins every point on
  the calling thread), then paintGL's end to ``frameSwapped`` (waiting for the rasteriser
  threads and the copy to the screen), and the longest paint + swap of one frame — the two run
  back to back in one event, so that sum is the stall a frame causes by itself;
* ``gui_thread_cpu_pct`` / ``process_cpu_pct`` — CPU used by the GUI thread and by the whole
  process (software GL rasterises on in-process threads) as a share of one core: a GUI
  thread that stalls while mostly idle is waiting (for the rasteriser or the GIL), not working.

``--budget`` sets the level-of-detail point budget (FrameSettings.point_budget; 0 = draw
everything: the no-LOD baseline).  Prints one JSON line.

The terminal draws a frame only when something new arrived (app.scene.SceneGate); this
benchmark measures what the view *can* draw, so every frame the pump builds is drawn (the
gate's key is replaced by one that never repeats, as bench/idle_worker.py --always-draw).
What it costs when nothing changes is bench/b_cpu.py's.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

TICK_MS = 5


def spin(seconds: float, until=None) -> bool:
    """Run the Qt event loop for `seconds`, or until `until()` is true (checked every 10 ms)."""
    from PySide6 import QtCore

    loop = QtCore.QEventLoop()
    QtCore.QTimer.singleShot(int(seconds * 1000), loop.quit)
    poll = QtCore.QTimer()
    if until is not None:
        def check() -> None:
            if until():
                loop.quit()

        poll.timeout.connect(check)
        poll.start(10)
    loop.exec()
    poll.stop()
    return until() if until is not None else True


def median(values: list[float]) -> float | None:
    return sorted(values)[len(values) // 2] if values else None


def time_paint(cls, spans: list) -> None:
    """Record (start, end) of every ``cls.paintGL`` call in ``spans`` (this process only; before
    the first instance is made: PySide looks a Python override up once per object)."""
    paint = cls.paintGL

    def timed(self) -> None:
        begin = time.perf_counter()
        paint(self)
        spans.append((begin, time.perf_counter()))

    cls.paintGL = timed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, required=True)
    ap.add_argument("--budget", type=int, default=None)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--sim", action="store_true", help="run the virtual robot in this process")
    ap.add_argument(
        "--fresh",
        action="store_true",
        help="measure while the N points are still in perception's window (the pre-02:00 set-up)",
    )
    args = ap.parse_args(argv)

    import itertools

    from pyqtgraph.opengl import GLViewWidget
    from PySide6 import QtCore

    import app.scene
    from app.settings import Settings
    from app.terminal import Terminal
    from app.window import DEFAULT_SIZE, MainWindow, freeze_startup_heap, make_application
    from backend.session import DEFAULT_CAPACITY, RobotSession
    from bench.b_perception import scene_cloud
    from bench.streams import write_capture
    from bench.timed import TimedGateway
    from widgets import view3d

    capacity = max(DEFAULT_CAPACITY, args.points + 200_000)
    counter = itertools.count()
    app.scene.scene_key = lambda snapshot, settings: ((next(counter),), ())  # draw every frame

    paints: list[tuple[float, float]] = []  # (paintGL start, end) of every frame
    time_paint(view3d.GLViewWindow if view3d.NATIVE_GL_WINDOW else GLViewWidget, paints)
    qt_app = make_application()  # noqa: F841  (held: the window needs a live QApplication)
    settings_file = tempfile.NamedTemporaryFile(suffix=".ini", delete=False)
    settings_file.close()
    capture_file = tempfile.NamedTemporaryFile(suffix=".mscap", delete=False)
    capture_file.close()
    uri = "sim://demo"
    if not args.sim:
        write_capture(capture_file.name, args.seconds + 20.0)
        uri = f"replay://{capture_file.name}?speed=1"
    terminal = Terminal(gateway=TimedGateway(capacity=capacity))  # a store big enough for N + live
    window = MainWindow(terminal=terminal, settings=Settings(settings_file.name))
    window.persist = False
    window.resize(*DEFAULT_SIZE)
    window.show()
    freeze_startup_heap()  # as app.window.run_terminal does
    out: dict = {"points": args.points}
    try:
        window.connect_robot(uri)
        if not spin(15, lambda: terminal.current() is not None):
            raise RuntimeError(f"the terminal did not connect {uri}")
        current = terminal.current()
        assert current is not None  # spin waited for it
        session = current.session
        assert isinstance(session, RobotSession)  # a TimedGateway's: in this process
        xyz, _, sweep, kind = scene_cloud(args.points)
        injected_t = session.link.clock()
        session.points.append(xyz, injected_t, sweep=0, kind=kind)
        if args.budget is not None:  # after the window restored its own options
            terminal.set_view_options(point_budget=args.budget if args.budget > 0 else 1 << 62)

        swaps = [0]
        blocks: list[tuple[float, float]] = []  # (paint ms, paint end to swapped ms)
        window.view3d.gl.frameSwapped.connect(lambda: swaps.__setitem__(0, swaps[0] + 1))

        def swapped() -> None:
            if paints:
                begin, end = paints[-1]
                blocks.append(((end - begin) * 1000, (time.perf_counter() - end) * 1000))

        window.view3d.gl.frameSwapped.connect(swapped)
        gaps: list[float] = []
        last = [time.perf_counter()]

        def tick():
            now = time.perf_counter()
            gaps.append((now - last[0]) * 1000 - TICK_MS)
            last[0] = now

        timer = QtCore.QTimer()
        timer.setTimerType(QtCore.Qt.TimerType.PreciseTimer)
        timer.timeout.connect(tick)
        timer.start(TICK_MS)
        if not args.fresh:  # let the N points age out of perception's window (not the view's):
            # on the link clock, which lags the wall clock while perception chews a big window
            aged = injected_t + session.perception.params.max_age_s + 0.5
            if not spin(60, lambda: session.link.clock() >= aged):
                raise RuntimeError(
                    "the injected points did not age out of perception's window in 60 s"
                )
        spin(1.0)  # warm-up: first uploads, shader compiles
        swaps[0], gaps[:], blocks[:] = 0, [], []
        last[0] = time.perf_counter()
        start, thread_cpu, process_cpu = (
            time.perf_counter(),
            time.thread_time(),
            time.process_time(),
        )
        spin(args.seconds)
        elapsed = time.perf_counter() - start
        thread_cpu, process_cpu = time.thread_time() - thread_cpu, time.process_time() - process_cpu
        timer.stop()
        gaps.sort()
        out.update({
            "fps": swaps[0] / elapsed,
            "stall_max_ms": max(0.0, gaps[-1]) if gaps else None,
            "stall_p99_ms": max(0.0, gaps[int(0.99 * (len(gaps) - 1))]) if gaps else None,
            "drawn_points": getattr(window.view3d, "point_count", None),
            "store_points": len(session.points),
            "frames_delivered": window.frames_drawn,
            # Busy share of one core: the GUI thread itself, and the whole process (link and
            # frame threads, and Mesa's llvmpipe rasteriser threads, which run in-process).
            "gui_thread_cpu_pct": 100 * thread_cpu / elapsed,
            "process_cpu_pct": 100 * process_cpu / elapsed,
            "paint_ms_p50": median([p for p, _ in blocks]),
            "swap_ms_p50": median([w for _, w in blocks]),
            "frame_block_ms_max": max((p + w for p, w in blocks), default=None),
            "gl_size": f"{window.view3d.gl.width()}x{window.view3d.gl.height()}",
        })
    except Exception as exc:  # the parent reports it as "failed: …"
        out["error"] = f"{type(exc).__name__}: {exc}"
    finally:
        window.close()
        terminal.close()
        os.unlink(settings_file.name)
        os.unlink(capture_file.name)
    print(json.dumps(out), flush=True)
    return 0 if "error" not in out else 1


if __name__ == "__main__":
    sys.exit(main())
