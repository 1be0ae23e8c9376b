"""The window on a fleet (`mirrorscan --link zenoh://…`): a gateway process on localhost, the
connection bar lists its robots, one opens like a local link (points on screen, takeover),
and the E-STOP button stops every robot of the fleet, also the one not open here."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import open_window
from guisupport import non_background
from PySide6 import QtCore

from backend.control import Mode

pytest.importorskip("zenoh")
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def fleet_window(qtbot, tmp_path):
    from app.terminal import Terminal
    from backend.fleet.client import FleetClient

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    path = tmp_path / "fleet.toml"
    path.write_text(
        f'fleet = "t"\ngateway = "gw"\nlisten = ["tcp/127.0.0.1:{port}"]\n'
        '[[robot]]\nname = "r1"\nlink = "sim://demo?seed=1"\n'
        '[[robot]]\nname = "r2"\nlink = "sim://demo?seed=2"\n'
    )
    gateway = subprocess.Popen(
        [sys.executable, "-m", "backend.fleet.gateway", str(path)],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    client = FleetClient(f"zenoh://127.0.0.1:{port}/t")
    w = open_window(qtbot, tmp_path, Terminal(gateway=client))
    yield w, client
    w.close()
    gateway.kill()
    gateway.wait(10)


def test_a_fleet_robot_in_the_window_and_estop_all(qtbot, fleet_window):
    w, client = fleet_window
    assert client.wait_for(lambda c: c.robots() == ["r1", "r2"], 60.0)
    bar = w.connection
    qtbot.mouseClick(bar.refresh_button, QtCore.Qt.LeftButton)  # the fleet's robots are listed
    listed = [bar.uri.itemData(i) for i in range(bar.uri.count())]
    uri = next(u for u in listed if u and u.endswith("/t/r1"))
    bar.uri.setCurrentIndex(listed.index(uri))
    qtbot.mouseClick(bar.connect_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: w.terminal.current() is not None, timeout=20000)
    qtbot.waitUntil(lambda: w.view3d.point_count > 300, timeout=30000)
    assert non_background(w.view3d.grab_image()) > 500
    session = w.terminal.current().session
    qtbot.mouseClick(w.drive.override_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: session.snapshot(points=False).mode is Mode.MANUAL, timeout=10000)
    qtbot.mouseClick(w.drive.estop_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: session.snapshot(points=False).mode is Mode.ESTOP, timeout=10000)
    other = client.connect(uri.replace("/t/r1", "/t/r2"))  # r2 was never open in the window
    qtbot.waitUntil(lambda: other.snapshot(points=False).mode is Mode.ESTOP, timeout=10000)


def test_record_in_a_fleet_window_says_where_to_record(qtbot, fleet_window, tmp_path):
    """No link bytes reach a fleet terminal: Record is disabled and says why, never crashes."""
    w, _ = fleet_window
    control = w.recording
    assert not control.action.isEnabled() and "--record" in control.action.toolTip()
    assert not control.start(tmp_path / "run.mcap") and not control.action.isChecked()
    assert not control.serve(("127.0.0.1", 0))
    lines = w.log.lines()
    assert any("cannot record a fleet robot here" in line for line in lines)
    assert any("no Foxglove server for fleet robots here" in line for line in lines)
    assert not (tmp_path / "run.mcap").exists()
