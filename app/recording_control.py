"""The window's recording: File ▸ Record (Ctrl+R) to MCAP, the live Foxglove server, File ▸
Export points…. The backend does the work (backend.mcap_recorder, backend.points_export);
this holds the action, the status-bar label (elapsed time and file size) and the choices."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from PySide6 import QtCore, QtGui, QtWidgets

from backend.gateway import Gateway

UPDATE_MS = 500


def human_size(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return ""


class RecordingControl(QtCore.QObject):
    """Records every robot of `terminal` to one MCAP file, and/or serves them to Foxglove."""

    message = QtCore.Signal(str, str)   # kind, text (for the event log)

    def __init__(self, terminal, parent=None, directory: str | Path | None = None):
        super().__init__(parent)
        self.terminal = terminal
        self.directory = Path(directory) if directory else Path.home() / "mirrorscan-recordings"
        self.publisher: Any = None  # a backend Publisher, or a BackendProcess's RemotePublisher
        self.action = QtGui.QAction("&Record", self)
        self.action.setCheckable(True)
        self.action.setShortcut(QtGui.QKeySequence("Ctrl+R"))
        self.action.setShortcutContext(QtCore.Qt.ShortcutContext.ApplicationShortcut)
        self.action.setToolTip("Record every robot to an MCAP file (Ctrl+R); open it in Foxglove "
                               "or replay it with replay://FILE.mcap")
        self.action.triggered.connect(self._toggled)
        self.label = QtWidgets.QLabel("")
        self._timer = QtCore.QTimer(self)
        self._timer.setInterval(UPDATE_MS)
        self._timer.timeout.connect(self.update_label)
        # with --backend-process the publisher runs in the backend's process (RemotePublisher);
        # a fleet terminal (zenoh://) holds no link bytes to record: the robot's machine does
        self.local = isinstance(terminal.gateway, Gateway)
        self.unsupported = None if self.local or hasattr(terminal.gateway, "open_publisher") else (
            "recording is done where the robot's link is: on its machine, "
            "mirrorscan --headless --link URI --record FILE.mcap")
        if self.unsupported:
            self.action.setEnabled(False)
            self.action.setToolTip(f"Record: not here — {self.unsupported}")
        terminal.session_hooks.append(self._new_session)

    # -- the file ---------------------------------------------------------------------------
    @property
    def recording(self) -> bool:
        return self.publisher is not None and self.publisher.recording

    def default_path(self) -> Path:
        return self.directory / time.strftime("run-%Y%m%d-%H%M%S.mcap")

    def start(self, path: str | Path | None = None) -> bool:
        """Record from now on to `path` (default: a new file in `directory`); False if it failed."""
        if self.recording:
            return True
        if self.unsupported:
            self.message.emit("error", f"cannot record a fleet robot here: {self.unsupported}")
            self._sync()
            return False
        from backend.recording import CaptureError
        target = Path(path) if path else self.default_path()
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            self._publisher().start_recording(target)
        except (OSError, CaptureError, ImportError) as exc:   # LinkError: a gone backend process
            self.message.emit("error", f"cannot record: {exc}")
            self._sync()
            return False
        self.message.emit("info", f"recording to {target}")
        self._sync()
        return True

    def stop(self) -> None:
        if not self.recording:
            return
        path = self.publisher.path
        self.publisher.stop_recording()
        self.message.emit(
            "info", f"recording saved: {path} ({human_size(self.publisher.size_bytes())})"
        )
        if self.publisher.server is None:
            self.publisher.close()
            self.publisher = None
        self._sync()

    def serve(self, address: tuple[str, int]) -> bool:
        """Start the live Foxglove server (read-only) for every robot."""
        from backend.recording import CaptureError
        if self.unsupported:
            self.message.emit("error", "no Foxglove server for fleet robots here: run it where "
                              "the link is (mirrorscan --headless --link URI --foxglove PORT)")
            return False
        try:
            publisher = self._publisher(serve=address)
        except CaptureError as exc:
            self.message.emit("error", str(exc))
            return False
        self.message.emit("info", f"Foxglove: ws://{address[0]}:{publisher.port} (read-only)")
        return True

    def _publisher(self, serve=None):
        from backend.recording import CaptureError
        if self.publisher is None:
            if self.local:
                from backend.mcap_recorder import Publisher
                self.publisher = Publisher(serve=serve)
                for session in self.terminal.gateway.sessions:
                    self.publisher.attach(session)
            else:   # the backend process records its own sessions
                self.publisher = self.terminal.gateway.open_publisher(serve)
        elif serve is not None and self.publisher.server is None:
            raise CaptureError("start the Foxglove server before recording (--foxglove)")
        return self.publisher

    def _new_session(self, session) -> None:
        """A robot is connecting (its link not started yet): give it channels if we publish."""
        publisher = self.publisher
        if publisher is not None:
            publisher.attach(session)

    def _toggled(self, checked: bool) -> None:
        if checked:
            self.start()
        else:
            self.stop()

    def _sync(self) -> None:
        self.action.setChecked(self.recording)
        if self.recording:
            self._timer.start()
        else:
            self._timer.stop()
        self.update_label()

    def update_label(self) -> None:
        if not self.recording:
            self.label.setText("")
            self.label.setToolTip("")
            return
        elapsed = int(time.monotonic() - (self.publisher.recording_started or time.monotonic()))
        self.label.setText(
            f"● REC {elapsed // 60}:{elapsed % 60:02d} · {human_size(self.publisher.size_bytes())}"
        )
        self.label.setStyleSheet("color: #e53935; font-weight: bold")
        self.label.setToolTip(str(self.publisher.path))

    # -- points -----------------------------------------------------------------------------
    def export_points(self, path: str | Path) -> bool:
        """The selected robot's accumulated points to PLY (or .npy by suffix)."""
        from backend.points_export import save_points
        robot = self.terminal.current()
        if robot is None:
            self.message.emit("error", "no robot to export points from")
            return False
        try:
            # the snapshot: what every session offers, here, in the backend process or a fleet's
            points = robot.session.snapshot(points=True).points
            save_points(path, points)
        except OSError as exc:
            self.message.emit("error", f"cannot export points: {exc}")
            return False
        self.message.emit("info", f"{len(points)} points saved to {path}")
        return True

    def ask_export_points(self, parent) -> None:
        path, _ = QtWidgets.QFileDialog.getSaveFileName(
            parent,
            "Export points",
            str(self.directory / "points.ply"),
            "PLY point cloud (*.ply);;NumPy array (*.npy)",
        )
        if path:
            self.export_points(path)

    def close(self) -> None:
        self.stop()
        if self.publisher is not None:
            self.publisher.close()
            self.publisher = None
        self._timer.stop()
