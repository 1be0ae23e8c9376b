"""The robot's board constants: the one Python source of its limits, boot defaults and timing.

Each name here that board.h also defines has the same name and value as in
`firmware/mirrorscan/src/board.h` (tests/test_board_h.py parses that header and checks it); the
few Python-only names say so. Everything that needs a robot limit reads it from here: the
protocol's boot config, the firmware model of the virtual robot (`backend.sim.firmware_model`),
the avr:// and rplidar:// links, the scan panel's ranges, the drive limits and the mirror's
default geometry. A :class:`Board` bundles the limits one robot applies, so a link that is not
the Uno robot — a bare A1 on USB (`rplidar://`) with a fixed mirror and no motors — can run the
same model with its own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

# MCU and link.
F_CPU = 16_000_000
LINK_BAUD = 115_200

# Mirror servo: pulse width at tilt 0, per degree of tilt, and the servo's valid pulses.
SERVO_US_AT_ALPHA0 = 1000
SERVO_US_PER_DEG = 10
SERVO_US_MIN = 544
SERVO_US_MAX = 2400

# Horizontal window: β is clamped into ±MIRROR_HALF_WIDTH_CDEG.
MIRROR_HALF_WIDTH_CDEG = 2500
# β = A1 angle − MIRROR_AZIMUTH_Q6: the A1's 0° faces the mirror on the reference rig.
MIRROR_AZIMUTH_Q6 = 0
# Mirror tilt limits (servo travel that keeps the fan clear of the rig), centidegrees.
ALPHA_LIMIT_MIN_CDEG = 0
ALPHA_LIMIT_MAX_CDEG = 3000
ALPHA_STEP_MIN_CDEG = 100  # the servo's precision: 1°
SETTLE_MAX_MS = 1000

# Boot defaults of the config block (protocol.ScanConfig.DEFAULT is made of these).
DEFAULT_BETA_MIN_CDEG = -2000
DEFAULT_BETA_MAX_CDEG = 2000
DEFAULT_ALPHA_MIN_CDEG = 0
DEFAULT_ALPHA_MAX_CDEG = 2000
DEFAULT_ALPHA_STEP_CDEG = 100
DEFAULT_SETTLE_MS = 20
DEFAULT_ORDER = 2  # interlaced
DEFAULT_PLANAR_EVERY = 1

# Timing, milliseconds.
DRIVE_TIMEOUT_MS = 500  # a DRIVE is in force this long
GATEWAY_LOST_MS = 1000
HEARTBEAT_PERIOD_MS = 200
TELEMETRY_PERIOD_MS = 500
ODOMETRY_PERIOD_MS = 100
# Without LIDAR samples for this long the firmware reports LIDAR_TIMEOUT and restarts it.
LIDAR_STALL_MS = 1000

# Differential drive. A wheel at PWM 255 runs at MAX_SPEED_MM_S (firmware motors.h): a wheel's
# speed v = speed ± turn·track/2 maps to pwm = round(v · 255 / MAX_SPEED_MM_S), clamped to ±255.
MAX_SPEED_MM_S = 500
MAX_TURN_MRAD_S = 2000
WHEEL_TRACK_MM = 250
MOTOR_PWM_MAX = 255

# Battery: V_bat = V_adc · BATTERY_DIVIDER (20k over 10k).
BATTERY_DIVIDER = 3

# Python-only: the same facts in other units, and protocol facts board.h does not define.
WHEEL_TRACK_M = WHEEL_TRACK_MM / 1000
SERVO_US_VALID = (SERVO_US_MIN, SERVO_US_MAX)
DRIVE_TIMEOUT_S = DRIVE_TIMEOUT_MS / 1000
MIRROR_HALF_WIDTH_DEG = MIRROR_HALF_WIDTH_CDEG / 100
MCUSR_POWER_ON = 0x01  # ERROR RESET detail: MCUSR after a power-on reset (PORF)


@dataclass(frozen=True)
class Board:
    """The limits one robot applies (defaults: the Uno robot of docs/protocol.md)."""

    mirror_half_width_cdeg: int = MIRROR_HALF_WIDTH_CDEG
    mirror_azimuth_q6: int = MIRROR_AZIMUTH_Q6
    alpha_limit_min_cdeg: int = ALPHA_LIMIT_MIN_CDEG
    alpha_limit_max_cdeg: int = ALPHA_LIMIT_MAX_CDEG
    settle_max_ms: int = SETTLE_MAX_MS
    has_mirror: bool = True  # False: a bare A1, every sample is planar, no slices
    has_motors: bool = True  # False: DRIVE is acknowledged by the watchdog but moves nothing
    has_odometry: bool = True
    max_speed_mm_s: int = MAX_SPEED_MM_S
    max_turn_mrad_s: int = MAX_TURN_MRAD_S
    wheel_track_mm: int = WHEEL_TRACK_MM

    @classmethod
    def fixed_mirror(cls, alpha_cdeg: float | None, **kwargs: Any) -> Board:
        """A rig whose mirror does not move: alpha limited to one angle (None: no mirror)."""
        if alpha_cdeg is None:
            return cls(has_mirror=False, alpha_limit_min_cdeg=0, alpha_limit_max_cdeg=0, **kwargs)
        a = int(round(alpha_cdeg))
        return cls(alpha_limit_min_cdeg=a, alpha_limit_max_cdeg=a, **kwargs)
