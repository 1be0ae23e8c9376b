"""A bare A1 in the window: the telemetry panel names its scan mode and the samples per second."""

from __future__ import annotations

from guisupport import connect_sim


def lidar_row(window) -> str:
    return window.telemetry.values["lidar"].text()


def test_telemetry_shows_the_a1_scan_mode_and_rate(qtbot, window, emulator):
    _, path = emulator()
    window.connect_robot(f"rplidar://{path}")
    qtbot.waitUntil(lambda: window.connection.state.text() == "connected", timeout=15000)
    qtbot.waitUntil(lambda: lidar_row(window).startswith("Sensitivity · "), timeout=15000)
    qtbot.waitUntil(
        lambda: int(lidar_row(window).split()[2].replace(",", "")) > 3000, timeout=15000
    )
    assert lidar_row(window).endswith(" samples/s")


def test_a_robot_has_no_lidar_scan_row_value(qtbot, window):
    connect_sim(qtbot, window)
    qtbot.waitUntil(lambda: "connected" in window.telemetry.values["link"].text(), timeout=15000)
    assert lidar_row(window) == "—"
