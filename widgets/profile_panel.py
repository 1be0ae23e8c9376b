"""The robot profile panel: the shown robot's size, clearance and limits, editable.

It shows the profile the robot's session really uses (from the scene for ``sim://``, from
``--robot-profile`` or the settings for a real robot); editing a field and pressing
**Apply** sends the new profile (:attr:`ProfilePanel.profile_applied`); **Load…** reads a
profile file.  A value the profile refuses is shown in red with the reason, and nothing is sent.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Any

from PySide6 import QtCore, QtWidgets

from backend.profile import ProfileError, RobotProfile
from widgets.status import show_status

# field, label, unit, decimals, minimum, maximum, step, tooltip
_FIELDS = (
    ("length_m", "Length", "m", 2, 0.05, 3.0, 0.01, "footprint along the heading"),
    ("width_m", "Width", "m", 2, 0.05, 3.0, 0.01, "footprint across"),
    (
        "height_m",
        "Height",
        "m",
        2,
        0.05,
        3.0,
        0.01,
        "top of the robot, rig included: what it fits under",
    ),
    (
        "min_clearance_m",
        "Min. clearance",
        "m",
        2,
        0.0,
        1.0,
        0.01,
        "AUTO keeps at least this between the footprint and anything seen",
    ),
    ("limits.max_speed_mm_s", "Max. speed", "mm/s", 0, 10, 500, 10, "every mode's speed limit"),
    ("limits.max_accel_mm_s2", "Max. accel.", "mm/s²", 0, 50, 5000, 50, "speeding up"),
    ("limits.max_decel_mm_s2", "Max. braking", "mm/s²", 0, 50, 10000, 50, "slowing down"),
    (
        "limits.max_turn_mrad_s",
        "Max. turn rate",
        "mrad/s",
        0,
        100,
        2000,
        50,
        "every mode's turn limit",
    ),
)


class ProfilePanel(QtWidgets.QWidget):
    profile_applied = QtCore.Signal(object)   # RobotProfile
    message = QtCore.Signal(str, str)         # kind, one line (for the event log)

    def __init__(self, parent=None):
        super().__init__(parent)
        self._profile = RobotProfile()
        form = QtWidgets.QFormLayout(self)
        self.name_label = QtWidgets.QLabel()
        self.name_label.setWordWrap(True)
        form.addRow("Profile", self.name_label)
        self.spins: dict[str, QtWidgets.QDoubleSpinBox] = {}
        for key, label, unit, decimals, lo, hi, step, tip in _FIELDS:
            spin = QtWidgets.QDoubleSpinBox()
            spin.setDecimals(decimals)
            spin.setRange(lo, hi)
            spin.setSingleStep(step)
            spin.setSuffix(f" {unit}")
            spin.setToolTip(tip)
            spin.setKeyboardTracking(False)
            form.addRow(label, spin)
            self.spins[key] = spin
        buttons = QtWidgets.QHBoxLayout()
        self.apply_button = QtWidgets.QPushButton("Apply")
        self.apply_button.setToolTip("use these values for the shown robot from now on")
        self.apply_button.clicked.connect(self._apply)
        self.load_button = QtWidgets.QPushButton("Load…")
        self.load_button.setToolTip("read a robot profile file (TOML)")
        self.load_button.clicked.connect(self._load_dialog)
        buttons.addWidget(self.apply_button)
        buttons.addWidget(self.load_button)
        form.addRow(buttons)
        self.status = QtWidgets.QLabel("")
        self.status.setWordWrap(True)
        form.addRow(self.status)
        self.show_profile(self._profile)

    def show_profile(self, profile: RobotProfile) -> None:
        """Show the profile the robot uses (fields the user is editing are overwritten)."""
        self._profile = profile
        self.name_label.setText(profile.name)
        for key, spin in self.spins.items():
            spin.blockSignals(True)
            spin.setValue(float(_get(profile, key)))
            spin.blockSignals(False)
        show_status(
            self.status,
            f"{profile.length_m:.2f} × {profile.width_m:.2f} × {profile.height_m:.2f} m, "
            f"keeps {profile.min_clearance_m:.2f} m",
        )

    def edited_profile(self) -> RobotProfile:
        """The profile as the fields say (ProfileError if it cannot be used)."""
        # Keyword fields by name: their types are the dataclass's to check (ValueError below).
        top: dict[str, Any] = {k: spin.value() for k, spin in self.spins.items() if "." not in k}
        limits = {
            k.split(".", 1)[1]: spin.value()
            for k, spin in self.spins.items()
            if k.startswith("limits.")
        }
        try:
            return replace(self._profile, limits=replace(self._profile.limits, **limits), **top)
        except ValueError as e:
            raise ProfileError(str(e)) from None

    def _apply(self) -> None:
        try:
            profile = self.edited_profile()
        except ProfileError as e:
            show_status(self.status, f"not applied: {e}", "color: #d01818;")
            return
        self.show_profile(profile)
        self.profile_applied.emit(profile)

    def load_file(self, path: str) -> bool:
        try:
            profile = RobotProfile.load(path)
        except ProfileError as e:
            show_status(self.status, str(e), "color: #d01818;")
            self.message.emit("error", str(e))
            return False
        self.show_profile(profile)
        self.profile_applied.emit(profile)
        return True

    def _load_dialog(self) -> None:
        path, _ = QtWidgets.QFileDialog.getOpenFileName(self, "Load robot profile", "",
                                                        "Robot profiles (*.toml);;All files (*)")
        if path:
            self.load_file(path)


def _get(profile: RobotProfile, key: str):
    obj = profile
    for part in key.split("."):
        obj = getattr(obj, part)
    return obj
