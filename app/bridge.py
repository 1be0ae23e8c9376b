"""The one crossing from backend threads into the Qt GUI thread.

Backend callbacks (session events, finished display frames) run on link or worker threads.
They call :meth:`Bridge.post_event` / :meth:`Bridge.post_frame`, which only emit a signal;
the connections are queued, so the slots run later on the GUI thread, in order.  Nothing
else in the application touches widgets from another thread.
"""

from __future__ import annotations

from PySide6 import QtCore


class Bridge(QtCore.QObject):
    robot_event = QtCore.Signal(str, object)  # robot name, backend Event
    frame = QtCore.Signal(object)  # app.frames.Frame
    connected = QtCore.Signal(str, object)  # uri, session (or None) — from the connect worker
    connect_failed = QtCore.Signal(str, str)  # uri, one-line reason
    message = QtCore.Signal(str, str)  # kind, one line (e.g. a display frame that failed)

    def post_event(self, robot: str, event) -> None:
        self.robot_event.emit(robot, event)

    def post_frame(self, frame) -> None:
        self.frame.emit(frame)

    def receive(self, signal: QtCore.SignalInstance, slot) -> None:
        """Connect ``slot`` to one of the signals above, queued (runs on the GUI thread)."""
        signal.connect(slot, QtCore.Qt.ConnectionType.QueuedConnection)
