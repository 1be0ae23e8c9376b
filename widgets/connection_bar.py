"""Connection bar: link URI (with discovered ports), connect / disconnect, link state, robots.

The bar knows nothing about links: the window fills :meth:`set_choices` with discovered
ports and recent URIs and connects the signals to the gateway.  Link state is shown as text
and colour — "connected", "link lost 3.2 s", "reconnecting …" — so a stale view is never
mistaken for a live one.
"""

from __future__ import annotations

from PySide6 import QtCore, QtWidgets

from widgets.status import ElidedLabel, fix_size, show_status

STATE_STYLES = {
    "connected": "color: #60d080; font-weight: bold;",
    "connecting": "color: #d8b040;",
    "reconnecting": "color: #ff8c30; font-weight: bold;",
    "lost": "color: #ff4040; font-weight: bold;",
    "closed": "color: #9098a8;",
    "error": "color: #ff4040;",
}


class ConnectionBar(QtWidgets.QWidget):
    connect_requested = QtCore.Signal(str)  # URI
    disconnect_requested = QtCore.Signal(str)  # robot name
    refresh_requested = QtCore.Signal()
    robot_selected = QtCore.Signal(str)  # robot name
    auto_reconnect_changed = QtCore.Signal(bool)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.uri = QtWidgets.QComboBox()
        self.uri.setEditable(True)
        self.uri.setMinimumWidth(260)
        self.uri.setInsertPolicy(QtWidgets.QComboBox.InsertPolicy.NoInsert)
        self.uri.setToolTip("Link URI: sim://demo, serial:///dev/rfcomm0, COM5, tcp://host:port …")
        line_edit = self.uri.lineEdit()
        assert line_edit is not None  # an editable combo box has one
        line_edit.returnPressed.connect(self._connect_clicked)
        # Suggestions in a list under the box, matched and filled in by the URI alone: inline
        # completion wrote the "— description" of a choice into what the user was typing.
        completer = self.uri.completer()
        assert completer is not None  # made with the line edit
        completer.setCompletionMode(QtWidgets.QCompleter.CompletionMode.PopupCompletion)
        completer.setCompletionRole(QtCore.Qt.ItemDataRole.UserRole)
        self.refresh_button = QtWidgets.QToolButton()
        self.refresh_button.setText("⟳")
        self.refresh_button.setToolTip("Look for serial ports and Bluetooth (rfcomm) devices again")
        self.refresh_button.clicked.connect(self.refresh_requested)
        self.connect_button = QtWidgets.QPushButton("Connect")
        self.connect_button.clicked.connect(self._connect_clicked)
        self.disconnect_button = QtWidgets.QPushButton("Disconnect")
        self.disconnect_button.clicked.connect(self._disconnect_clicked)
        self.disconnect_button.setEnabled(False)
        self.auto_reconnect = QtWidgets.QCheckBox("Auto-reconnect")
        self.auto_reconnect.setChecked(True)
        self.auto_reconnect.toggled.connect(self.auto_reconnect_changed)
        self.robot = QtWidgets.QComboBox()
        self.robot.setMinimumWidth(120)
        self.robot.setToolTip("Connected robots: the one selected is shown and driven")
        self.robot.currentTextChanged.connect(self._robot_changed)
        self.state = ElidedLabel("not connected")
        # a new text must not relayout the window
        fix_size(self.state, "reconnecting … (lost 888 s)")

        layout = QtWidgets.QHBoxLayout(self)
        layout.setContentsMargins(4, 2, 4, 2)
        layout.addWidget(QtWidgets.QLabel("Link"))
        layout.addWidget(self.uri, 1)
        layout.addWidget(self.refresh_button)
        layout.addWidget(self.connect_button)
        layout.addWidget(self.disconnect_button)
        layout.addWidget(self.auto_reconnect)
        layout.addSpacing(10)
        layout.addWidget(QtWidgets.QLabel("Robot"))
        layout.addWidget(self.robot)
        layout.addWidget(self.state)

    def set_choices(self, uris: list[tuple[str, str]]) -> None:
        """Fill the URI list with (uri, description) pairs; keeps what the user typed."""
        text = self.uri.currentText()
        self.uri.blockSignals(True)
        self.uri.clear()
        for uri, description in uris:
            self.uri.addItem(uri if not description else f"{uri}    — {description}", uri)
        self.uri.blockSignals(False)
        self.uri.setEditText(text or (uris[0][0] if uris else ""))

    def current_uri(self) -> str:
        text = self.uri.currentText().strip()
        index = self.uri.findText(text)
        if index >= 0 and self.uri.itemData(index):
            return str(self.uri.itemData(index))
        return text.split("    — ")[0].strip()

    def set_robots(self, names: list[str], current: str | None) -> None:
        self.robot.blockSignals(True)
        self.robot.clear()
        self.robot.addItems(names)
        if current in names:
            self.robot.setCurrentText(current)
        self.robot.blockSignals(False)
        self.disconnect_button.setEnabled(bool(names))

    def show_state(self, state: str, text: str) -> None:
        """``state`` picks the colour (connected, connecting, lost, reconnecting, closed, error)."""
        show_status(self.state, text, STATE_STYLES.get(state, ""))

    def _connect_clicked(self) -> None:
        uri = self.current_uri()
        if uri:
            self.connect_requested.emit(uri)

    def _disconnect_clicked(self) -> None:
        if self.robot.currentText():
            self.disconnect_requested.emit(self.robot.currentText())

    def _robot_changed(self, name: str) -> None:
        if name:
            self.robot_selected.emit(name)
