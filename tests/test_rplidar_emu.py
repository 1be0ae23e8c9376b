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
        assert np.median(
            dist[near] * np.abs(np.cos(np.radians(angle[near] - deg)))
        ) == pytest.approx(expected, abs=0.01)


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
    flat, tilted = (
        EmulatedA1(scene, seed=1, alpha_deg=0.0),
        EmulatedA1(scene, seed=1, alpha_deg=3.0),
    )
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
            if len(scans) == 4:
                break
        scans = scans[1:]  # the first is the rest of the rotation the scan started in
    finally:
        lidar.stop()
        lidar.stop_motor()
        lidar.disconnect()
    for scan in scans:
        quality, angle, distance = (np.array(v) for v in zip(*scan, strict=False))
        assert 200 <= len(scan) <= 300  # ≈ 267 returns a rotation, less dropouts
        back = np.abs(angle - 180) < 3
        assert np.median(
            distance[back] * np.abs(np.cos(np.radians(angle[back] - 180)))
        ) == pytest.approx(720, abs=10)


def test_pty_really_refuses_dtr(emulator):
    """Pins the fact the work-around above exists for."""
    _, path = emulator()
    with serial.Serial(path, 115200, timeout=0.2) as port:
        with pytest.raises(OSError) as info:
            port.dtr = False
        assert info.value.errno == errno.ENOTTY


# ----------------------------------------------------------------- what Slamtec's SDK does


def _xor(data: bytes) -> int:
    out = 0
    for b in data:
        out ^= b
    return out


def _sdk_conf(conf_type: int, mode: int | None, padded: bool) -> bytes:
    """GET_LIDAR_CONF as the SDK writes it: type u32 [+ mode u16]; the driver in the SDK's
    repository sends a 36-byte payload (type + 32 reserved), SDK 2.1.0 only what it needs."""
    payload = conf_type.to_bytes(4, "little") + (
        b"" if mode is None else mode.to_bytes(2, "little")
    )
    if padded:
        payload = payload.ljust(36, b"\0")
    head = bytes((0xA5, 0x84, len(payload))) + payload
    return head + bytes((_xor(head),))


class SdkHost:
    """The host side of Slamtec's SDK driver, as far as its bytes and checks go: it writes a
    request, then skips input up to "A5 5A", reads the 7-byte header and checks its type and
    size, then reads the body (2 s timeouts)."""

    def __init__(self, port):
        self.port = port

    def send(self, data: bytes, delay_s: float = 0.001):
        self.port.write(data)
        time.sleep(delay_s)  # _sendCommand waits 1 ms after every request

    def header(self, timeout=2.0) -> tuple[int, int, int]:
        got = bytearray()
        end = time.monotonic() + timeout
        while len(got) < 7 and time.monotonic() < end:
            b = self.port.read(1)
            if not b:
                continue
            if (len(got) == 0 and b != b"\xa5") or (len(got) == 1 and b != b"\x5a"):
                got.clear()
                continue
            got += b
        assert len(got) == 7, "the SDK would time out here"
        word = int.from_bytes(got[2:6], "little")
        return word & 0x3FFFFFFF, word >> 30, got[6]

    def answer(self, ans_type: int, min_size: int) -> bytes:
        size, mode, got_type = self.header()
        assert got_type == ans_type and size >= min_size and mode == 0
        return read_exactly(self.port, size)

    def info(self):
        self.send(bytes.fromhex("a550"))
        body = self.answer(0x04, 20)
        return body[0], body[2], body[1], body[3]  # model, major, minor, hardware

    def conf(self, conf_type: int, mode: int | None, padded: bool) -> bytes:
        """getLidarConf: the answer must echo the type and carry data (else INVALID_DATA)."""
        self.send(_sdk_conf(conf_type, mode, padded), delay_s=0.05)  # it waits 50 ms before reading
        body = self.answer(0x20, 4)
        assert int.from_bytes(body[:4], "little") == conf_type
        return body[4:]

    def check_config_support(self, padded) -> int:
        """checkSupportConfigCommands: GET_INFO, then the mode count (250 ms timeout)."""
        self.info()
        return int.from_bytes(self.conf(0x70, None, padded), "little")


@pytest.mark.parametrize("padded", [False, True], ids=["sdk-2.1.0-payload", "36-byte-payload"])
def test_official_sdk_startup_sequence_byte_for_byte(emulator, padded):
    """ultra_simple of Slamtec's SDK against an A1: connect (GET_INFO; model 0x18 is no A2, so
    no accessory-board query), GET_INFO, GET_HEALTH, setMotorSpeed() (conf 0x01), the ROS
    driver's getAllSupportedScanModes, then startScan(0, 1): the typical mode's express scan."""
    _, path = emulator("--seed", "5")
    with serial.Serial(path, 115200, timeout=0.2) as port:
        sdk = SdkHost(port)
        time.sleep(0.02)
        model, major, minor, hardware = sdk.info()  # connect → checkMotorCtrlSupport
        assert (model, major, minor, hardware) == (0x18, 1, 29, 7) and model >> 4 < 2
        assert sdk.info() == (0x18, 1, 29, 7)
        sdk.send(bytes.fromhex("a552"), delay_s=0.05)
        assert sdk.answer(0x06, 3) == b"\x00\x00\x00"  # good
        # setMotorSpeed(): the desired speed; an A1 has none (no data: the SDK moves on at once)
        assert sdk.conf(0x01, None, padded) == b""

        count = sdk.check_config_support(padded)  # getAllSupportedScanModes
        modes = []
        for i in range(count):
            us = int.from_bytes(sdk.conf(0x71, i, padded), "little") >> 8
            dist = int.from_bytes(sdk.conf(0x74, i, padded), "little") >> 8
            ans = sdk.conf(0x75, i, padded)[0]
            name = sdk.conf(0x7F, i, padded).split(b"\0")[0].decode()
            modes.append((name, us, dist, ans))
        assert modes == [("Standard", 500, 12, 0x81), ("Sensitivity", 126, 12, 0x84)]

        # startScan(0, 1) → getTypicalScanMode → startScanExpress(false, typical)
        assert sdk.check_config_support(padded) == 2
        assert sdk.check_config_support(padded) == 2
        typical = int.from_bytes(sdk.conf(0x7C, None, padded), "little")
        assert typical == 1
        sdk.send(bytes.fromhex("a525"), delay_s=0.1)  # stop(): STOP, then 100 ms
        assert sdk.check_config_support(padded) == 2
        ans_type = sdk.conf(0x75, typical, padded)[0]
        assert ans_type == 0x84
        time.sleep(0.005)
        express = bytes((0xA5, 0x82, 5, typical, 0, 0, 0, 0))
        sdk.send(express + bytes((_xor(express),)))
        size, mode, got_type = sdk.header()
        assert (size, mode, got_type) == (132, 1, ans_type)  # ultra capsules, ≥ 132 bytes each
        t0 = time.monotonic()
        data = read_for(port, 1.5)
        elapsed = time.monotonic() - t0
        port.write(bytes.fromhex("a525"))

    parser = rplidar.HostParser()
    batches = [
        e
        for e in parser.feed(rplidar.ULTRA_DESCRIPTOR + data)
        if isinstance(e, rplidar.ScanSamples)
    ]
    assert parser.dropped_bytes == 0
    angle = np.concatenate([b.angle_q6 for b in batches]) / 64.0
    dist = np.concatenate([b.distance_q2 for b in batches]) / 4000.0
    start = np.concatenate([b.start_flag for b in batches])
    # 126 µs a sample (exact rates: the sans-I/O test below; a loaded machine slows the stream)
    assert 0.5 * 7937 * elapsed < angle.size < 1.25 * 7937 * elapsed
    assert 8 <= start.sum() <= 13  # 7.5 rotations a second
    assert len(data) / elapsed < 11520  # fits 115200 baud: 132 bytes / 96 samples
    for deg, expected in ((180.0, 0.72), (90.0, 2.0), (270.0, 2.0)):
        near = (np.abs(angle - deg) < 3.0) & (dist > 0)
        assert near.sum() >= 20
        assert np.median(
            dist[near] * np.abs(np.cos(np.radians(angle[near] - deg)))
        ) == pytest.approx(expected, abs=0.01)


# ----------------------------------------------------------------- sans-I/O: firmware, timing

DEMO = load_scene("demo")


def answers(dev: EmulatedA1, req: bytes, t: float) -> list:
    return rplidar.HostParser().feed(dev.receive(req, t))


def scan_for(dev: EmulatedA1, req: bytes, t0: float, seconds: float):
    """Start a scan with `req` at t0 and collect `seconds` of it, polled every 5 ms."""
    parser = rplidar.HostParser()
    events = parser.feed(dev.receive(req, t0))
    raw = b"".join(dev.poll(t0 + k * 0.005) for k in range(1, int(seconds / 0.005) + 1))
    events += parser.feed(raw)
    batches = [e for e in events if isinstance(e, rplidar.ScanSamples)]
    return events, batches, raw, parser


@pytest.mark.parametrize("req, data_type, rate", [
    (rplidar.request(Command.SCAN), rplidar.DataType.SCAN, 2000),
    (rplidar.express_scan_request(0), rplidar.DataType.EXPRESS_SCAN, 4000),
    (rplidar.express_scan_request(1), rplidar.DataType.ULTRA_SCAN, 1e6 / 126),
])
def test_scan_modes_of_firmware_129_and_their_rates(req, data_type, rate):
    dev = EmulatedA1(DEMO, seed=2)
    events, batches, raw, parser = scan_for(dev, req, 0.3, 2.0)
    size = {0x81: 5, 0x82: 84, 0x84: 132}[data_type]
    assert events[0] == rplidar.Descriptor(size, rplidar.SendMode.MULTIPLE, data_type)
    n = sum(len(b) for b in batches)
    assert dev.samples_sent == pytest.approx(2.0 * rate, rel=0.01)
    assert n == pytest.approx(2.0 * rate, rel=0.03)  # a capsule or two still held back
    assert len(raw) / 2.0 < 11520 and parser.dropped_bytes == 0


def test_firmware_124_offers_boost_and_115_has_only_scan():
    dev = EmulatedA1(DEMO, firmware="1.24")
    assert dev.info.firmware == "1.24"
    conf = lambda t, m=None: answers(dev, rplidar.lidar_conf_request(t, m), 0.1)[1]  # noqa: E731
    assert conf(rplidar.ConfType.SCAN_MODE_COUNT).integer() == 3
    assert [conf(rplidar.ConfType.SCAN_MODE_NAME, i).text() for i in range(3)] == [
        "Standard",
        "Express",
        "Boost",
    ]
    assert conf(rplidar.ConfType.SCAN_MODE_TYPICAL).integer() == 2
    assert conf(rplidar.ConfType.SCAN_MODE_US_PER_SAMPLE, 2).q8() == 125.0
    _, batches, _, _ = scan_for(dev, rplidar.express_scan_request(2), 0.2, 1.0)
    assert sum(len(b) for b in batches) == pytest.approx(8000, rel=0.03)

    old = EmulatedA1(DEMO, firmware="1.15")
    for req in (rplidar.request(Command.GET_SAMPLERATE), rplidar.express_scan_request(0),
                rplidar.lidar_conf_request(rplidar.ConfType.SCAN_MODE_COUNT)):
        assert old.receive(req, 0.1) == b""
    assert old.unsupported_requests == 3
    assert answers(old, rplidar.request(Command.GET_INFO), 0.1)[1].firmware == "1.15"
    assert old.receive(rplidar.request(Command.SCAN), 0.2) == rplidar.SCAN_DESCRIPTOR


def test_conf_entries_an_a1_lacks_have_no_data():
    dev = EmulatedA1(DEMO)
    for req in (rplidar.lidar_conf_request(rplidar.ConfType.DESIRED_ROT_FREQ),
                rplidar.lidar_conf_request(rplidar.ConfType.SCAN_MODE_NAME, 7),  # no mode 7
                rplidar.lidar_conf_request(0x1234)):
        (_, conf) = answers(dev, req, 0.1)
        assert conf.data == b""
    assert dev.receive(rplidar.express_scan_request(7), 0.2) == b""  # no such mode: no scan
    assert dev.receive(rplidar.request(Command.GET_LIDAR_CONF, b"\x70"), 0.3) == b""  # too short
    (_, rate) = answers(dev, rplidar.request(Command.GET_SAMPLERATE), 0.4)
    assert rate == rplidar.SampleRate(500, 250)


def test_accessory_board_commands_are_ignored():
    dev = EmulatedA1(DEMO)
    assert dev.receive(rplidar.request(Command.GET_ACC_BOARD_FLAG, bytes(4)), 0.1) == b""
    assert dev.receive(rplidar.request(Command.SET_MOTOR_PWM, bytes.fromhex("9402")), 0.1) == b""
    assert dev.parser.ignored_requests == 2 and not dev.scanning


def test_stop_settles_for_1_ms_and_reset_boots_for_2_ms():
    dev = EmulatedA1(DEMO)
    dev.receive(rplidar.express_scan_request(1), 0.0)
    assert dev.poll(0.5)  # capsules
    dev.receive(rplidar.request(Command.STOP), 0.5)
    assert dev.poll(0.6) == b"" and not dev.scanning
    dev.receive(rplidar.request(Command.STOP), 1.0)
    # Asked 0.5 ms after STOP: answered once the A1 has stopped, 1 ms after it.
    assert (
        dev.receive(rplidar.request(Command.GET_HEALTH) + rplidar.request(Command.GET_INFO), 1.0005)
        == b""
    )
    assert dev.poll(1.0009) == b""
    events = rplidar.HostParser().feed(dev.poll(1.0010))
    assert isinstance(events[1], rplidar.DeviceHealth) and isinstance(events[3], rplidar.DeviceInfo)
    assert dev.lost_requests == 0

    dev.receive(rplidar.request(Command.RESET), 2.0)
    assert dev.poll(2.0015) == b""  # still booting
    assert dev.receive(rplidar.request(Command.GET_INFO), 2.0019) == b""  # lost
    assert dev.poll(2.0021) == BOOT_BANNER and dev.poll(2.1) == b""
    assert dev.receive(rplidar.request(Command.GET_INFO), 2.003).startswith(rplidar.INFO_DESCRIPTOR)
    assert dev.lost_requests == 1 and dev.stops == 3


def test_firmware_option_over_the_pty(emulator):
    _, path = emulator("--firmware", "1.24")
    with serial.Serial(path, 115200, timeout=1.0) as port:
        port.write(rplidar.request(Command.GET_INFO))
        events = rplidar.HostParser().feed(read_exactly(port, 27))
        assert events[1].firmware == "1.24"
        port.write(rplidar.express_scan_request(2))
        assert read_exactly(port, 7) == rplidar.ULTRA_DESCRIPTOR
        port.write(rplidar.request(Command.RESET))
        data = read_for(port, 0.3)
        assert data.endswith(b"Firmware Ver 1.24 - rtm, HW Ver 7\r\nModel: 18\r\n")
    bad = subprocess.run([sys.executable, "-m", "backend.sim.rplidar_emu", "--firmware", "2.0"],
                         capture_output=True, text=True, timeout=30)
    assert bad.returncode == 2 and "--firmware" in bad.stderr
