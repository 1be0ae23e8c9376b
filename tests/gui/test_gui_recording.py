"""File ▸ Record (Ctrl+R) to MCAP with elapsed time and size shown, File ▸ Export points to
PLY: driven through the real window, files read back with independent readers."""
from __future__ import annotations

from guisupport import connect_sim
from mcap.reader import make_reader
from plyfile import PlyData
from PySide6 import QtCore


def topics(path):
    with open(path, "rb") as f:
        return {channel.topic for _, channel, _ in make_reader(f).iter_messages()}


def test_ctrl_r_records_every_channel_and_shows_time_and_size(qtbot, window, tmp_path):
    control = window.recording
    control.directory = tmp_path
    session = connect_sim(qtbot, window)
    assert not control.action.isChecked() and control.label.text() == ""
    window.activateWindow()   # shortcuts go to the active window
    qtbot.waitUntil(window.isActiveWindow, timeout=5000)
    qtbot.keyClick(window.drive, QtCore.Qt.Key_R, QtCore.Qt.ControlModifier)
    assert control.recording and control.action.isChecked()
    path = control.publisher.path
    assert path.parent == tmp_path and path.suffix == ".mcap"
    qtbot.waitUntil(
        lambda: "REC 0:01" in control.label.text() and " kB" in control.label.text(), timeout=10000
    )
    qtbot.keyClick(window.drive, QtCore.Qt.Key_R, QtCore.Qt.ControlModifier)
    assert not control.recording and not control.action.isChecked() and control.label.text() == ""
    assert any(f"recording saved: {path}" in line for line in window.log.lines())
    prefix = "/" + control_prefix(session)
    assert {
        prefix + t for t in ("/points", "/scan", "/tf", "/mode", "/link/rx", "/link/tx")
    } <= topics(path)
    # the session writes no more to it, and records again into a new file
    assert session.wire.capture is None
    stored = session.points.appended
    control.start(tmp_path / "second.mcap")
    # the schemas alone pass 2 kB: wait for new points too, or the file may hold none
    qtbot.waitUntil(lambda: control.publisher.size_bytes() > 2000
                    and session.points.appended > stored, timeout=10000)
    window.close()   # closing the window finishes the file
    assert "/sim_demo/points" in topics(tmp_path / "second.mcap")


def control_prefix(session):
    from backend.mcap_recorder import topic_prefix
    return topic_prefix(session.name)


def test_export_points_writes_the_robots_points_as_ply(qtbot, window, tmp_path):
    session = connect_sim(qtbot, window)
    assert "Export points…" in [a.text() for a in window.menuBar().actions()[0].menu().actions()]
    path = tmp_path / "p.ply"
    assert window.recording.export_points(path)
    vertex = PlyData.read(str(path))["vertex"]
    assert vertex.count > 0 and vertex.count <= len(session.points)
    assert [p.name for p in vertex.properties] == ["x", "y", "z", "t", "sweep"]


def test_an_unwritable_recording_is_one_line_in_the_log(qtbot, window, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert not window.recording.start(blocker / "sub" / "run.mcap")
    assert not window.recording.action.isChecked()
    assert any("cannot record" in line for line in window.log.lines())


def test_ctrl_r_records_in_the_backend_process_and_late_robots_join(qtbot, remote_window, tmp_path):
    """With --backend-process the file is written by the child, next to the sessions."""
    import os

    w = remote_window
    control = w.recording
    control.directory = tmp_path
    connect_sim(qtbot, w)
    w.activateWindow()
    qtbot.waitUntil(w.isActiveWindow, timeout=5000)
    qtbot.keyClick(w.drive, QtCore.Qt.Key_R, QtCore.Qt.ControlModifier)
    assert control.recording and control.action.isChecked()
    path = control.publisher.path
    assert path.parent == tmp_path and path.suffix == ".mcap"
    assert w.terminal.gateway.pid != os.getpid()
    connect_sim(qtbot, w, uri="sim://demo?seed=3")          # a robot connected while recording
    qtbot.waitUntil(lambda: "REC 0:01" in control.label.text() and " kB" in control.label.text(),
                    timeout=10000)
    qtbot.keyClick(w.drive, QtCore.Qt.Key_R, QtCore.Qt.ControlModifier)
    assert not control.recording and control.label.text() == ""
    assert any(f"recording saved: {path}" in line for line in w.log.lines())
    names = [r.session.name for r in w.terminal.robots.values()]
    assert len(names) == 2
    for name in names:
        prefix = "/" + control_prefix_of(name)
        assert {prefix + t for t in ("/points", "/tf", "/link/rx", "/link/tx")} <= topics(path), (
            name
        )


def control_prefix_of(name):
    from backend.mcap_recorder import topic_prefix
    return topic_prefix(name)
