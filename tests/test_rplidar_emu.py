"""The A1 emulator on a real pty, read with real pyserial (and an independent A1 library)."""
import errno
import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import serial

from backend import rplidar
from backend.rplidar import Command
from backend.sim import load_scene
from backend.sim.rplidar_emu import BOOT_BANNER, EmulatedA1


def read_for(port, seconds: float) -> bytes:
    data = bytearray()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        data += port.read(max(1, port.in_waiting))
    return bytes(data)


def read_exactly(port, n: int) -> bytes:
    data = port.read(n)
    assert len(data) == n, f"expected {n} bytes, got {len(data)}"
    return data


def test_info_health_scan_stop_over_pyserial(emulator):
    proc, path = emulator("--seed", "3")
    with serial.Serial(path, 115200, timeout=1.0) as port:
        port.write(rplidar.request(0xF0, b"\x94\x02"))  # the A2 motor command: ignored
        port.write(rplidar.request(Command.GET_INFO))
        parser = rplidar.HostParser()
        events = parser.feed(read_exactly(port, 27))
        assert events[0] == rplidar.Descriptor(20, rplidar.SendMode.SINGLE, rplidar.DataType.INFO)
        info = events[1]
        assert (info.model, info.firmware, info.hardware) == (0x18, "1.29", 7)

        port.write(rplidar.request(Command.GET_HEALTH))
        events = parser.feed(read_exactly(port, 10))
        assert events[1] == rplidar.DeviceHealth(rplidar.HealthStatus.GOOD, 0)

        port.write(rplidar.request(Command.SCAN))
        assert read_exactly(port, 7) == bytes.fromhex("a55a0500004081")
        parser.feed(rplidar.SCAN_DESCRIPTOR)
        t0 = time.monotonic()
        data = read_for(port, 1.5)
        elapsed = time.monotonic() - t0
        batches = [e for e in parser.feed(data) if isinstance(e, rplidar.ScanSamples)]
        assert parser.dropped_bytes == 0

        port.write(rplidar.request(Command.STOP))
        time.sleep(0.05)
        port.reset_input_buffer()
        assert read_for(port, 0.2) == b""  # silent after STOP

    angle = np.concatenate([b.angle_q6 for b in batches]) / 64.0
    dist = np.concatenate([b.distance_q2 for b in batches]) / 4000.0
    start = np.concatenate([b.start_flag for b in batches])
    # Real-time pacing: ≈ 2000 samples/s, ≈ 7.5 rotations/s.
    assert 1700 * elapsed < angle.size < 2300 * elapsed + 200
    assert 8 <= start.sum() <= 13
    # The demo room from the rig at the robot's start (LIDAR at x = 0.72, y = 2.0; mirror at
    # α = 0 passes rays on in the plane): A1 angle 180° looks back at the west wall (0.72 m),
    # 90° to the right (clockwise) at the south wall, 270° at the north wall (2.0 m each).
    for deg, expected in ((180.0, 0.72), (90.0, 2.0), (270.0, 2.0)):
        near = (np.abs(angle - deg) < 3.0) & (dist > 0)
        assert near.sum() >= 5
        assert np.median(dist[near] * np.abs(np.cos(np.radians(angle[near] - deg)))) == pytest.approx(expected, abs=0.01)


def test_reset_prints_the_banner_and_stops_scanning(emulator):
    _, path = emulator()
    with serial.Serial(path, 115200, timeout=0.5) as port:
        port.write(rplidar.request(Command.SCAN))
        read_for(port, 0.3)
        port.write(rplidar.request(Command.RESET))
        data = read_for(port, 0.4)
        assert BOOT_BANNER in data
        assert data.endswith(BOOT_BANNER)  # nothing streamed after the reset


def test_sigterm_exits_cleanly(emulator):
    proc, path = emulator()
    with serial.Serial(path, 115200, timeout=0.5) as port:
        port.write(rplidar.request(Command.SCAN))
        read_for(port, 0.2)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(5) == 0
    assert "Traceback" not in proc.stderr.read()


def test_bad_scene_is_one_line(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"walls": 3}')
    p = subprocess.run([sys.executable, "-m", "backend.sim.rplidar_emu", "--scene", str(bad)],
                       capture_output=True, text=True, timeout=30)
    assert p.returncode == 2
    assert p.stderr.strip() == "mirrorscan-rplidar-emu: bad.json: walls: expected a list"


def test_emulated_a1_sans_io_mirror_tilt():
    """With the mirror tilted, rays ahead go up: the window sees farther than the plane."""
    scene = load_scene("demo")
    flat, tilted = EmulatedA1(scene, seed=1, alpha_deg=0.0), EmulatedA1(scene, seed=1, alpha_deg=3.0)
    out = {}
    for name, dev in (("flat", flat), ("tilted", tilted)):
        assert dev.receive(rplidar.request(Command.SCAN), 0.0) == rplidar.SCAN_DESCRIPTOR
        raw = b"".join(dev.poll(k * 0.01) for k in range(1, 101))
        parser = rplidar.HostParser()
        parser.feed(rplidar.SCAN_DESCRIPTOR)
        batch = parser.feed(raw)[0]
        a, d = batch.angle_q6 / 64.0, batch.distance_q2 / 4000.0
        ahead = ((a < 2) | (a > 358)) & (d > 0)
        out[name] = np.median(d[ahead])
    # Flat: the crate at x = 5.15 (4.43 m from the LIDAR).  Tilted 3°: rays rise 6° and pass
    # over the 0.25 m crate to the east wall (≈ 5.28 m on the slanted path).
    assert out["flat"] == pytest.approx(4.43, abs=0.05)
    assert out["tilted"] == pytest.approx(5.28 / math.cos(math.radians(6)), abs=0.08)


def _tolerate_pty_dtr(monkeypatch):
    """A pty refuses the DTR ioctl (OSError 25, ENOTTY), which A1 host libraries set to start
    the motor of a USB adapter.  Ignore exactly that refusal, as pyserial itself does on open."""
    original = serial.Serial._update_dtr_state

    def update_dtr_state(self):
        try:
            original(self)
        except OSError as exc:
            if exc.errno != errno.ENOTTY:
                raise

    monkeypatch.setattr(serial.Serial, "_update_dtr_state", update_dtr_state)


def test_independent_rplidar_library_reads_the_emulator(emulator, monkeypatch):
    rplidar_lib = pytest.importorskip("rplidar", reason="the test extra 'rplidar' is not installed")
    _, path = emulator("--seed", "2")
    _tolerate_pty_dtr(monkeypatch)
    lidar = rplidar_lib.RPLidar(path, timeout=2)
    try:
        info = lidar.get_info()
        assert info["model"] == 0x18 and info["firmware"] == (1, 29) and info["hardware"] == 7
        assert lidar.get_health()[0] == "Good"
        scans = []
        for scan in lidar.iter_scans(max_buf_meas=0, min_len=100):
            scans.append(scan)
            if len(scans) == 3:
                break
    finally:
        lidar.stop()
        lidar.stop_motor()
        lidar.disconnect()
    for scan in scans:
        quality, angle, distance = (np.array(v) for v in zip(*scan))
        assert 200 <= len(scan) <= 300  # ≈ 267 returns a rotation, less dropouts
        back = np.abs(angle - 180) < 3
        assert np.median(distance[back] * np.abs(np.cos(np.radians(angle[back] - 180)))) == pytest.approx(720, abs=10)


def test_pty_really_refuses_dtr(emulator):
    """Pins the fact the work-around above exists for."""
    _, path = emulator()
    with serial.Serial(path, 115200, timeout=0.2) as port:
        with pytest.raises(OSError) as info:
            port.dtr = False
        assert info.value.errno == errno.ENOTTY
