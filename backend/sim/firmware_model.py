"""The robot firmware, modelled: A1 samples and gateway bytes in, wire-protocol bytes out.

It behaves as docs/protocol.md says the Uno firmware does (§3, §4): boot messages, config
clamping with the board constants, the three sweep orders and the settle rule, one slice per
rotation per mirror position (split into parts of ≤ 81 samples), planar chunks every
`planar_every` rotations, periodic HEARTBEAT / TELEMETRY / ODOMETRY, the DRIVE watchdog, the
latched e-stop, REQUEST, ERROR replies and counters.

It is sans-I/O and clock-free: callers hand it samples (`run`) and downlink bytes (`receive`)
with simulated or wall-clock times and collect the uplink with `take_output`.  The virtual
robot drives it with the A1 model and a servo; the `rplidar://` link drives it with a real A1
(parsed by backend.rplidar), a :class:`~backend.sim.servo.FixedMirror` and a board without
motors (:meth:`Board.fixed_mirror`), so a bare A1 on USB speaks our protocol too.

Rotations are counted by the firmware, not by the A1's start flag: a rotation runs from β = −180° to
+180° (the side opposite the mirror) and begins where β falls back by more than 90°, so the
horizontal window around β = 0 never straddles a rotation boundary.  A sample whose β falls back
less than that is dropped (counted in `samples_out_of_order`), and so is one more than 270° above
the last sample kept: a sample of the rotation just ended that arrives after the seam (in capsule
modes the A1's distance-dependent angle corrections reorder samples by up to ~30°, and jitter can
too) — taken as rising, it would end a rotation of one sample.  Samples between the window and the
mirror's edge hit the mirror but are outside the window: they are sent neither as slice nor as
planar samples.
"""
from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from backend import board as B
from backend import protocol as wire
from backend.board import Board
from backend.protocol import ConfigField, ErrorCode, MsgType, ScanConfig, State
from backend.security import Endpoint

from .lidar import A1Samples
from .servo import FixedMirror
from .sweep import Sweep, position_count

_Q6_HALF_TURN = 180 * 64
_Q6_TURN = 360 * 64
_WRAP_DROP_Q6 = 90 * 64  # β falling back by more than this starts a new rotation
_LATE_RISE_Q6 = 270 * 64  # β rising by more than this is a late sample of the last rotation
# offset still ≤ 1023 after rounding
_MAX_SPAN_Q6 = wire.OFFSET_MAX_Q3 * wire.Q6_PER_Q3 + wire.Q6_PER_Q3 // 2 - 1


def _not_late(beta: np.ndarray, prev: int | None) -> np.ndarray:
    """Which samples are not late ones of the previous rotation: more than 270° above the last
    sample kept (``prev`` before the first). A dropped sample does not become the last kept, so
    from the first late one on (at most once a rotation, at the seam) this walks the samples."""
    before = np.concatenate(([beta[0] if prev is None else prev], beta[:-1]))
    late = np.flatnonzero(beta > before + _LATE_RISE_Q6)
    keep = np.ones(beta.size, dtype=bool)
    if late.size:
        first = int(late[0])
        last = int(before[first])
        for i in range(first, beta.size):
            b = int(beta[i])
            if b > last + _LATE_RISE_Q6:
                keep[i] = False
            else:
                last = b
    return keep


# ---------------------------------------------------------------------------------------------
# Config clamping (the firmware's rules, docs/protocol.md §3 CONFIG_APPLIED)
# ---------------------------------------------------------------------------------------------

def round_to_degree(cdeg: int) -> int:
    """Round centidegrees to whole degrees, halves away from zero (C: (v ± 50) / 100 · 100)."""
    return int(math.copysign((abs(cdeg) + 50) // 100 * 100, cdeg))


UNO_BOARD = Board()  # the default robot's limits (frozen, so one instance serves all)


def clamp_config(requested: ScanConfig, board: Board = UNO_BOARD) -> tuple[ScanConfig, ConfigField]:
    """The config the robot applies for `requested`, and the fields it changed (`clamped`)."""
    half = board.mirror_half_width_cdeg
    b_min = min(max(requested.beta_min_cdeg, -half), half)
    b_max = min(max(requested.beta_max_cdeg, -half), half)
    if b_min > b_max:
        b_min, b_max = b_max, b_min
    lo, hi = board.alpha_limit_min_cdeg, board.alpha_limit_max_cdeg
    # Into the limits, to whole degrees, and into the limits again (a fixed rig's limit may
    # be a fraction of a degree; the Uno's are whole degrees, so the second clamp is a no-op).
    a_min = min(max(round_to_degree(min(max(requested.alpha_min_cdeg, lo), hi)), lo), hi)
    a_max = min(max(round_to_degree(min(max(requested.alpha_max_cdeg, lo), hi)), lo), hi)
    if a_min > a_max:
        a_min, a_max = a_max, a_min
    step = max(round_to_degree(requested.alpha_step_cdeg), B.ALPHA_STEP_MIN_CDEG)
    settle = min(requested.settle_ms, board.settle_max_ms)
    order = requested.order if requested.order in (0, 1, 2) else 0
    applied = ScanConfig(b_min, b_max, a_min, a_max, step, settle, order, requested.planar_every)
    clamped = ConfigField(0)
    for name in ScanConfig.FIELD_NAMES:
        if getattr(applied, name) != getattr(requested, name):
            clamped |= ConfigField[name]
    return applied, clamped


def _c_div(a: int, b: int) -> int:
    """Integer division truncating towards zero, as C's `/`."""
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b > 0) else -q


def drive_to_pwm(speed_mm_s: int, turn_mrad_s: int, board: Board = UNO_BOARD) -> tuple[int, int]:
    """DRIVE → (left, right) PWM, in the firmware's integer arithmetic (firmware motors.c):
    clamp speed and turn, v = speed ∓ turn·track_mm/2000, pwm = v·255/MAX_SPEED rounded
    (halves away from zero) and clamped to ±255."""
    speed = min(max(speed_mm_s, -board.max_speed_mm_s), board.max_speed_mm_s)
    half = _c_div(
        min(max(turn_mrad_s, -board.max_turn_mrad_s), board.max_turn_mrad_s) * board.wheel_track_mm,
        2000,
    )

    def pwm(v: int) -> int:
        scaled = v * B.MOTOR_PWM_MAX
        rounded = _c_div(
            scaled + (board.max_speed_mm_s // 2 if scaled >= 0 else -(board.max_speed_mm_s // 2)),
            board.max_speed_mm_s,
        )
        return min(max(rounded, -B.MOTOR_PWM_MAX), B.MOTOR_PWM_MAX)

    return pwm(speed - half), pwm(speed + half)


def cdeg_to_q6(cdeg: int) -> int:
    """Centidegrees → 1/64°, truncating towards zero as the C firmware's integer division."""
    return int(cdeg * 64 / 100)


def beta_q6_of(angle_q6: np.ndarray, azimuth_q6: int) -> np.ndarray:
    """β in q6, wrapped into (−180°, 180°], from raw A1 angles."""
    b = np.remainder(angle_q6.astype(np.int32) - azimuth_q6, _Q6_TURN)
    return np.where(b > _Q6_HALF_TURN, b - _Q6_TURN, b).astype(np.int32)


# ---------------------------------------------------------------------------------------------
# The model
# ---------------------------------------------------------------------------------------------

class FirmwareModel:
    """The robot's MCU.  Feed it with `run(samples, t_end)` and `receive(data, t)`.

    Args:
        board: limits and capabilities (the Uno robot by default).
        mirror: the servo (anything with `command(deg, t)`, `angle_at(t)`, `command_time`).
        odometry: callable returning the pose (x m, y m, heading rad) relative to the start,
            or None where the robot has no odometry.
        battery_mv: callable t → battery voltage in mV, or None for a constant 8100 mV.
        t0: boot time, seconds (the boot messages carry it).
    """

    _beta_max: int  # the highest β sent in this rotation (set by _begin_rotation)

    def __init__(
        self,
        board: Board = UNO_BOARD,
        mirror=None,
        *,
        odometry: Callable[[], tuple] | None = None,
        battery_mv: Callable[[float], int] | None = None,
        loop_us: Callable[[], int] | None = None,
        t0: float = 0.0,
        key: bytes | None = None,
        epoch: int = 0,
    ):
        self.board = board
        self.mirror = (
            mirror if mirror is not None else FixedMirror(board.alpha_limit_min_cdeg / 100)
        )
        self.odometry = odometry if board.has_odometry else None
        self._battery_mv = battery_mv or (lambda t: 8100)
        self._loop_us = loop_us or (lambda: 1200)
        self._encoder = wire.Encoder()
        # With a key (the robot's EEPROM, docs/security.md): the firmware's policy — only
        # SECURE frames that open are acted on; the one plain frame obeyed is ESTOP 1.
        self.security = None if key is None or not any(key) else Endpoint(key, "robot", epoch=epoch)
        self._decoder = wire.Decoder(open_secure=self.security.open if self.security else None)
        self._rx_ok_keyed = 0
        self._out = bytearray()
        self.time = t0
        self._boot_t = t0

        # Counters (TELEMETRY).
        self.rotations = 0
        self.lidar_bytes_lost = 0
        self.lidar_resyncs = 0
        self.samples_out_of_order = 0  # dropped: β went back within a rotation

        # Drive and safety.
        self.motor_left = 0
        self.motor_right = 0
        self.estop_latched = False
        self._drive_until: float | None = None  # a DRIVE is in force until then
        self._last_rx_t = t0 - B.GATEWAY_LOST_MS / 1000  # no gateway frame yet: link lost
        self._bad_reported = 0

        # Periodic tasks: next due times.
        self._next_heartbeat = t0 + B.HEARTBEAT_PERIOD_MS / 1000
        self._next_telemetry = t0 + B.TELEMETRY_PERIOD_MS / 1000
        self._next_odometry = t0 + B.ODOMETRY_PERIOD_MS / 1000
        self._last_sample_t = t0
        self._lidar_timed_out = False

        # Scan state.
        self.config_id = 0
        self.config, self.clamped = clamp_config(ScanConfig.DEFAULT, board)
        self._rotation = 0  # wire rotation counter (mod 65536)
        self._prev_beta: int | None = None
        self._phase = 0  # 0 before the window, 1 in it, 2 past it (this rotation)
        self._use_window = False
        self._window_got = False  # a sample of this rotation's window was kept
        self._slice: list[np.ndarray] = []  # buffered window samples: [beta_q6, distance_mm, t]
        self._slice_parts = 0
        self._planar_rotation = False
        self._planar: list[np.ndarray] = []  # buffered planar samples: [beta_q6, distance_mm]
        self._planar_chunk = 0
        self._restart_sweep(t0)
        self._begin_rotation()

        self._send(wire.ConfigApplied(0, self.config, self.clamped))
        self._send(wire.Error(ErrorCode.RESET, B.MCUSR_POWER_ON))

    # -- outputs ---------------------------------------------------------------------------

    def set_key(self, key: bytes | None, epoch: int) -> None:
        """What a PAIR over USB leaves (docs/security.md "Keys"): the key in the EEPROM (None or
        all zero: none) and a new epoch. The reset that comes with it is not modelled."""
        security = None if key is None or not any(key) else Endpoint(key, "robot", epoch=epoch)
        self._decoder = wire.Decoder(open_secure=security.open if security else None)
        self.security = security
    def take_output(self) -> bytes:
        """The uplink bytes produced since the last call."""
        out = bytes(self._out)
        self._out.clear()
        return out

    def _send(self, message) -> None:
        if self.security is not None and not isinstance(message, (wire.ScanSlice, wire.PlanarScan)):
            # scans go plain (SECURE_SCANS 0)
            message = self.security.seal(message, self._encoder.seq)
        self._out += self._encoder.encode(message)

    def state(self, t: float | None = None) -> int:
        """HEARTBEAT/TELEMETRY state bits at time t (default: now)."""
        t = self.time if t is None else t
        bits = 0
        if self.estop_latched:
            bits |= State.ESTOP_LATCHED
        if self._drive_until is not None:
            bits |= State.MOTORS_ENABLED
        if t - self._last_rx_t >= B.GATEWAY_LOST_MS / 1000 - 1e-9:
            bits |= State.LINK_LOST
        if self.board.has_mirror and self._sweep.n > 1:
            bits |= State.SWEEPING
        return int(bits)

    def report_lidar_health(self, error_code: int) -> None:
        """The A1 answered GET_HEALTH with an error: ERROR LIDAR_HEALTH(code)."""
        self._send(wire.Error(ErrorCode.LIDAR_HEALTH, error_code & 0xFFFF))

    @property
    def decoder_stats(self) -> wire.DecoderStats:
        return self._decoder.stats

    def _ms(self, t: float) -> int:
        return int(round((t - self._boot_t) * 1000)) & 0xFFFFFFFF

    # -- downlink --------------------------------------------------------------------------
    def receive(self, data: bytes, t: float | None = None) -> None:
        """Bytes from the gateway, arriving at time t (default: now)."""
        t = self.time if t is None else t
        if self.security is not None:
            self._receive_keyed(data, t)
            return
        stats = self._decoder.stats
        good_before = stats.frames + stats.unknown_frames
        messages = self._decoder.feed(data)
        if stats.frames + stats.unknown_frames > good_before:
            self._last_rx_t = t
        for reason, msg_type in self._decoder.rejected:
            code = ErrorCode.UNKNOWN_TYPE if reason == "unknown" else ErrorCode.BAD_LENGTH
            self._send(wire.Error(code, msg_type))
        for message in messages:
            self._handle(message, t)

    def _receive_keyed(self, data: bytes, t: float) -> None:
        """The firmware's admit() (app.c): a plain frame is refused (counted "unsecured")
        unless it is ESTOP 1, which latches and is all it does."""
        dec, sec = self._decoder, self.security
        assert sec is not None  # keyed only when the robot has a key
        messages = dec.feed(data)
        for (reason, msg_type), secure in zip(dec.rejected, dec.rejected_secured, strict=True):
            if not secure:
                sec.reject_unsecured()
                continue
            if reason == "unknown":
                self._rx_ok_keyed += 1
                self._last_rx_t = t
            self._send(
                wire.Error(
                    ErrorCode.UNKNOWN_TYPE if reason == "unknown" else ErrorCode.BAD_LENGTH,
                    msg_type,
                )
            )
        for message, secure in zip(messages, dec.secured, strict=True):
            if not secure:
                if isinstance(message, wire.EStop) and message.engage:
                    self.estop_latched = True
                    self._stop_motors()
                else:
                    sec.reject_unsecured()
                continue
            self._rx_ok_keyed += 1
            self._last_rx_t = t
            self._handle(message, t)

    def security_counts(self) -> wire.LinkSecurity | None:
        """What LINK_SECURITY reports: the reasons the MCU cannot tell apart are bad tags."""
        if self.security is None:
            return None
        r = self.security.stats.rejected
        bad_tag = r["bad_tag"] + r["old_epoch"] + r["reflected"] + r["other_robot"] + r["malformed"]
        return wire.LinkSecurity(
            1,
            self.security.epoch & 0xFFFFFFFF,
            self.security.stats.accepted & 0xFFFF,
            bad_tag & 0xFFFF,
            r["replayed"] & 0xFFFF,
            r["too_old"] & 0xFFFF,
            r["unsecured"] & 0xFFFF,
        )

    def _handle(self, m, t: float) -> None:
        if isinstance(m, wire.Drive):
            self._drive(m, t)
        elif isinstance(m, wire.EStop):
            self.estop_latched = bool(m.engage)
            if self.estop_latched:
                self._stop_motors()
        elif isinstance(m, wire.ConfigSet):
            self.config_id = m.config_id
            self.config, self.clamped = clamp_config(m.config, self.board)
            self._send(wire.ConfigApplied(self.config_id, self.config, self.clamped))
            self._restart_sweep(t)
        elif isinstance(m, wire.Request):
            if m.what == MsgType.CONFIG_APPLIED:
                self._send(wire.ConfigApplied(self.config_id, self.config, self.clamped))
            elif m.what == MsgType.TELEMETRY:
                self._send_telemetry(t)
            elif m.what == MsgType.HEARTBEAT:
                self._send(wire.Heartbeat(self._ms(t), self.state(t)))
            elif m.what == MsgType.ODOMETRY and self.odometry is not None:
                self._send_odometry(t)
            else:
                self._send(wire.Error(ErrorCode.UNKNOWN_TYPE, m.what))
        elif isinstance(m, (wire.Heartbeat, wire.Error)):
            pass  # link alive (noted above); a gateway's ERROR is informative
        else:  # a robot → gateway type sent to the robot
            self._send(wire.Error(ErrorCode.UNKNOWN_TYPE, int(m.TYPE)))

    def _drive(self, m: wire.Drive, t: float) -> None:
        if self.estop_latched:
            return
        if self.board.has_motors:
            self.motor_left, self.motor_right = drive_to_pwm(
                m.speed_mm_s, m.turn_mrad_s, self.board
            )
        self._drive_until = t + B.DRIVE_TIMEOUT_MS / 1000

    def _stop_motors(self) -> None:
        self.motor_left = self.motor_right = 0
        self._drive_until = None

    # -- time ------------------------------------------------------------------------------
    def run(self, samples: A1Samples, t_end: float) -> None:
        """Process `samples` (times ≤ t_end, rising) and every periodic task due up to t_end,
        in time order."""
        i = 0
        for _ in range(10_000):  # bounded: each pass fires one task and moves its due time on
            due = self._next_due()
            if due > t_end:
                break
            j = int(np.searchsorted(samples.t, due, side="right"))
            self._samples(samples[i:j])
            i = j
            self._fire(due)
        self._samples(samples[i:])
        self.time = max(self.time, t_end)

    def _next_due(self) -> float:
        due = min(self._next_heartbeat, self._next_telemetry)
        if self.odometry is not None:
            due = min(due, self._next_odometry)
        if self._drive_until is not None:
            due = min(due, self._drive_until)
        if not self._lidar_timed_out:
            due = min(due, self._last_sample_t + B.LIDAR_STALL_MS / 1000)
        return due

    def _fire(self, t: float) -> None:
        self.time = max(self.time, t)
        if self._drive_until is not None and t >= self._drive_until:
            self._stop_motors()
            self._send(wire.Error(ErrorCode.DRIVE_TIMEOUT, 0))
        if not self._lidar_timed_out and t >= self._last_sample_t + B.LIDAR_STALL_MS / 1000:
            self._lidar_timed_out = True
            self.lidar_resyncs += 1
            self._send(wire.Error(ErrorCode.LIDAR_TIMEOUT, 0))
        if t >= self._next_heartbeat:
            self._next_heartbeat += B.HEARTBEAT_PERIOD_MS / 1000
            self._send(wire.Heartbeat(self._ms(t), self.state(t)))
            bad = self._decoder.stats.bad_frames
            if bad != self._bad_reported:  # at most one BAD_FRAME report per heartbeat period
                self._bad_reported = bad
                self._send(wire.Error(ErrorCode.BAD_FRAME, bad & 0xFFFF))
        if t >= self._next_telemetry:
            self._next_telemetry += B.TELEMETRY_PERIOD_MS / 1000
            self._send_telemetry(t)
            if self.security is not None:
                self._send(self.security_counts())
        if self.odometry is not None and t >= self._next_odometry:
            self._next_odometry += B.ODOMETRY_PERIOD_MS / 1000
            self._send_odometry(t)

    def _send_telemetry(self, t: float) -> None:
        s = self._decoder.stats
        self._send(
            wire.Telemetry(
                uptime_ms=self._ms(t),
                battery_mv=int(self._battery_mv(t)) & 0xFFFF,
                loop_us_max=int(self._loop_us()) & 0xFFFF,
                rotations=self.rotations & 0xFFFF,
                lidar_bytes_lost=self.lidar_bytes_lost & 0xFFFF,
                lidar_resyncs=self.lidar_resyncs & 0xFFFF,
                rx_ok=(self._rx_ok_keyed if self.security else s.frames + s.unknown_frames)
                & 0xFFFF,
                rx_bad=(
                    s.bad_frames
                    + s.discarded_bytes
                    + s.secure_frames_unverified
                    + (sum(self.security.stats.rejected.values()) if self.security else 0)
                )
                & 0xFFFF,
                motor_left=self.motor_left,
                motor_right=self.motor_right,
                state=self.state(t),
            )
        )

    def _send_odometry(self, t: float) -> None:
        assert self.odometry is not None  # both callers check
        x, y, heading = self.odometry()
        self._send(wire.Odometry(
            time_ms=self._ms(t),
            x_mm=int(round(x * 1000)),
            y_mm=int(round(y * 1000)),
            heading_mrad=int(round(math.remainder(heading, math.tau) * 1000)),
        ))

    # -- scanning --------------------------------------------------------------------------
    def _restart_sweep(self, t: float) -> None:
        c = self.config
        self._sweep = Sweep(
            position_count(c.alpha_min_cdeg, c.alpha_max_cdeg, c.alpha_step_cdeg), c.order
        )
        self._command_position(t)
        if self._phase == 1:  # the window in progress was measured for the old config
            self._slice.clear()
            self._use_window = False

    def _position_cdeg(self) -> int:
        c = self.config
        return c.alpha_min_cdeg + self._sweep.index * c.alpha_step_cdeg

    def _command_position(self, t: float) -> None:
        self.mirror.command(self._position_cdeg() / 100.0, t)

    def _samples(self, s: A1Samples) -> None:
        if len(s) == 0:
            return
        self._last_sample_t = float(s.t[-1])
        self._lidar_timed_out = False
        beta = beta_q6_of(s.angle_q6, self.board.mirror_azimuth_q6)
        distance = np.minimum((s.distance_q2.astype(np.int32) + 2) // 4, wire.DISTANCE_MAX_MM)
        keep = _not_late(beta, self._prev_beta)
        if not keep.all():
            self.samples_out_of_order += int((~keep).sum())
            s, beta, distance = s[keep], beta[keep], distance[keep]
            if len(s) == 0:
                return
        prev = np.concatenate(
            ([beta[0] if self._prev_beta is None else self._prev_beta], beta[:-1])
        )
        wraps = np.flatnonzero(beta < prev - _WRAP_DROP_Q6)
        self._prev_beta = int(beta[-1])
        bounds = [0, *wraps.tolist(), len(beta)]
        for k in range(len(bounds) - 1):
            a, b = bounds[k], bounds[k + 1]
            if k > 0:
                self._end_rotation(float(s.t[a]))
            if b > a:
                piece_beta = beta[a:b]
                # β must rise within a rotation: a sample that goes back (angle noise, bytes
                # lost on a real A1, a restarted scan) is dropped rather than sent out of order.
                so_far = np.maximum.accumulate(np.concatenate(([self._beta_max], piece_beta[:-1])))
                rising = piece_beta >= so_far
                self._beta_max = max(self._beta_max, int(piece_beta.max()))
                self.samples_out_of_order += int((~rising).sum())
                self._rotation_piece(piece_beta[rising], distance[a:b][rising], s.t[a:b][rising])

    def _begin_rotation(self) -> None:
        self._beta_max = -_Q6_HALF_TURN
        self._phase = 0
        self._use_window = False
        every = self.config.planar_every
        self._planar_rotation = every > 0 and self._rotation % every == 0
        self._planar_chunk = 0

    def _end_rotation(self, t: float) -> None:
        if self.board.has_mirror and self._phase < 2:
            self._leave_window(t)
        self._flush_planar(last=True)
        self.rotations += 1
        self._rotation = (self._rotation + 1) & 0xFFFF
        self._begin_rotation()

    def _rotation_piece(self, beta: np.ndarray, distance: np.ndarray, t: np.ndarray) -> None:
        if beta.size == 0:
            return
        if not self.board.has_mirror:
            self._add_planar(beta, distance)
            return
        c = self.config
        raw = np.where(
            beta < cdeg_to_q6(c.beta_min_cdeg),
            0,
            np.where(beta <= cdeg_to_q6(c.beta_max_cdeg), 1, 2),
        )
        phase = np.maximum.accumulate(np.maximum(raw, self._phase))
        planar = np.abs(beta) > cdeg_to_q6(self.board.mirror_half_width_cdeg)
        before, inside = phase == 0, phase == 1
        self._add_planar(beta[before & planar], distance[before & planar])
        if inside.any() or (phase == 2).any():
            first = int(np.argmax(phase >= 1))
            if self._phase == 0:
                self._enter_window(float(t[first]))
            if inside.any():
                self._add_window(beta[inside], distance[inside], t[inside])
            after = phase == 2
            if after.any():
                if self._phase < 2:
                    self._leave_window(float(t[int(np.argmax(after))]))
                self._add_planar(beta[after & planar], distance[after & planar])
            else:
                self._phase = 1

    def _enter_window(self, t: float) -> None:
        settle = self.config.settle_ms / 1000
        self._use_window = t - self.mirror.command_time >= settle - 1e-9
        self._window_got = False
        self._slice.clear()
        self._slice_parts = 0
        self._phase = 1

    def _add_window(self, beta, distance, t) -> None:
        if not self._use_window:
            return
        self._window_got = self._window_got or len(beta) > 0
        self._slice.append(np.stack((beta.astype(np.float64), distance.astype(np.float64), t)))
        buf = np.concatenate(self._slice, axis=1)
        for _ in range(len(beta) + 1):
            j = min(
                wire.SCAN_SLICE_MAX_SAMPLES,
                int(np.searchsorted(buf[0], buf[0, 0] + _MAX_SPAN_Q6, side="right")),
            )
            if j >= buf.shape[1]:
                break
            self._emit_slice(buf[:, :j], more=True)  # a sample that does not fit: more follow
            buf = buf[:, j:]
        self._slice = [buf]

    def _leave_window(self, t: float) -> None:
        self._phase = 2
        if not self._use_window:
            return  # not settled when the window began: measure this position once more
        if not self._window_got:
            # no sample arrived in the window (LIDAR data lost): once more, or the sweep skips it
            return
        if self._slice:
            buf = np.concatenate(self._slice, axis=1)
            if buf.shape[1]:
                self._emit_slice(buf, more=False)
        self._slice = []
        self._sweep.advance()
        self._command_position(t)

    def _emit_slice(self, buf: np.ndarray, more: bool) -> None:
        flags = 0
        if self._sweep.starts_sweep and self._slice_parts == 0:
            flags |= wire.SliceFlag.FIRST_OF_SWEEP
        if more:
            flags |= wire.SliceFlag.MORE_PARTS
        t_mid = float(buf[2].mean())
        alpha_meas = float(self.mirror.angle_at(np.array([t_mid]))[0])
        self._send(wire.ScanSlice.from_samples(
            self._rotation, self._sweep.index, int(flags), self._position_cdeg(),
            int(round(alpha_meas * 100)), buf[0].astype(np.int64), buf[1].astype(np.int64)))
        self._slice_parts += 1

    def _add_planar(self, beta, distance) -> None:
        if not self._planar_rotation or beta.size == 0:
            return
        self._planar.append(np.stack((beta, distance)).astype(np.int64))
        buf = np.concatenate(self._planar, axis=1)
        for _ in range(beta.size + 1):
            j = min(
                wire.PLANAR_SCAN_MAX_SAMPLES,
                int(np.searchsorted(buf[0], buf[0, 0] + _MAX_SPAN_Q6, side="right")),
            )
            if j >= buf.shape[1]:
                break
            self._emit_planar(buf[:, :j], last=False)
            buf = buf[:, j:]
        self._planar = [buf]

    def _flush_planar(self, last: bool) -> None:
        if self._planar:
            buf = np.concatenate(self._planar, axis=1)
            if buf.shape[1]:
                self._emit_planar(buf, last=last)
        self._planar = []

    def _emit_planar(self, buf: np.ndarray, last: bool) -> None:
        flags = wire.PlanarFlag.LAST_CHUNK if last else 0
        self._send(
            wire.PlanarScan.from_samples(
                self._rotation, self._planar_chunk, int(flags), buf[0], buf[1]
            )
        )
        self._planar_chunk += 1


