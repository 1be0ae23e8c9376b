"""The terminal with its backend in a child process (`mirrorscan --backend-process`): the
same window, points and takeover; and a backend that dies is reported and comes back."""

from __future__ import annotations

import os
import signal

from guisupport import connect_sim, non_background, snapshot
from plyfile import PlyData
from PySide6 import QtCore

from backend.control import Mode
from backend.process import RemoteSession


def test_points_takeover_and_estop_through_the_backend_process(qtbot, remote_window):
    w = remote_window
    session = connect_sim(qtbot, w, speed=4)
    assert isinstance(session, RemoteSession)  # nothing of the link lives in this process
    qtbot.waitUntil(lambda: w.view3d.point_count > 300, timeout=20000)
    assert non_background(w.view3d.grab_image()) > 500  # the points are on screen

    qtbot.mouseClick(w.drive.override_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: snapshot(w).mode is Mode.MANUAL, timeout=5000)
    qtbot.waitUntil(lambda: w.drive.mode_label.text() == "MANUAL", timeout=2000)
    qtbot.mouseClick(w.drive.estop_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: snapshot(w).mode is Mode.ESTOP, timeout=5000)
    assert snapshot(w).drive.speed_mm_s == 0


def test_a_killed_backend_is_shown_and_auto_reconnect_brings_the_robot_back(qtbot, remote_window):
    w = remote_window
    connect_sim(qtbot, w)
    backend = w.terminal.gateway
    os.kill(backend.pid, signal.SIGKILL)
    qtbot.waitUntil(
        lambda: any("backend process exited (code -9)" in line for line in w.log.lines()),
        timeout=10000,
    )
    # The terminal's link check sees the robot closed, and reconnects it in a new backend.
    qtbot.waitUntil(lambda: backend.generation == 2 and w.terminal.current() is not None
                    and w.terminal.current().session.generation == 2, timeout=20000)
    before = w.frames_drawn
    qtbot.waitUntil(lambda: w.frames_drawn > before + 5 and w.view3d.point_count > 0, timeout=20000)
    assert "connected" in w.link_status.text()


def test_export_points_from_the_backend_process(qtbot, remote_window, tmp_path):
    """File > Export points... in the default terminal: the points live in the child."""
    w = remote_window
    connect_sim(qtbot, w, speed=4)
    qtbot.waitUntil(lambda: w.view3d.point_count > 300, timeout=20000)
    path = tmp_path / "p.ply"
    assert w.recording.export_points(path)
    assert PlyData.read(str(path))["vertex"].count > 300
    assert any(f"points saved to {path}" in line for line in w.log.lines())
