"""rplidar:// against the A1 emulator over real ptys: 3D and 2D, config, stall restart, loss."""
import math
import os
import threading
import time

import numpy as np
import pytest
import serial

from backend import protocol as wire
from backend import rplidar
from backend.links import LinkError, LinkState, open_link
from backend.sim import load_scene

DEMO = load_scene("demo")


class Sink:
    def __init__(self):
        self.decoder = wire.Decoder()
        self.messages = []
        self.states = []
        self.lock = threading.Lock()

    def on_bytes(self, data, t):
        with self.lock:
            self.messages += self.decoder.feed(data)

    def on_tick(self, t):
        pass

    def on_link_state(self, state, detail):
        self.states.append((state, detail))

    def of(self, cls):
        with self.lock:
            return [m for m in self.messages if isinstance(m, cls)]

    def wait_for(self, predicate, timeout=5.0):
        return wait_for(predicate, timeout)


def wait_for(predicate, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.02)
    return False


@pytest.fixture
def links():
    opened = []
    yield opened
    for link in opened:
        link.close()


def start_link(links, uri):
    link = open_link(uri)
    links.append(link)
    sink = Sink()
    link.start(sink)
    return link, sink


def box_distance(p, box):
    """Distance from points (N, 3) to an oriented box (0 inside)."""
    c, s = math.cos(-box.yaw), math.sin(-box.yaw)
    rel = p[:, :2] - np.asarray(box.center)
    local = np.stack((c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1]), axis=1)
    half = np.asarray(box.size) / 2
    dxy = np.maximum(np.abs(local) - half, 0)
    zc, zh = (box.z[0] + box.z[1]) / 2, (box.z[1] - box.z[0]) / 2
    dz = np.maximum(np.abs(p[:, 2] - zc) - zh, 0)
    return np.sqrt((dxy ** 2).sum(1) + dz ** 2)


def scene_distance(p):
    d = np.min([box_distance(p, b) for b in DEMO.obstacles], axis=0)
    return np.minimum(d, np.abs(p[:, 2]))  # the floor


def to_world(p):
    x0, y0, h = DEMO.robot.start
    return p.astype(float) + np.array([x0, y0, 0.0])


def test_3d_slices_at_the_fixed_angle_match_the_demo_scene(emulator, links):
    _, path = emulator("--alpha", "4", "--seed", "1")
    link, sink = start_link(links, f"rplidar://{path}?alpha=4")
    assert link.mount is None  # the rig is the user's to configure
    assert sink.wait_for(lambda: len(sink.of(wire.ScanSlice)) >= 16)
    assert sink.states[-1][0] is LinkState.CONNECTED
    slices = sink.of(wire.ScanSlice)
    assert all(s.alpha_cmd_cdeg == s.alpha_meas_cdeg == 400 and s.step == 0 for s in slices)
    mount = DEMO.mount
    pts, ranges = [], []
    for s in slices:
        d = s.distance_mm() / 1000.0
        ok = d > 0
        pts.append(
            mount.points_from_samples(math.radians(4.0), np.radians(s.beta_q6()[ok] / 64), d[ok])
        )
        ranges.append(d[ok])
    p = to_world(np.concatenate(pts))
    assert len(p) > 150 and p[:, 2].max() > 0.4  # the fan rises 8°
    # every point on a surface of the scene within 3 σ of the A1 model's range noise
    # (σ = 0.5 % of range: 3 cm at the east wall, 6 m away)
    near = scene_distance(p) < np.maximum(0.03, 0.015 * np.concatenate(ranges))
    assert near.mean() > 0.98
    # And the planar rest of the rotation at z = 0.15.
    chunks = sink.of(wire.PlanarScan)
    q = np.concatenate(
        [
            mount.planar_from_samples(np.radians(c.beta_q6() / 64), c.distance_mm() / 1000.0)[
                c.distance_mm() > 0
            ]
            for c in chunks
        ]
    )
    q = to_world(q)
    assert np.allclose(q[:, 2], 0.15) and (scene_distance(q) < 0.03).mean() > 0.97
    assert sink.decoder.stats.bad_frames == 0 and sink.decoder.stats.lost_frames == 0


@pytest.mark.parametrize("mode, scan, per_turn", [
    ("", "Sensitivity", (1000, 1100)),  # the default: the typical mode, 126 µs a sample
    ("express", "Express", (500, 560)),
    ("standard", "Standard", (240, 290)),
])
def test_2d_mode_sends_only_planar_scans_and_answers_config(emulator, links, mode, scan, per_turn):
    _, path = emulator()
    link, sink = start_link(links, f"rplidar://{path}" + (f"?mode={mode}" if mode else ""))
    connected = link.clock()
    assert link.scan_mode.name == scan and not link.fallback
    assert sink.wait_for(lambda: len({c.rotation for c in sink.of(wire.PlanarScan)}) >= 4)
    assert sink.of(wire.ScanSlice) == []
    rotation = sorted({c.rotation for c in sink.of(wire.PlanarScan)})[2]
    beta = (
        np.concatenate([c.beta_q6() for c in sink.of(wire.PlanarScan) if c.rotation == rotation])
        / 64
    )
    assert per_turn[0] <= beta.size <= per_turn[1] and np.abs(beta).min() < 1.5  # the whole turn
    before, t0 = link.lidar_stats().samples, link.clock()
    # a whole rate window
    assert sink.wait_for(lambda: link.clock() > max(t0, connected + 0.3) + 2.0)
    stats, t1 = link.lidar_stats(), link.clock()
    assert stats.mode == scan and stats.firmware == "1.29" and stats.dropped_bytes == 0
    decoded = (stats.samples - before) / (t1 - t0)
    # The rate shown is what was decoded; the emulator's own rates are checked sans-I/O (a
    # loaded machine slows its real-time stream, not what this link reports of it).
    assert stats.samples_per_s == pytest.approx(decoded, rel=0.2)
    assert 0.3 * stats.nominal_samples_per_s < decoded < 1.2 * stats.nominal_samples_per_s
    assert f"{scan} scan" in sink.states[-1][1]  # the connected line names the scan
    link.write(wire.encode(wire.ConfigSet(9, wire.ScanConfig(-1000, 1000, 0, 2000, 100, 20, 2, 1))))
    assert sink.wait_for(lambda: any(m.config_id == 9 for m in sink.of(wire.ConfigApplied)))
    applied = [m for m in sink.of(wire.ConfigApplied) if m.config_id == 9][0]
    assert (applied.config.alpha_min_cdeg, applied.config.alpha_max_cdeg) == (0, 0)
    assert "alpha_max_cdeg" in applied.clamped.names()
    assert sink.wait_for(
        lambda: sink.of(wire.Telemetry) and sink.of(wire.Telemetry)[-1].rotations >= 3
    )
    assert sink.of(wire.Heartbeat)


@pytest.mark.parametrize("firmware, mode, scan, fallback", [
    ("1.24", "", "Boost", ""),
    ("1.24", "express", "Express", ""),
    ("1.15", "", "Standard", "firmware 1.15 has no express scan"),
    ("1.15", "boost", "Standard", "firmware 1.15 has no express scan"),
])
def test_older_firmware(emulator, links, firmware, mode, scan, fallback):
    _, path = emulator("--firmware", firmware)
    link, sink = start_link(links, f"rplidar://{path}" + (f"?mode={mode}" if mode else ""))
    assert (link.scan_mode.name, link.fallback) == (scan, fallback)
    assert link.device.firmware == firmware
    assert sink.wait_for(lambda: len({c.rotation for c in sink.of(wire.PlanarScan)}) >= 3)
    if fallback:
        assert fallback in sink.states[-1][1]
    assert link.scan_mode.samples_per_s == pytest.approx(
        {"Boost": 8000, "Express": 4000, "Standard": 2000}[scan]
    )


def test_session_stats_carry_the_lidar_scan(emulator, links):
    from backend.session import RobotSession

    _, path = emulator()
    session = RobotSession(open_link(f"rplidar://{path}"))
    links.append(session.link)
    session.start()
    assert wait_for(lambda: session.stats().lidar_samples_per_s > 3000, timeout=8)
    stats = session.stats()
    # (the rate itself is checked in the 2D test above, over a whole window)
    assert stats.lidar_mode == session.link.lidar_stats().mode == "Sensitivity"
    assert stats.lidar_samples_per_s < 2 * session.link.scan_mode.samples_per_s
    assert RobotSession(open_link("sim://demo")).stats().lidar_mode == ""  # a robot: none


def test_stalled_scan_is_restarted(emulator, links):
    _, path = emulator()
    link, sink = start_link(links, f"rplidar://{path}")
    assert sink.wait_for(lambda: len(sink.of(wire.PlanarScan)) > 5)
    # Another writer on the same tty stops the A1 behind the link's back.
    with serial.Serial(path, 115200, timeout=0.1) as other:
        other.write(rplidar.request(rplidar.Command.STOP))
    stopped_at = len(sink.of(wire.PlanarScan))
    assert sink.wait_for(
        lambda: any(e.code == wire.ErrorCode.LIDAR_TIMEOUT for e in sink.of(wire.Error)), timeout=4
    )
    assert sink.wait_for(lambda: len(sink.of(wire.PlanarScan)) > stopped_at + 10, timeout=4)
    assert sink.wait_for(lambda: sink.of(wire.Telemetry)[-1].lidar_resyncs >= 1, timeout=2)


def test_vanished_port_is_lost_then_reconnected(emulator, links, tmp_path):
    proc, path = emulator()
    alias = tmp_path / "a1"
    os.symlink(path, alias)  # a stable name, as udev gives a USB adapter
    link, sink = start_link(links, f"rplidar://{alias}")
    assert sink.wait_for(lambda: len(sink.of(wire.PlanarScan)) > 3)
    proc.terminate()
    proc.wait(5)
    assert sink.wait_for(lambda: any(s is LinkState.LOST for s, _ in sink.states))
    lost = [d for s, d in sink.states if s is LinkState.LOST][0]
    assert str(alias) in lost and "\n" not in lost
    _, new_path = emulator("--seed", "4")
    os.unlink(alias)
    os.symlink(new_path, alias)
    assert sink.wait_for(
        lambda: sink.states[-1][0] is LinkState.CONNECTED and "reconnected" in sink.states[-1][1],
        timeout=8,
    )
    before = len(sink.of(wire.PlanarScan))
    assert sink.wait_for(lambda: len(sink.of(wire.PlanarScan)) > before + 5)


@pytest.mark.parametrize("uri, message", [
    ("rplidar://", "no serial port"),
    ("rplidar:///dev/ttyUSB0?alpha=abc", "bad alpha 'abc'"),
    ("rplidar:///dev/ttyUSB0?alpha=90", "bad alpha '90'"),
    ("rplidar:///dev/ttyUSB0?baud=fast", "bad baud rate"),
    ("rplidar:///dev/ttyUSB0?mode=turbo", "bad mode 'turbo'"),
])
def test_bad_uris(uri, message):
    with pytest.raises(LinkError, match=message):
        open_link(uri)


def test_missing_port_and_silent_port(tmp_path, links):
    link = open_link(f"rplidar://{tmp_path}/nothing")
    with pytest.raises(LinkError, match="does not exist"):
        link.start(Sink())
    # A pty nobody answers on: GET_HEALTH times out with a clear line.
    master, slave = os.openpty()
    try:
        link = open_link(f"rplidar://{os.ttyname(slave)}")
        with pytest.raises(LinkError, match="no answer to GET_HEALTH"):
            link.start(Sink())
    finally:
        os.close(master)
        os.close(slave)
