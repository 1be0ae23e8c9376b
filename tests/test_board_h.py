"""backend/board.py is the one Python source of the robot's limits: it must say what the
firmware's board.h says. The header is parsed here, not copied."""

from __future__ import annotations

import re
from dataclasses import fields
from pathlib import Path

import pytest

from backend import board, control, geometry
from backend import protocol as p
from backend.links import avr

BOARD_H = Path(__file__).resolve().parents[1] / "firmware" / "mirrorscan" / "src" / "board.h"
# Names backend.board has that board.h does not define: other units of header values, or
# protocol facts the header does not need.
PYTHON_ONLY = {
    "WHEEL_TRACK_M",
    "SERVO_US_VALID",
    "DRIVE_TIMEOUT_S",
    "MIRROR_HALF_WIDTH_DEG",
    "MCUSR_POWER_ON",
}
_DEFINE = re.compile(r"^\s*#define\s+([A-Z][A-Z0-9_]*)\s+\(?\s*(-?\d+)\s*\)?(?:UL|U|L)?\b")


def header_values(text: str) -> dict[str, int]:
    """The integer #defines of a C header (``#define NAME 123``, ``(-2000)``, ``115200UL``)."""
    values = {}
    for line in text.splitlines():
        m = _DEFINE.match(line)
        if m:
            values[m.group(1)] = int(m.group(2))
    return values


@pytest.fixture(scope="module")
def header() -> dict[str, int]:
    return header_values(BOARD_H.read_text())


def python_constants() -> dict[str, object]:
    return {k: v for k, v in vars(board).items() if re.fullmatch(r"[A-Z][A-Z0-9_]*", k)}


def test_the_parser_reads_plain_negative_and_suffixed_defines():
    text = "#define A 1\n#define B (-2000)  /* c */\n#define C 115200UL\n#define D A0\n#ifndef E\n"
    assert header_values(text) == {"A": 1, "B": -2000, "C": 115200}


def test_every_board_constant_has_the_headers_value(header):
    ours = python_constants()
    shared = sorted(set(ours) & set(header))
    assert len(shared) >= 30, shared  # the header was found and read
    wrong = {k: (ours[k], header[k]) for k in shared if ours[k] != header[k]}
    assert not wrong, f"backend/board.py differs from board.h (python, header): {wrong}"


def test_every_board_constant_is_in_the_header_or_declared_python_only(header):
    unknown = set(python_constants()) - set(header) - PYTHON_ONLY
    assert not unknown, f"not in board.h: {sorted(unknown)} (add it there, or to PYTHON_ONLY)"


def test_the_python_only_values_follow_the_header(header):
    assert board.WHEEL_TRACK_M * 1000 == header["WHEEL_TRACK_MM"]
    assert board.SERVO_US_VALID == (header["SERVO_US_MIN"], header["SERVO_US_MAX"])
    assert board.DRIVE_TIMEOUT_S * 1000 == header["DRIVE_TIMEOUT_MS"]
    assert board.MIRROR_HALF_WIDTH_DEG * 100 == header["MIRROR_HALF_WIDTH_CDEG"]


def test_the_boot_config_is_the_headers_default(header):
    defaults = {
        name: header[
            "DEFAULT_"
            + name.removesuffix("_cdeg").upper()
            + ("_CDEG" if name.endswith("_cdeg") else "")
        ]
        for name in p.ScanConfig.FIELD_NAMES
    }
    assert {n: getattr(p.ScanConfig.DEFAULT, n) for n in defaults} == defaults


def test_the_users_read_the_one_source(header):
    # the modules that used to keep their own copies of these numbers
    assert geometry.DEFAULT_MIRROR_HALF_WIDTH_DEG * 100 == header["MIRROR_HALF_WIDTH_CDEG"]
    assert control.ROBOT_DRIVE_TIMEOUT_S * 1000 == header["DRIVE_TIMEOUT_MS"]
    assert (avr.PWM_MAX, avr.MAX_SPEED_MM_S, avr.LINK_BAUD, avr.F_CPU) == (
        header["MOTOR_PWM_MAX"],
        header["MAX_SPEED_MM_S"],
        header["LINK_BAUD"],
        header["F_CPU"],
    )
    limits = {f.name: f.default for f in fields(board.Board) if f.type in (int, "int")}
    assert limits["mirror_half_width_cdeg"] == header["MIRROR_HALF_WIDTH_CDEG"]
    assert (limits["alpha_limit_min_cdeg"], limits["alpha_limit_max_cdeg"]) == (
        header["ALPHA_LIMIT_MIN_CDEG"],
        header["ALPHA_LIMIT_MAX_CDEG"],
    )
    assert limits["settle_max_ms"] == header["SETTLE_MAX_MS"]
    assert (limits["max_speed_mm_s"], limits["max_turn_mrad_s"], limits["wheel_track_mm"]) == (
        header["MAX_SPEED_MM_S"],
        header["MAX_TURN_MRAD_S"],
        header["WHEEL_TRACK_MM"],
    )
