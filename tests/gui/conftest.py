"""GUI test set-up: a real X server (Xvfb) and shared GL contexts.

Run with::

    xvfb-run -a -s "-screen 0 1280x1024x24" .venv/bin/python -m pytest tests/gui -q

GL views cannot render on QT_QPA_PLATFORM=offscreen, and Qt aborts the whole process when
it finds no display, so without DISPLAY these tests are skipped with that reason instead.
Helpers the tests share live in guisupport.py.
"""

from __future__ import annotations

import os
import sys

import pytest

if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    collect_ignore_glob = ["test_*.py"]  # noqa: F841 — read by pytest
    pytest.skip("GUI tests need an X server: run them under xvfb-run", allow_module_level=True)

from PySide6 import QtCore  # noqa: E402

# Must happen before pytest-qt creates the QApplication: pyqtgraph caches GL shader programs
# per class, so without shared contexts a second GLViewWidget renders black.
QtCore.QCoreApplication.setAttribute(QtCore.Qt.AA_ShareOpenGLContexts)

from app.settings import Settings  # noqa: E402
from app.window import DEFAULT_SIZE, MainWindow  # noqa: E402


@pytest.fixture
def window(qtbot, tmp_path):
    """The main window at the default size with its own settings file; closed afterwards."""
    w = MainWindow(settings=Settings(str(tmp_path / "terminal.ini")))
    qtbot.addWidget(w)
    w.resize(*DEFAULT_SIZE)
    w.show()
    qtbot.waitExposed(w)
    yield w
    w.close()
