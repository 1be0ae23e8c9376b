"""The event log speaks the user's words: what the robot clamped, why it booted, what an error
means — never a protocol field name like ``alpha_max_cdeg``; long lines wrap instead of
hiding behind a scroll bar."""

from __future__ import annotations

from dataclasses import asdict

from hypothesis import given, settings
from hypothesis import strategies as st

from backend.protocol import ErrorCode, ScanConfig
from backend.session import Event
from widgets.event_words import describe


def _clamp_event(config: ScanConfig, clamped: list[str], config_id: int = 3) -> Event:
    # As backend.session words it (its text names the fields) with the data it attaches.
    return Event(1.0, "config", f"config {config_id} applied; robot clamped {', '.join(clamped)}",
                 {"config_id": config_id, "clamped": clamped, "config": asdict(config)})


def test_the_log_says_what_the_robot_clamped_in_words(qtbot, window):
    event = _clamp_event(
        ScanConfig.DEFAULT.__class__(**{**asdict(ScanConfig.DEFAULT), "alpha_max_cdeg": 3000}),
        ["alpha_max_cdeg"],
    )
    window.terminal.robot_event.emit("sim://demo", event)
    line = window.log.lines()[-1]
    assert line.endswith("config 3 applied; robot clamped the window's top to 30°")
    assert "alpha_max_cdeg" not in window.log.toPlainText()


def test_the_log_says_why_the_robot_booted_and_what_an_error_means(qtbot, window):
    window.terminal.robot_event.emit("r", Event(0.0, "info", "robot booted (MCUSR 0x01)",
                                          {"code": ErrorCode.RESET, "detail": 0x01}))
    window.terminal.robot_event.emit(
        "r",
        Event(
            0.5,
            "error",
            "robot error LIDAR_TIMEOUT (detail 0)",
            {"code": ErrorCode.LIDAR_TIMEOUT, "detail": 0},
        ),
    )
    lines = window.log.lines()
    assert lines[-2].endswith("robot booted (power on)")
    assert lines[-1].endswith("the LIDAR sent nothing for a second: the robot restarts it")
    assert (
        "MCUSR" not in window.log.toPlainText() and "LIDAR_TIMEOUT" not in window.log.toPlainText()
    )


def test_a_long_line_wraps_in_the_log(qtbot, window):
    from PySide6 import QtCore

    window.log.add(None, "error", "cannot connect serial:///dev/" + "x" * 300 + ": no such port")
    qtbot.wait(50)
    assert window.log.horizontalScrollBar().maximum() == 0  # nothing hidden to the right
    assert window.log.horizontalScrollBarPolicy() != QtCore.Qt.ScrollBarAlwaysOn


@settings(max_examples=60, deadline=None)
@given(st.sets(st.sampled_from(ScanConfig.FIELD_NAMES), min_size=1),
       st.integers(0, 3000), st.integers(0, 1000), st.integers(0, 2))
def test_no_clamp_sentence_names_a_protocol_field(names, alpha, settle, order):
    config = ScanConfig(-2000, 2000, 0, alpha, 100, settle, order, 1)
    clamped = [n for n in ScanConfig.FIELD_NAMES if n in names]
    text = describe("config", "internal", asdict(_clamp_event(config, clamped))["data"])
    assert text.startswith("config 3 applied; robot clamped ")
    for name in ScanConfig.FIELD_NAMES:
        assert "_" not in name or name not in text  # "order" is a word too
    assert text.count(" to ") == len(clamped)  # each field with the value the robot took
