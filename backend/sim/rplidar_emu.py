"""`mirrorscan-rplidar-emu`: an RPLIDAR A1 on a pseudo-terminal, measuring the demo scene.

    $ mirrorscan-rplidar-emu [--scene demo] [--seed 0] [--alpha DEG] [--rate-hz 7.5]
    /dev/pts/7                      ← first stdout line: open this as the A1's serial port

The emulated A1 stands on the scene's rig at the robot's start pose, with the mirror fixed at
--alpha degrees (0: the mirror passes rays on in the scan plane), and answers the Slamtec
protocol (backend.rplidar): GET_INFO, GET_HEALTH, GET_SAMPLERATE, SCAN and FORCE_SCAN (samples
streamed in real time, paced to the wall clock, from the A1 model of backend.sim.lidar), STOP,
RESET (stops and prints the A1's boot banner).  Unknown commands, EXPRESS_SCAN and the A2's
motor-PWM command `A5 F0 02 94 02 C1` are ignored, as an A1 does.  DTR (the motor line on USB
adapters) cannot be set on a pty; host libraries that set it need the work-around in
docs/simulator.md.  SIGTERM / SIGINT end it cleanly.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import select
import signal
import sys
import time
import tty
from dataclasses import replace

import numpy as np

from backend import rplidar
from backend.rplidar import Command

from .lidar import A1Model
from .scene import Scene, SceneError, load_scene

A1_INFO_MODEL = 0x18  # A1M8
A1_FIRMWARE = (1, 29)  # major, minor
A1_HARDWARE = 7
BOOT_BANNER = b"RP LIDAR System.\r\nFirmware Ver 1.29 - rtm, HW Ver 7\r\nModel: 18\r\n"
POLL_S = 0.005
BACKLOG_MAX = 32 * 1024  # ≈ 3 s of samples held for a slow reader, then the oldest are lost


class EmulatedA1:
    """The device side of an A1, sans-I/O: `receive(data, t)` → reply bytes, `poll(t)` → the
    scan samples measured up to time t (empty unless scanning)."""

    def __init__(self, scene: Scene, seed: int = 0, alpha_deg: float = 0.0, rotation_hz: float | None = None):
        spec = scene.lidar if rotation_hz is None else replace(scene.lidar, rotation_hz=rotation_hz)
        self.scene = scene
        self.alpha_deg = float(alpha_deg)
        self.model = A1Model(spec, np.random.default_rng(seed))
        self.parser = rplidar.DeviceParser()
        self.scanning = False
        self.samples_sent = 0
        digest = hashlib.sha256(f"mirrorscan A1 emulator {seed}".encode()).digest()
        self.info = rplidar.DeviceInfo(A1_INFO_MODEL, A1_FIRMWARE[1], A1_FIRMWARE[0], A1_HARDWARE, digest[:16])
        self._t = 0.0

    def receive(self, data: bytes, t: float) -> bytes:
        """Requests from the host at time t → the bytes the A1 answers (before any new samples)."""
        out = bytearray(self.poll(t))
        for req in self.parser.feed(data):
            if req.cmd == Command.GET_INFO:
                out += rplidar.INFO_DESCRIPTOR + rplidar.encode_info(self.info)
            elif req.cmd == Command.GET_HEALTH:
                out += rplidar.HEALTH_DESCRIPTOR + rplidar.encode_health(rplidar.DeviceHealth(rplidar.HealthStatus.GOOD, 0))
            elif req.cmd == Command.GET_SAMPLERATE:
                us = int(round(1e6 / self.model.spec.sample_rate_hz))
                out += rplidar.SAMPLERATE_DESCRIPTOR + rplidar.encode_samplerate(rplidar.SampleRate(us, us // 2))
            elif req.cmd in (Command.SCAN, Command.FORCE_SCAN):
                self.model.timing(t)  # the motor kept turning: skip what was not measured
                self._t = t
                self.scanning = True
                out += rplidar.SCAN_DESCRIPTOR
            elif req.cmd == Command.STOP:
                self.scanning = False
            elif req.cmd == Command.RESET:
                self.scanning = False
                out += BOOT_BANNER
            # EXPRESS_SCAN is not emulated: no answer, as for any command an A1 ignores.
        return bytes(out)

    def poll(self, t: float) -> bytes:
        if not self.scanning or t <= self._t:
            return b""
        s = self.model.advance(t, self.scene, self.scene.mount, self.scene.robot.start,
                               lambda times: np.full(np.shape(times), self.alpha_deg))
        self._t = t
        self.samples_sent += len(s)
        return rplidar.encode_samples(s.start_flag, s.quality, s.angle_q6, s.distance_q2)


def _parse_args(argv):
    p = argparse.ArgumentParser(prog="mirrorscan-rplidar-emu",
                                description="An RPLIDAR A1 on a pseudo-terminal, measuring a mirrorscan scene.")
    p.add_argument("--scene", default="demo", help="built-in scene name or scene file (default: demo)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--alpha", type=float, default=0.0, help="fixed mirror tilt in degrees (default 0)")
    p.add_argument("--rate-hz", type=float, default=None, help="rotation rate, 5.5–10 Hz (default: the scene's, 7.5)")
    args = p.parse_args(argv)
    if args.rate_hz is not None and not 5.5 <= args.rate_hz <= 10.0:
        p.error(f"--rate-hz {args.rate_hz}: the A1 turns at 5.5–10 Hz")
    if not 0.0 <= args.alpha <= 45.0:
        p.error(f"--alpha {args.alpha}: expected 0–45 degrees")
    return args


def main(argv=None) -> int:
    args = _parse_args(argv)
    try:
        scene = load_scene(args.scene)
    except SceneError as exc:
        print(f"mirrorscan-rplidar-emu: {exc}", file=sys.stderr)
        return 2
    device = EmulatedA1(scene, seed=args.seed, alpha_deg=args.alpha, rotation_hz=args.rate_hz)

    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)  # no echo, no line editing: bytes pass as they are
    os.set_blocking(master, False)
    stop = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.append(True))
    print(os.ttyname(slave), flush=True)

    t0 = time.monotonic()
    backlog = bytearray()  # what the pty would not take yet (a USB adapter's buffer)
    dropped = 0
    try:
        while not stop:
            readable, _, _ = select.select([master], [], [], POLL_S)
            now = time.monotonic() - t0
            if readable:
                try:
                    data = os.read(master, 4096)
                except OSError:  # EAGAIN, EINTR, or EIO while nobody has the slave open
                    data = b""
                backlog += device.receive(data, now)
            backlog += device.poll(now)
            if backlog:
                try:
                    del backlog[:os.write(master, backlog)]
                except OSError:
                    pass
                if len(backlog) > BACKLOG_MAX:  # nobody reads: the A1 does not wait for them
                    dropped += len(backlog) - BACKLOG_MAX
                    del backlog[:len(backlog) - BACKLOG_MAX]
    finally:
        os.close(master)
        os.close(slave)
    print(f"stopped: {device.samples_sent} samples measured, {dropped} bytes unread", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
