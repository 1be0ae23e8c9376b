"""Child process of the start-up benchmark: the terminal as `mirrorscan` starts it, with marks.

    python -m bench.startup_worker [--bare]

Runs `app.main.main()` — exactly what the `mirrorscan` command runs, on its default link
(the virtual robot) — with two observers installed first, and prints a JSON line of
time.perf_counter() stamps (CLOCK_MONOTONIC, comparable with the parent's clock):

* ``shown`` — the main window's first paint;
* ``points`` — the first GL buffer swap after a frame with live points reached the 3D view.

It quits right after ``points`` (or after 20 s).  ``--bare`` shows an empty QWidget instead:
the floor (Python + Qt start-up) the terminal is compared with.
"""
from __future__ import annotations

import json
import sys
import time
from unittest import mock

MARKS: dict[str, float] = {}
TIMEOUT_S = 20.0


def emit_and_quit() -> None:
    from PySide6 import QtWidgets

    print(json.dumps(MARKS), flush=True)
    app = QtWidgets.QApplication.instance()
    assert isinstance(app, QtWidgets.QApplication)  # main() made it
    for w in app.topLevelWidgets():
        w.close()
    app.quit()


def bare() -> int:
    from PySide6 import QtCore, QtWidgets

    app = QtWidgets.QApplication(sys.argv[:1])

    class Window(QtWidgets.QWidget):
        def paintEvent(self, event):
            super().paintEvent(event)
            if "shown" not in MARKS:
                MARKS["shown"] = time.perf_counter()
                QtCore.QTimer.singleShot(0, emit_and_quit)

    w = Window()
    w.resize(1280, 800)
    w.show()
    app.exec()
    return 0


def terminal() -> int:
    from PySide6 import QtCore

    from app import main as app_main
    from app import window as app_window

    original_init = app_window.MainWindow.__init__
    original_show_frame = app_window.MainWindow.show_frame

    class FirstPaint(QtCore.QObject):
        def eventFilter(self, obj, event):
            if event.type() == QtCore.QEvent.Type.Paint and "shown" not in MARKS:
                MARKS["shown"] = time.perf_counter()
            return False

    def init(self, *args, **kwargs):
        original_init(self, *args, **kwargs)
        self._bench_filter = FirstPaint(self)
        self.installEventFilter(self._bench_filter)
        self.persist = False  # a benchmark must not rewrite the user's layout

        def swapped():
            if getattr(self, "_bench_points_pending", False) and "points" not in MARKS:
                MARKS["points"] = time.perf_counter()
                QtCore.QTimer.singleShot(0, emit_and_quit)
        self.view3d.gl.frameSwapped.connect(swapped)
        QtCore.QTimer.singleShot(int(TIMEOUT_S * 1000), emit_and_quit)

    def show_frame(self, frame):
        original_show_frame(self, frame)
        if len(frame.xyz):
            self._bench_points_pending = True

    # Patched on the class, so the bench starts the unmodified entry point (app.main).
    with (mock.patch.object(app_window.MainWindow, "__init__", init),
          mock.patch.object(app_window.MainWindow, "show_frame", show_frame)):
        return int(app_main.main([]) or 0)


if __name__ == "__main__":
    sys.exit(bare() if "--bare" in sys.argv[1:] else terminal())
