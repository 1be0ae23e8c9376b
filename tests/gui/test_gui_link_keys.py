"""Robot ▸ Link keys…: pairing and forgetting a robot by clicking the dialog (the key goes to
a robot on a fake USB port and into the key store), the lock per robot, and "Refuse
unsecured robots" — enforced by the session, with a clear message (docs/security.md)."""

from __future__ import annotations

import os
import stat

import pytest
from guisupport import connect_sim
from PySide6 import QtCore

from app.settings import Settings
from app.window import DEFAULT_SIZE, MainWindow
from backend import protocol as wire
from backend.keystore import KeyStore, pair_robot
from backend.security import Endpoint


class UsbRobot:
    """The firmware's pairing as its USB serial shows it: PAIR frames in; then HEARTBEATs
    sealed under the new key (plain ones after an all-zero key: forgotten)."""

    def __init__(self, epoch: int):
        self.epoch = epoch
        self.key: bytes | None = None
        self.pairs = 0
        self._decoder = wire.Decoder()
        self._encoder = wire.Encoder()

    def write(self, data: bytes) -> None:
        for m in self._decoder.feed(data):
            if isinstance(m, wire.Pair):
                self.key, self.pairs = m.key, self.pairs + 1

    def read(self, seconds: float) -> bytes:
        if self.key is None:
            return b""
        beat = wire.Heartbeat(1000, 0)
        if not any(self.key):
            return self._encoder.encode(beat)
        robot = Endpoint(self.key, "robot", epoch=self.epoch)
        return self._encoder.encode(robot.seal(beat, self._encoder.seq))


@pytest.fixture
def keyed_window(qtbot, tmp_path):
    robots = {"/dev/ttyACM7": UsbRobot(epoch=12)}
    store = KeyStore(tmp_path / "config" / "link-keys.json")
    w = MainWindow(settings=Settings(str(tmp_path / "terminal.ini")), keys=store)
    w.link_keys.pair = lambda port, key: pair_robot(
        robots[port].write, robots[port].read, key, timeout_s=3
    )
    qtbot.addWidget(w)
    w.resize(*DEFAULT_SIZE)
    w.show()
    qtbot.waitExposed(w)
    yield w, store, robots["/dev/ttyACM7"]
    w.close()


def _row(dialog, name):
    return next((r for r in dialog.row_texts() if r[0] == name), None)


def test_pair_secure_and_forget_a_robot_from_the_window(qtbot, keyed_window, tmp_path):
    window, store, usb = keyed_window
    assert (
        window.link_keys.action in window.menuBar().actions()[2].menu().actions()
    )  # Robot ▸ Link keys…
    window.link_keys.action.trigger()
    dialog = window.link_keys.dialog
    qtbot.waitExposed(dialog)
    qtbot.keyClicks(dialog.name, "robot-a")
    dialog.port.lineEdit().clear()  # the machine's own ports are offered
    qtbot.keyClicks(dialog.port.lineEdit(), "/dev/ttyACM7")
    qtbot.mouseClick(dialog.pair_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: store.key("robot-a") is not None, timeout=5000)
    qtbot.waitUntil(lambda: "paired" in dialog.status.text(), timeout=5000)
    key = store.key("robot-a")
    assert usb.key == key and len(key) == 32 and usb.pairs >= 1
    assert stat.S_IMODE(os.stat(store.path).st_mode) == 0o600
    assert "robot epoch 12" in dialog.status.text()
    assert _row(dialog, "robot-a") == ("robot-a", "🔒 paired", "not connected")

    # the robot (here the virtual one holding that key, booted again since) on its radio link
    session = connect_sim(qtbot, window, f"sim://demo?key={key.hex()}&epoch=13", name="robot-a")
    qtbot.waitUntil(lambda: session.snapshot(points=False).stats.link_accepted > 5, timeout=20000)
    qtbot.waitUntil(
        lambda: "🔒 secured" in window.telemetry.values["security"].text(), timeout=5000
    )
    assert "not secured" not in window.link_status.text()
    window.link_keys.action.trigger()
    assert _row(dialog, "robot-a")[2].startswith("🔒 secured")

    # forget it, on the robot too: a click on its row, the check box, Forget
    dialog.name.clear()
    cell = dialog.table.visualItemRect(dialog.table.item(0, 0)).center()
    qtbot.mouseClick(dialog.table.viewport(), QtCore.Qt.LeftButton, pos=cell)
    assert dialog.name.text() == "robot-a"
    qtbot.mouseClick(dialog.forget_on_robot, QtCore.Qt.LeftButton)
    qtbot.mouseClick(dialog.forget_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: store.key("robot-a") is None, timeout=5000)
    assert usb.key == bytes(32)
    qtbot.waitUntil(lambda: _row(dialog, "robot-a")[1] == "⚠ no key", timeout=5000)
    assert any("robot-a forgotten, on the robot too" in line for line in window.log.lines())


def test_pairing_that_gets_no_answer_says_so_and_stores_nothing(qtbot, keyed_window):
    window, store, usb = keyed_window
    window.link_keys.pair = lambda port, key: pair_robot(
        lambda b: None, lambda s: b"", key, timeout_s=0.3
    )
    dialog = window.link_keys.open_dialog()
    dialog.port.lineEdit().clear()
    qtbot.mouseClick(dialog.pair_button, QtCore.Qt.LeftButton)  # no name, no port
    assert "needs the robot's name and its USB port" in dialog.status.text()
    qtbot.keyClicks(dialog.name, "robot-b")
    qtbot.keyClicks(dialog.port.lineEdit(), "/dev/ttyACM9")
    qtbot.mouseClick(dialog.pair_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: "pairing robot-b failed" in dialog.status.text(), timeout=5000)
    assert "power-cycle or reset it" in dialog.status.text() and "\n" not in dialog.status.text()
    assert store.names() == [] and dialog.pair_button.isEnabled()


def test_refuse_unsecured_robots_is_enforced_with_a_clear_message(qtbot, keyed_window, tmp_path):
    window, store, _ = keyed_window
    connect_sim(qtbot, window)  # sim://demo, no key
    qtbot.waitUntil(
        lambda: "⚠ link not secured · connected" in window.link_status.text(), timeout=5000
    )
    qtbot.waitUntil(
        lambda: "link not secured" in window.telemetry.values["security"].text(), timeout=5000
    )
    dialog = window.link_keys.open_dialog()
    assert _row(dialog, "sim://demo") == ("sim://demo", "⚠ no key", "⚠ link not secured")
    qtbot.waitExposed(dialog)
    qtbot.mouseClick(
        dialog.refuse, QtCore.Qt.LeftButton, pos=QtCore.QPoint(8, dialog.refuse.height() // 2)
    )
    assert dialog.refuse.isChecked() and window.terminal.refuse_unsecured
    qtbot.waitUntil(lambda: not window.terminal.robots, timeout=5000)  # the unsecured robot goes
    assert any("refused sim://demo: link not secured" in line for line in window.log.lines())
    window.settings.sync()
    assert Settings(str(tmp_path / "terminal.ini")).refuse_unsecured()

    window.connect_robot("sim://demo")  # refused by the session, one line in the log
    qtbot.waitUntil(
        lambda: any(
            "cannot connect sim://demo: refused: sim://demo is not paired" in line
            for line in window.log.lines()
        ),
        timeout=10000,
    )
    assert not window.terminal.robots

    key = bytes(range(32))
    store.store("keyed", key)  # a paired robot still connects
    session = connect_sim(qtbot, window, f"sim://demo?key={key.hex()}", name="keyed")
    qtbot.waitUntil(lambda: session.snapshot(points=False).stats.link_accepted > 5, timeout=20000)
    assert list(window.terminal.robots) == ["keyed"]


def test_pairing_a_connected_robot_secures_its_link_without_a_reconnect(qtbot, keyed_window):
    """Pair from the dialog while the robot is connected (its Bluetooth link stays up while
    its USB pairs it): the same session becomes secured, the window says so, no reconnect."""
    window, store, _ = keyed_window
    session = connect_sim(qtbot, window, "sim://demo", name="robot-b")
    qtbot.waitUntil(lambda: "not secured" in window.link_status.text(), timeout=5000)
    firmware = session.link.robot.firmware

    def pair(port, key):  # the USB pairing: this very robot gets the key, epoch 21
        firmware.set_key(key, epoch=21)
        return 21

    window.link_keys.pair = pair
    window.link_keys.action.trigger()
    dialog = window.link_keys.dialog
    qtbot.keyClicks(dialog.name, "robot-b")
    dialog.port.lineEdit().clear()
    qtbot.keyClicks(dialog.port.lineEdit(), "/dev/ttyACM7")
    qtbot.mouseClick(dialog.pair_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: "paired" in dialog.status.text(), timeout=5000)
    assert "no reconnect" in dialog.status.text()
    qtbot.waitUntil(lambda: session.snapshot(points=False).stats.link_accepted > 5, timeout=20000)
    qtbot.waitUntil(
        lambda: "🔒 secured" in window.telemetry.values["security"].text(), timeout=5000
    )
    assert window.terminal.current().session is session  # never reconnected
    assert "not secured" not in window.link_status.text()
    assert firmware.security.stats.accepted > 0  # the robot opens the session's commands
