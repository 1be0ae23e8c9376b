"""What the terminal remembers between runs (QSettings): recent links, window and layout,
view options, drive speed limit, auto-reconnect, the robot profile applied last.

Values from the settings file are treated as untrusted: a corrupt or foreign file yields the
defaults, never an exception.
"""

from __future__ import annotations

import json

from PySide6 import QtCore

from backend.profile import RobotProfile

MAX_RECENT_LINKS = 8


class Settings:
    """Thin typed wrapper over QSettings; ``path`` gives an ini file (tests use a temp file)."""

    def __init__(self, path: str | None = None):
        if path:
            self._q = QtCore.QSettings(str(path), QtCore.QSettings.Format.IniFormat)
        else:
            self._q = QtCore.QSettings("mirrorscan", "terminal")

    # -- links -------------------------------------------------------------------------------
    def recent_links(self) -> list[str]:
        value = self._q.value("links/recent", [])
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, (list, tuple)):
            return []
        return [str(v) for v in value if isinstance(v, str) and v.strip()][:MAX_RECENT_LINKS]

    def remember_link(self, uri: str) -> None:
        links = [uri] + [u for u in self.recent_links() if u != uri]
        self._q.setValue("links/recent", links[:MAX_RECENT_LINKS])

    def auto_reconnect(self) -> bool:
        return self._bool("links/auto_reconnect", True)

    def set_auto_reconnect(self, on: bool) -> None:
        self._q.setValue("links/auto_reconnect", bool(on))

    def refuse_unsecured(self) -> bool:
        """Robots the terminal holds no link key for are refused (docs/security.md)."""
        return self._bool("links/refuse_unsecured", False)

    def set_refuse_unsecured(self, on: bool) -> None:
        self._q.setValue("links/refuse_unsecured", bool(on))

    # -- window ------------------------------------------------------------------------------
    def geometry(self) -> QtCore.QByteArray | None:
        return self._bytes("window/geometry")

    def window_state(self) -> QtCore.QByteArray | None:
        return self._bytes("window/state")

    def save_window(self, geometry: QtCore.QByteArray, state: QtCore.QByteArray) -> None:
        self._q.setValue("window/geometry", geometry)
        self._q.setValue("window/state", state)

    # -- view and drive ----------------------------------------------------------------------
    def view_options(self) -> dict:
        self._q.beginGroup("view")
        try:
            return {k: self._q.value(k) for k in self._q.childKeys()}
        finally:
            self._q.endGroup()

    def save_view_options(self, options: dict) -> None:
        for key, value in options.items():
            self._q.setValue(f"view/{key}", value)

    def speed_limit(self, default: int) -> int:
        value = self._q.value("drive/speed_limit", default)  # int, or str from an ini file
        if not isinstance(value, (int, float, str)):
            return default
        try:
            return int(value)
        except ValueError:
            return default

    def set_speed_limit(self, value: int) -> None:
        self._q.setValue("drive/speed_limit", int(value))

    def robot_profile(self):
        """The profile last applied in the window (for real robots), or None; a damaged entry
        is None, never an exception."""
        text = self._q.value("robot/profile", "")
        if not text:
            return None
        try:
            return RobotProfile.from_dict(json.loads(str(text)), "saved robot profile")
        except (ValueError, TypeError):
            return None

    def set_robot_profile(self, profile) -> None:
        self._q.setValue("robot/profile", json.dumps(profile.as_dict()))

    def sync(self) -> None:
        self._q.sync()

    # -- helpers -----------------------------------------------------------------------------
    def _bool(self, key: str, default: bool) -> bool:
        value = self._q.value(key, default)
        if isinstance(value, bool):
            return value
        return str(value).strip().lower() in ("1", "true", "yes")

    def _bytes(self, key: str) -> QtCore.QByteArray | None:
        value = self._q.value(key)
        return value if isinstance(value, QtCore.QByteArray) and not value.isEmpty() else None
