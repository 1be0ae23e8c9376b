"""The window's link keys (docs/security.md "Keys"): Robot ▸ Link keys… opens the dialog
(widgets/key_dialog.py) with a lock per robot; pairing and forgetting go over the robot's USB
serial (app/pair.py, backend/keystore.py) on a worker thread; "Refuse unsecured robots" is
kept in the settings, handed to every new session (which refuses a robot without a key) and
applied at once to the robots already connected."""

from __future__ import annotations

import threading
from collections.abc import Callable

from PySide6 import QtCore, QtGui

from backend.keystore import KeyStore, KeyStoreError, generate_key
from widgets.key_dialog import KeyRow, LinkKeysDialog


def pair_over_usb(port: str, key: bytes) -> int:
    """Give the robot on USB ``port`` the key (all zero: forget); its epoch (app/pair.py)."""
    from app.pair import _pair_over_usb

    return _pair_over_usb(port, key)


def link_text(stats) -> str:
    if not stats.link_secured:
        return "⚠ link not secured"
    refused = sum(stats.link_refused.values())
    return f"🔒 secured · {stats.link_accepted:,} authenticated · {refused:,} refused"


class LinkKeysControl(QtCore.QObject):
    message = QtCore.Signal(str, str)  # kind, text (for the event log)
    _done = QtCore.Signal(str, str, str)  # kind, robot name, text: a pairing thread finished

    def __init__(
        self, terminal, keys: KeyStore, settings, parent=None, pair=pair_over_usb, ports=None
    ):
        super().__init__(parent)
        self.terminal, self.keys, self.settings = terminal, keys, settings
        self.pair = pair  # (port, key) -> epoch; tests give a fake robot
        self._ports: Callable[[], list[str]] = ports or (lambda: [])
        self.dialog: LinkKeysDialog | None = None
        self.action = QtGui.QAction("Link &keys…", self)
        self.action.setToolTip("Pair robots (a key over USB), forget them, refuse unsecured robots")
        self.action.triggered.connect(self.open_dialog)
        terminal.keys = keys
        terminal.refuse_unsecured = settings.refuse_unsecured()
        self._done.connect(self._finished)

    def open_dialog(self) -> LinkKeysDialog:
        if self.dialog is None:
            self.dialog = LinkKeysDialog(self.parent())
            self.dialog.pair_requested.connect(self.pair_robot)
            self.dialog.forget_requested.connect(self.forget_robot)
            self.dialog.refuse.setChecked(self.terminal.refuse_unsecured)
            self.dialog.refuse_changed.connect(self.set_refuse_unsecured)
        self.dialog.set_ports(self._ports())
        self.refresh()
        self.dialog.show()
        self.dialog.raise_()
        return self.dialog

    def rows(self) -> list[KeyRow]:
        try:
            paired = set(self.keys.names())
        except KeyStoreError as exc:
            self.message.emit("error", str(exc))
            paired = set()
        connected = {name: robot.session for name, robot in self.terminal.robots.items()}
        rows = []
        for name in sorted(paired | set(connected)):
            session = connected.get(name)
            link = (
                link_text(session.snapshot(points=False).stats)
                if session is not None
                else "not connected"
            )
            rows.append(KeyRow(name, name in paired, link))
        return rows

    def refresh(self) -> None:
        if self.dialog is not None:
            self.dialog.set_rows(self.rows())

    # -- pairing and forgetting ---------------------------------------------------------------
    def pair_robot(self, name: str, port: str) -> None:
        self._over_usb(name, port, generate_key())

    def forget_robot(self, name: str, port: str = "") -> None:
        if port:  # the robot forgets first; the terminal only once it has
            self._over_usb(name, port, bytes(32))
            return
        self._forget_here(name)

    def _forget_here(self, name: str) -> None:
        try:
            found = self.keys.forget(name)
        except KeyStoreError as exc:
            self._finished("error", name, str(exc))
            return
        self._finished("info", name, f"{name} forgotten" if found else f"{name} was not paired")

    def _over_usb(self, name: str, port: str, key: bytes) -> None:
        if self.dialog is not None:
            self.dialog.set_busy(True)
            self.dialog.show_status(
                "info",
                f"{'pairing' if any(key) else 'forgetting'} {name} on {port} … "
                "(the robot resets; the A1 must be unplugged from D0)",
            )

        def work():
            try:
                epoch = self.pair(port, key)
                if not any(key):
                    self.keys.forget(name)
                    self._done.emit("info", name, f"{name} forgotten, on the robot too")
                    return
                self.keys.store(name, key)
                self.keys.note_epoch(name, epoch)
            except Exception as exc:  # noqa: BLE001  (one line in the window, never a dead thread)
                reason = (
                    str(exc)
                    if isinstance(exc, (KeyStoreError, TimeoutError, OSError))
                    else repr(exc)
                )
                self._done.emit("error", name, f"pairing {name} failed: {reason}")
                return
            self._done.emit(
                "info",
                name,
                f"{name} paired (robot epoch {epoch})",
            )

        threading.Thread(target=work, name=f"pair {name}", daemon=True).start()

    def _finished(self, kind: str, name: str, text: str) -> None:
        robot = self.terminal.robots.get(name)
        rekey = getattr(robot.session, "rekey", None) if robot is not None else None
        if kind == "info" and rekey is not None:  # connected: its link takes the new key now
            rekey()  # (a fleet gateway's session finds it by itself: RobotSession.rekey)
            text += "; its connected session takes the new key (no reconnect)"
        self.message.emit(kind, f"link keys: {text}")
        if self.dialog is not None:
            self.dialog.set_busy(False)
            self.dialog.show_status(kind, text)
        self.refresh()

    # -- refusing unsecured robots --------------------------------------------------------------
    def set_refuse_unsecured(self, on: bool) -> None:
        on = bool(on)
        self.terminal.refuse_unsecured = on
        self.settings.set_refuse_unsecured(on)
        if not on:
            return
        for name, robot in list(self.terminal.robots.items()):
            if not robot.session.snapshot(points=False).stats.link_secured:
                self.message.emit(
                    "error", f"refused {name}: link not secured (no key); disconnected"
                )
                self.terminal.disconnect_robot(name)
        self.refresh()
