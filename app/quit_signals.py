"""Ctrl+C (SIGINT) and SIGTERM reach the Qt event loop as ordinary events.

Python runs a signal handler only between bytecodes of the main thread, and Qt's event loop
runs in C++: the default SIGINT handler then raises KeyboardInterrupt inside whichever
pyqtgraph or Qt callback happens to run next (a long traceback, and the window stays open),
and SIGTERM's default action ends the process before the layout is saved.

So the Python handlers here do nothing; Python's C-level handler also writes the signal
number to a socket (``signal.set_wakeup_fd``), a ``QSocketNotifier`` wakes the event loop on
it, and ``on_signal`` runs from the loop like any other event — between two events, never in
the middle of one.
"""

from __future__ import annotations

import signal
import socket
from collections.abc import Callable

from PySide6 import QtCore

QUIT_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _ignore(signum, frame) -> None:
    """Installed as the Python handler: the wakeup socket carries the signal instead."""


class QuitSignals(QtCore.QObject):
    """While alive (until :meth:`close`), each of `signals` calls ``on_signal(signal.Signals)``
    from the Qt event loop.  Must be created on the main thread (Python's rule for signals)."""

    def __init__(
        self, on_signal: Callable[[signal.Signals], None], signals=QUIT_SIGNALS, parent=None
    ):
        super().__init__(parent)
        self._on_signal = on_signal
        self._signals = {int(s) for s in signals}
        self._receive, self._wake = socket.socketpair()
        for s in (self._receive, self._wake):
            s.setblocking(False)
        self._old_fd = signal.set_wakeup_fd(self._wake.fileno(), warn_on_full_buffer=False)
        self._old_handlers = {s: signal.signal(s, _ignore) for s in signals}
        notifier = QtCore.QSocketNotifier(
            self._receive.fileno(), QtCore.QSocketNotifier.Type.Read, self
        )
        notifier.activated.connect(self._drain)
        self._notifier: QtCore.QSocketNotifier | None = notifier

    def _drain(self, *_) -> None:
        try:
            data = self._receive.recv(256)
        except (BlockingIOError, InterruptedError):
            return
        for number in data:
            if number in self._signals:
                self._on_signal(signal.Signals(number))

    def close(self) -> None:
        """Give the signals back (handlers and wakeup fd as they were before)."""
        if self._notifier is None:
            return
        self._notifier.setEnabled(False)
        self._notifier = None
        signal.set_wakeup_fd(self._old_fd)
        for s, handler in self._old_handlers.items():
            signal.signal(s, handler)
        self._receive.close()
        self._wake.close()
