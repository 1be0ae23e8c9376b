"""GUI test set-up: a real X server (Xvfb) and shared GL contexts.

Run with::

    xvfb-run -a -s "-screen 0 1280x1024x24" .venv/bin/python -m pytest tests/gui -q

GL views cannot render on QT_QPA_PLATFORM=offscreen, and Qt aborts the whole process when
it finds no display, so without DISPLAY these tests are reported as skipped with that reason.
Helpers the tests share live in guisupport.py.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from PySide6 import QtCore

NO_DISPLAY = sys.platform.startswith("linux") and not os.environ.get("DISPLAY")
_HERE = Path(__file__).parent


def pytest_collection_modifyitems(config, items):
    if not NO_DISPLAY:
        return
    skip = pytest.mark.skip(reason="GUI tests need an X server: run them under xvfb-run")
    for item in items:
        if _HERE in Path(str(item.fspath)).parents:
            item.add_marker(skip)


# Must happen before pytest-qt creates the QApplication: pyqtgraph caches GL shader programs
# per class, so without shared contexts a second GLViewWidget renders black.
QtCore.QCoreApplication.setAttribute(QtCore.Qt.AA_ShareOpenGLContexts)

from app.settings import Settings  # noqa: E402
from app.window import DEFAULT_SIZE, MainWindow  # noqa: E402


def open_window(qtbot, tmp_path, terminal=None):
    """The main window at the default size with its own settings file, shown."""
    w = MainWindow(terminal=terminal, settings=Settings(str(tmp_path / "terminal.ini")))
    qtbot.addWidget(w)
    w.resize(*DEFAULT_SIZE)
    w.show()
    qtbot.waitExposed(w)
    return w


@pytest.fixture
def window(qtbot, tmp_path):
    """The main window (backend in this process); closed afterwards."""
    w = open_window(qtbot, tmp_path)
    yield w
    w.close()


@pytest.fixture
def remote_window(qtbot, tmp_path):
    """The main window with its backend in a child process (`mirrorscan --backend-process`)."""
    from app.terminal import Terminal
    from backend.process import BackendProcess

    w = open_window(qtbot, tmp_path, Terminal(gateway=BackendProcess()))
    yield w
    w.close()
