"""The telemetry panel's "Link security" row: a lock for a paired robot, the warning for one
without a key (docs/security.md)."""
from __future__ import annotations

from widgets.telemetry_panel import TelemetryPanel, security_text


def test_security_row_shows_the_lock_or_the_warning(qtbot):
    panel = TelemetryPanel()
    qtbot.addWidget(panel)
    panel.show_values({"security": security_text(False, 0, {})})
    assert "link not secured" in panel.values["security"].text()
    panel.show_values({"security": security_text(True, 1234, {"bad_tag": 3, "replayed": 1})})
    text = panel.values["security"].text()
    assert (
        "🔒" in text
        and "1,234 authenticated" in text
        and "4 refused (bad_tag 3, replayed 1)" in text
    )
    assert "robot:" not in text
    panel.show_values(
        {"security": security_text(True, 9, {"bad_tag": 0}, {"unsecured": 2, "replayed": 0})}
    )
    text = panel.values["security"].text()
    assert "0 refused · robot: 2 refused (unsecured 2)" in text
    assert panel.titles["security"].text() == "Link security"
