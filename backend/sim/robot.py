"""The virtual robot: scene + A1 model + mirror servo + firmware model + body, on a simulated clock.

    scene = load_scene("demo")
    robot = VirtualRobot(scene, seed=0)
    robot.receive(downlink_bytes)      # from the gateway
    uplink = robot.step(0.01)          # advance 10 ms of simulated time

Each step: scripted scene events due by its end are applied; the body moves with the motor
outputs in force; the A1 measures from the new pose (the robot moves ≤ 25 mm in a 50 ms step);
the firmware model turns the samples and its periodic tasks into wire-protocol bytes.  Within a
step the mirror's motion is exact: the firmware commands the next position only after the
window, and a step (≤ 50 ms) is shorter than the time from one window's end to the next
window's start (≥ 86 ms at 10 Hz with the full 50° mirror), so no sample is cast with a mirror
angle commanded later in the same step.

Everything random is drawn from generators spawned from `seed`: one seed, identical bytes.
"""
from __future__ import annotations

import math

import numpy as np

from backend.board import Board

from .body import Body
from .firmware_model import FirmwareModel
from .lidar import A1Model
from .rig_errors import PerturbedRig
from .scene import Scene
from .servo import Servo

MAX_STEP_S = 0.05


class VirtualRobot:
    """One simulated robot in `scene` (a private copy: scripted events do not touch the
    caller's)."""

    def __init__(self, scene: Scene, seed: int = 0, board: Board | None = None, *,
                 key: bytes | None = None, epoch: int = 0):
        self.scene = scene.copy()
        self.seed = seed
        self.mount = self.scene.mount
        self.time = 0.0
        self._events = sorted(self.scene.events, key=lambda e: e.t)
        rng_lidar, rng_servo, rng_mcu = (
            np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3)
        )
        self._rng_mcu = rng_mcu
        errors = self.scene.rig_errors
        # the rig's error table is drawn from the servo's stream (unused before: other streams
        # stay put)
        self.rig = None if errors is None else PerturbedRig(errors, rng_servo)
        self.lidar = A1Model(self.scene.lidar, rng_lidar, self.rig)
        azimuth_q6 = int(round(self.scene.lidar.azimuth_deg * 64)) % (360 * 64)
        board = board or Board(
            mirror_azimuth_q6=azimuth_q6,
            mirror_half_width_cdeg=int(round(self.mount.mirror_half_width_deg * 100)),
        )
        self.body = Body(
            self.scene,
            wheel_track_m=board.wheel_track_mm / 1000,
            wheel_max_mm_s=board.max_speed_mm_s,
        )
        self.servo = Servo(board.alpha_limit_min_cdeg / 100)
        self.firmware = FirmwareModel(
            board,
            self.servo,
            odometry=self._odometry,
            battery_mv=self._battery_mv,
            loop_us=self._loop_us,
            key=key,
            epoch=epoch,
        )
        self._pending = bytearray(self.firmware.take_output())  # boot messages go out with step 1

    # -- API -------------------------------------------------------------------------------
    def receive(self, data: bytes) -> None:
        """Downlink bytes from the gateway, arriving now."""
        self.firmware.receive(data, self.time)

    def step(self, dt: float) -> bytes:
        """Advance simulated time by dt seconds (0 < dt ≤ 0.05); returns the uplink bytes."""
        if not 0 < dt <= MAX_STEP_S + 1e-12:
            raise ValueError(f"step of {dt} s: expected 0 < dt <= {MAX_STEP_S}")
        t0, t1 = self.time, self.time + dt
        while self._events and self._events[0].t <= t1:
            self.scene.apply_event(self._events.pop(0))
        self.body.step(t0, dt, self.firmware.motor_left, self.firmware.motor_right)
        samples = self.lidar.advance(
            t1, self.scene, self.mount, self.body.pose, self._mirror_tilt_at
        )
        self.firmware.run(samples, t1)
        self.time = t1
        out = bytes(self._pending) + self.firmware.take_output()
        self._pending.clear()
        return out

    def _mirror_tilt_at(self, t) -> np.ndarray:
        """The mirror's true tilt (degrees): the servo's, through the rig's errors if any."""
        nominal = self.servo.angle_at(t)
        if self.rig is None:
            return nominal
        return self.rig.true_alpha_deg(nominal, self.servo.target_at(t), self.servo.direction_at(t))

    # -- models the firmware reads ---------------------------------------------------------
    def _odometry(self) -> tuple[float, float, float]:
        """Pose relative to the start pose (what wheel odometry from boot would report)."""
        x0, y0, h0 = self.scene.robot.start
        x, y, h = self.body.pose
        c, s = math.cos(h0), math.sin(h0)
        dx, dy = x - x0, y - y0
        return (c * dx + s * dy, -s * dx + c * dy, math.remainder(h - h0, math.tau))

    def _battery_mv(self, t: float) -> int:
        """A 2S Li-ion pack: 8.1 V, −1 mV per 30 s, sagging with motor load, ±3 mV noise."""
        load = (abs(self.firmware.motor_left) + abs(self.firmware.motor_right)) / 510
        return int(round(8100 - t / 30 - 150 * load + 3 * self._rng_mcu.standard_normal()))

    def _loop_us(self) -> int:
        """Longest main-loop pass: ≈ 1.2 ms plus jitter (a model of the Uno's loop)."""
        return int(1200 + self._rng_mcu.integers(0, 400))
