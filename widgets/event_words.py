"""The event log's sentences: backend events in the user's words, not the protocol's names.

The backend's event texts are for logs and tests (``robot clamped alpha_max_cdeg``); where an
event's data says what happened, the terminal words it the way the panels do
("robot clamped the window's top to 30°").  Anything else is shown as the backend wrote it.
"""

from __future__ import annotations

from backend.protocol import ErrorCode
from widgets.scan_panel import field_text, field_words

# ATmega328P MCUSR reset flags (datasheet §10.9.1): why the robot booted.
_RESET_CAUSES = ((0x08, "watchdog reset"), (0x04, "brown-out: the supply voltage dipped"),
                 (0x02, "reset button"), (0x01, "power on"))

_ERRORS = {
    ErrorCode.BAD_FRAME: "the robot received a damaged frame ({detail} so far)",
    ErrorCode.UNKNOWN_TYPE: "the robot does not know message type {detail}: "
                            "firmware older than the terminal?",
    ErrorCode.BAD_LENGTH: "the robot received a message of the wrong length (type {detail})",
    ErrorCode.LIDAR_TIMEOUT: "the LIDAR sent nothing for a second: the robot restarts it",
    ErrorCode.LIDAR_HEALTH: "the LIDAR reports a fault (its code {detail})",
    ErrorCode.CONFIG_REJECTED: "the robot refused the scan config (reason {detail})",
    ErrorCode.DRIVE_TIMEOUT: "the robot stopped its motors: no drive command for 500 ms",
}


def describe(kind: str, text: str, data: dict | None) -> str:
    """The log line's text for a backend event (kind, text, data)."""
    data = data or {}
    if kind == "config" and data.get("clamped"):
        config = data.get("config") or {}
        parts = [
            f"{field_words(n)} to {field_text(n, config[n])}" if n in config else field_words(n)
            for n in data["clamped"]
        ]
        return f"config {data.get('config_id')} applied; robot clamped " + ", ".join(parts)
    code = data.get("code")
    if code == ErrorCode.RESET:
        detail = int(data.get("detail") or 0)
        causes = [words for bit, words in _RESET_CAUSES if detail & bit]
        return "robot booted" + (f" ({', '.join(causes)})" if causes else "")
    if code in _ERRORS.keys():
        return _ERRORS[ErrorCode(code)].format(detail=data.get("detail"))
    return text
