"""The window's layout holds still while a robot connects: what arrives (its config, its
telemetry, a long robot name) does not widen a dock and shrink the 3D view."""

from __future__ import annotations

from bench.streams import write_capture


def test_gl_view_does_not_shrink_when_the_robot_and_its_config_arrive(qtbot, window, tmp_path):
    # A robot named by a long URI, as a replay or a /dev/serial/by-id/… port is.
    folder = tmp_path / ("a-long-folder-name-for-captures-" * 3)
    folder.mkdir()
    capture = folder / "session-2026-12-13-with-a-long-name.mscap"
    write_capture(str(capture), 10.0)
    qtbot.wait(200)
    gl_width = window.view3d.gl.width()
    dock_widths = {key: dock.width() for key, dock in window.docks.items()}
    assert gl_width > 600

    window.connect_robot(f"replay://{capture}?speed=1")
    qtbot.waitUntil(lambda: window.terminal.current() is not None, timeout=15000)
    qtbot.waitUntil(
        lambda: window.terminal.current().session.snapshot().config.applied is not None,
        timeout=15000,
    )
    qtbot.waitUntil(lambda: "connected" in window.telemetry.values["link"].text(), timeout=15000)
    qtbot.waitUntil(
        lambda: window.scan_panel.summary.text().startswith("robot applied"), timeout=15000
    )
    qtbot.wait(300)  # let the layout settle

    assert window.view3d.gl.width() >= gl_width
    assert {key: dock.width() for key, dock in window.docks.items()} == dock_widths
    link = window.telemetry.values["link"]
    assert link.text().startswith(f"replay://{capture}")  # the whole name is kept …
    assert link.toolTip() == link.text()  # … and shown in the tooltip where it is elided
