"""Child process: a bare pyqtgraph GLViewWidget + GLScatterPlotItem — the 3D view's baseline.

    python -m bench.gl_baseline_worker --points 100000 [--size 700x500] [--seconds 4]

The cheapest way to draw N points with the same toolkit, at the size of the terminal's GL area (the
parent passes it) and with the same 30 Hz data updates: what the terminal's frame rate is compared
with.  Measures like bench/view3d_worker.py (frameSwapped per second; lateness of a 5 ms timer) and
prints one JSON line.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

TICK_MS = 5


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, required=True)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--size", default="1000x700", help="WIDTHxHEIGHT of the GL widget")
    args = ap.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split("x"))
    from PySide6 import QtCore, QtWidgets

    QtCore.QCoreApplication.setAttribute(QtCore.Qt.ApplicationAttribute.AA_ShareOpenGLContexts)
    app = QtWidgets.QApplication(sys.argv[:1])
    import pyqtgraph.opengl as gl

    view = gl.GLViewWidget()
    view.resize(width, height)
    view.show()
    rng = np.random.default_rng(0)
    pos = (rng.random((args.points, 3)) * 4).astype(np.float32)
    colour = rng.random((args.points, 4)).astype(np.float32)
    item = gl.GLScatterPlotItem(pos=pos, color=colour, size=3.0, pxMode=True)
    view.addItem(item)
    swaps, gaps, last = [0], [], [time.perf_counter()]
    view.frameSwapped.connect(lambda: swaps.__setitem__(0, swaps[0] + 1))

    def tick():
        now = time.perf_counter()
        gaps.append((now - last[0]) * 1000 - TICK_MS)
        last[0] = now

    timer = QtCore.QTimer()
    timer.setTimerType(QtCore.Qt.TimerType.PreciseTimer)
    timer.timeout.connect(tick)
    timer.start(TICK_MS)
    data = QtCore.QTimer()
    data.timeout.connect(lambda: item.setData(pos=pos, color=colour))
    data.start(33)
    out = {"points": args.points}

    def measure():
        swaps[0], gaps[:] = 0, []
        last[0] = time.perf_counter()
        start = time.perf_counter()

        def finish():
            elapsed = time.perf_counter() - start
            gaps.sort()
            out.update(fps=swaps[0] / elapsed, stall_max_ms=max(0.0, gaps[-1]),
                       stall_p99_ms=max(0.0, gaps[int(0.99 * (len(gaps) - 1))]))
            app.quit()
        QtCore.QTimer.singleShot(int(args.seconds * 1000), finish)

    QtCore.QTimer.singleShot(1000, measure)
    app.exec()
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
