"""The "Link keys" dialog: a lock per robot, pairing and forgetting, "refuse unsecured robots".

The dialog knows no keys, ports or files: the window fills it with :meth:`set_rows` and
:meth:`set_ports` and does the work its signals ask for (pairing goes over the robot's USB
serial, never over the radio link; docs/security.md "Keys").
"""

from __future__ import annotations

from dataclasses import dataclass

from PySide6 import QtCore, QtGui, QtWidgets


@dataclass(frozen=True)
class KeyRow:
    name: str
    paired: bool  # the terminal holds a key for it
    link: str  # "not connected", "secured · 12 authenticated", "link not secured" …


def lock_text(paired: bool) -> str:
    return "🔒 paired" if paired else "⚠ no key"


class LinkKeysDialog(QtWidgets.QDialog):
    pair_requested = QtCore.Signal(str, str)  # robot name, USB port
    forget_requested = QtCore.Signal(str, str)  # robot name, USB port ("" = the terminal only)
    refuse_changed = QtCore.Signal(bool)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setWindowTitle("Link keys")
        self.table = QtWidgets.QTableWidget(0, 3)
        self.table.setHorizontalHeaderLabels(["Robot", "Key", "Link"])
        self.table.setSelectionBehavior(QtWidgets.QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.setSelectionMode(QtWidgets.QAbstractItemView.SelectionMode.SingleSelection)
        self.table.setEditTriggers(QtWidgets.QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table.horizontalHeader().setStretchLastSection(True)
        self.table.verticalHeader().hide()
        self.table.itemSelectionChanged.connect(self._row_selected)

        self.name = QtWidgets.QLineEdit()
        self.name.setPlaceholderText("the robot's name in the terminal (its link URI)")
        self.port = QtWidgets.QComboBox()
        self.port.setEditable(True)
        self.port.setToolTip(
            "The Uno's USB serial port; unplug the A1 from D0 first (as for flashing)"
        )
        self.pair_button = QtWidgets.QPushButton("Pair over USB")
        self.pair_button.setToolTip(
            "A new key (rotating any old one) to the robot over USB and to the key store"
        )
        self.forget_button = QtWidgets.QPushButton("Forget")
        self.forget_on_robot = QtWidgets.QCheckBox("on the robot too (over USB)")
        self.refuse = QtWidgets.QCheckBox("Refuse unsecured robots")
        self.refuse.setToolTip("Robots the terminal holds no key for are not connected")
        self.status = QtWidgets.QLabel("")
        self.status.setWordWrap(True)

        form = QtWidgets.QFormLayout()
        form.addRow("Robot", self.name)
        form.addRow("USB port", self.port)
        buttons = QtWidgets.QHBoxLayout()
        buttons.addWidget(self.pair_button)
        buttons.addWidget(self.forget_button)
        buttons.addWidget(self.forget_on_robot)
        buttons.addStretch(1)
        layout = QtWidgets.QVBoxLayout(self)
        layout.addWidget(self.table)
        layout.addLayout(form)
        layout.addLayout(buttons)
        layout.addWidget(self.refuse)
        layout.addWidget(self.status)

        self.pair_button.clicked.connect(self._pair_clicked)
        self.forget_button.clicked.connect(self._forget_clicked)
        self.refuse.toggled.connect(self.refuse_changed)
        self.resize(560, 360)

    def set_rows(self, rows: list[KeyRow]) -> None:
        self.table.setRowCount(len(rows))
        for i, row in enumerate(rows):
            cells = (row.name, lock_text(row.paired), row.link)
            for j, text in enumerate(cells):
                item = QtWidgets.QTableWidgetItem(text)
                if (j == 1 and not row.paired) or (j == 2 and "not secured" in text):
                    item.setForeground(QtGui.QColor("#c08000"))  # the warning colour
                self.table.setItem(i, j, item)

    def row_texts(self) -> list[tuple[str, str, str]]:
        return [(self._cell(i, 0), self._cell(i, 1), self._cell(i, 2))
                for i in range(self.table.rowCount())]

    def _cell(self, row: int, column: int) -> str:
        item = self.table.item(row, column)
        return item.text() if item is not None else ""

    def set_ports(self, ports: list[str]) -> None:
        current = self.port.currentText()
        self.port.clear()
        self.port.addItems(ports)
        if current:
            self.port.setEditText(current)

    def show_status(self, kind: str, text: str) -> None:
        self.status.setText(text)
        self.status.setStyleSheet("color: #ff4040;" if kind == "error" else "")

    def set_busy(self, busy: bool) -> None:
        for w in (self.pair_button, self.forget_button):
            w.setEnabled(not busy)

    def _row_selected(self) -> None:
        rows = self.table.selectionModel().selectedRows()
        if rows:
            self.name.setText(self._cell(rows[0].row(), 0))

    def _pair_clicked(self) -> None:
        name, port = self.name.text().strip(), self.port.currentText().strip()
        if not name or not port:
            self.show_status("error", "pairing needs the robot's name and its USB port")
            return
        self.pair_requested.emit(name, port)

    def _forget_clicked(self) -> None:
        name = self.name.text().strip()
        if not name:
            self.show_status("error", "choose the robot to forget")
            return
        port = self.port.currentText().strip() if self.forget_on_robot.isChecked() else ""
        if self.forget_on_robot.isChecked() and not port:
            self.show_status("error", "forgetting on the robot needs its USB port")
            return
        self.forget_requested.emit(name, port)
