"""Board constants of the robot, mirrored from docs/protocol.md (and `firmware/mirrorscan/src/board.h`).

The firmware model (`backend.sim.firmware_model`) applies exactly these rules, so the virtual
robot clamps, times out and reports like the Uno will.  A :class:`Board` bundles them so a link
that is not the Uno robot — a bare A1 on USB (`rplidar://`) with a fixed mirror and no motors —
can run the same model with its own limits.
"""
from __future__ import annotations

from dataclasses import dataclass

# Horizontal window: β is clamped into ±MIRROR_HALF_WIDTH_CDEG.
MIRROR_HALF_WIDTH_CDEG = 2500
# β = A1 angle − MIRROR_AZIMUTH_Q6: the A1's 0° faces the mirror on the reference rig.
MIRROR_AZIMUTH_Q6 = 0
# Mirror tilt limits (servo travel that keeps the fan clear of the rig), centidegrees.
ALPHA_LIMIT_MIN_CDEG = 0
ALPHA_LIMIT_MAX_CDEG = 3000
SETTLE_MAX_MS = 1000
ALPHA_STEP_MIN_CDEG = 100  # the servo's precision: 1°

# Drive.
MAX_SPEED_MM_S = 500
MAX_TURN_MRAD_S = 2000
WHEEL_TRACK_M = 0.25
WHEEL_TRACK_MM = 250
# A wheel at PWM 255 runs at MAX_SPEED_MM_S (firmware/mirrorscan/src/motors.h): a wheel's speed
# v = speed ± turn·track/2 maps to pwm = round(v · 255 / MAX_SPEED_MM_S), clamped to ±255.
PWM_MAX = 255

# Timing, milliseconds.
DRIVE_TIMEOUT_MS = 500
GATEWAY_LOST_MS = 1000
HEARTBEAT_PERIOD_MS = 200
TELEMETRY_PERIOD_MS = 500
ODOMETRY_PERIOD_MS = 100
# Without LIDAR samples for this long the firmware reports LIDAR_TIMEOUT and restarts it.
LIDAR_TIMEOUT_MS = 1000

# ERROR RESET detail: MCUSR after a power-on reset (PORF).
MCUSR_POWER_ON = 0x01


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
    def fixed_mirror(cls, alpha_cdeg: int | None, **kwargs) -> "Board":
        """A rig whose mirror does not move: alpha limited to one angle (None: no mirror)."""
        if alpha_cdeg is None:
            return cls(has_mirror=False, alpha_limit_min_cdeg=0, alpha_limit_max_cdeg=0, **kwargs)
        a = int(round(alpha_cdeg))
        return cls(alpha_limit_min_cdeg=a, alpha_limit_max_cdeg=a, **kwargs)
