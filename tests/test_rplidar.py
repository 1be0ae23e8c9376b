"""RPLIDAR A1 protocol (backend/rplidar/): byte layouts, both parsers, resync."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from backend import rplidar as r


def samples_of(events) -> list:
    return [e for e in events if isinstance(e, r.ScanSamples)]


def joined(batches) -> dict[str, np.ndarray]:
    names = ("start_flag", "quality", "angle_q6", "distance_q2")
    if not batches:
        return {n: np.empty(0) for n in names}
    return {n: np.concatenate([getattr(b, n) for b in batches]) for n in names}


def random_scan(rng: np.random.Generator, n: int):
    start = np.zeros(n, dtype=bool)
    start[:: max(1, n // 3)] = True
    quality = rng.integers(0, 64, n)
    angle = rng.integers(0, 360 * 64, n)
    distance = rng.integers(0, 12000 * 4, n)
    return start, quality, angle, distance


def feed_all(parser, data: bytes, step: int) -> list:
    events = []
    for i in range(0, len(data), step):
        events += parser.feed(data[i : i + step])
    return events


# ----------------------------------------------------------------- known byte layouts


def test_request_layouts():
    assert r.request(r.Command.SCAN) == bytes.fromhex("a520")
    assert r.request(r.Command.STOP) == bytes.fromhex("a525")
    assert r.request(r.Command.GET_HEALTH) == bytes.fromhex("a552")
    assert r.request(r.Command.SET_MOTOR_PWM, bytes.fromhex("9402")) == bytes.fromhex(
        "a5f0029402c1"
    )
    assert r.request(r.Command.EXPRESS_SCAN, bytes(5)) == bytes.fromhex("a582050000000000" "22")
    with pytest.raises(ValueError):
        r.request(0x100)


def test_descriptor_layouts():
    assert r.SCAN_DESCRIPTOR == bytes.fromhex("a55a0500004081")
    assert r.INFO_DESCRIPTOR == bytes.fromhex("a55a1400000004")
    assert r.HEALTH_DESCRIPTOR == bytes.fromhex("a55a0300000006")
    assert r.encode_descriptor(0x3FFFFFFF, 3, 0x82) == bytes.fromhex("a55affffffff82")


def test_sample_layout():
    # start of rotation, quality 15, 90 degrees, 1000 mm
    data = r.encode_samples([True, False], [15, 63], [90 * 64, 0], [4000, 0])
    assert data == bytes.fromhex("3d012da00f" "fe01000000")


def test_body_layouts():
    info = r.DeviceInfo(0x18, 29, 1, 7, bytes(range(16)))
    assert r.encode_info(info) == bytes([0x18, 29, 1, 7]) + bytes(range(16))
    assert info.firmware == "1.29" and info.serial_hex.startswith("000102")
    assert r.encode_health(r.DeviceHealth(2, 0x8001)) == bytes.fromhex("020180")
    with pytest.raises(ValueError, match="serial"):
        r.encode_info(r.DeviceInfo(1, 1, 1, 1, b"short"))


def test_encode_samples_range_checks():
    with pytest.raises(ValueError, match="quality"):
        r.encode_samples(True, 64, 0, 0)
    with pytest.raises(ValueError, match="angle_q6"):
        r.encode_samples(True, 0, 0x8000, 0)
    with pytest.raises(ValueError, match="distance_q2"):
        r.encode_samples(True, 0, 0, -1)


# ----------------------------------------------------------------- host parser


def test_info_and_health_responses():
    info = r.DeviceInfo(0x18, 29, 1, 7, bytes(range(16, 32)))
    stream = (
        b"RP LIDAR System.\r\n"  # a boot banner is dropped
        + r.INFO_DESCRIPTOR + r.encode_info(info)
        + r.HEALTH_DESCRIPTOR + r.encode_health(r.DeviceHealth(1, 0x1234))
        + r.SAMPLERATE_DESCRIPTOR + r.encode_samplerate(r.SampleRate(508, 254))
    )
    parser = r.HostParser()
    events = feed_all(parser, stream, 3)
    assert events == [
        r.Descriptor(20, r.SendMode.SINGLE, r.DataType.INFO), info,
        r.Descriptor(3, r.SendMode.SINGLE, r.DataType.HEALTH), r.DeviceHealth(1, 0x1234),
        r.Descriptor(4, r.SendMode.SINGLE, r.DataType.SAMPLERATE), r.SampleRate(508, 254),
    ]
    assert parser.dropped_bytes == len(b"RP LIDAR System.\r\n")
    assert not parser.scanning


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 400), st.integers(1, 600), st.integers(0, 2**32 - 1))
def test_scan_round_trip_in_any_chunking(n, step, seed):
    start, quality, angle, distance = random_scan(np.random.default_rng(seed), n)
    # (the health response after the scan flushes a last sample that ends like the
    # start of a descriptor, which the parser rightly holds back)
    stream = (
        r.SCAN_DESCRIPTOR + r.encode_samples(start, quality, angle, distance)
        + r.HEALTH_DESCRIPTOR + r.encode_health(r.DeviceHealth(0))
    )
    parser = r.HostParser()
    events = feed_all(parser, stream, step)
    assert events[0] == r.Descriptor(5, r.SendMode.MULTIPLE, r.DataType.SCAN)
    assert events[-1] == r.DeviceHealth(0)
    got = joined(samples_of(events))
    assert got["start_flag"].tolist() == start.tolist()
    assert got["quality"].tolist() == quality.tolist()
    assert got["angle_q6"].tolist() == angle.tolist()
    assert got["distance_q2"].tolist() == distance.tolist()
    assert parser.dropped_bytes == 0 and parser.samples == n and not parser.scanning


def test_sample_batch_dtypes_and_units():
    stream = r.SCAN_DESCRIPTOR + r.encode_samples([True], [10], [45 * 64 + 32], [4002])
    (batch,) = samples_of(r.HostParser().feed(stream))
    assert batch.start_flag.dtype == bool and batch.quality.dtype == np.uint8
    assert batch.angle_q6.dtype == np.uint16 and batch.distance_q2.dtype == np.uint16
    assert batch.angle_deg().tolist() == [45.5] and batch.distance_mm().tolist() == [1000.5]
    assert len(batch) == 1


def test_resync_after_garbage_keeps_every_sample():
    rng = np.random.default_rng(1)
    a = r.encode_samples(*random_scan(rng, 50))
    b = r.encode_samples(*random_scan(rng, 50))
    garbage = bytes(13)  # 0x00 never passes the check: (0 ^ 0) & 1 == 0
    parser = r.HostParser()
    events = parser.feed(r.SCAN_DESCRIPTOR + a + garbage + b)
    got = joined(samples_of(events))
    expected = r.HostParser().feed(r.SCAN_DESCRIPTOR + a + b)
    assert got["angle_q6"].tolist() == joined(samples_of(expected))["angle_q6"].tolist()
    assert parser.dropped_bytes == 13


def test_lost_bytes_resync_recovers_the_stream():
    # SoftwareSerial blocking interrupts loses single bytes: the parser must find the
    # sample boundary again within a few samples.
    rng = np.random.default_rng(7)
    start, quality, angle, distance = random_scan(rng, 600)
    quality[:] = rng.integers(1, 64, 600)
    data = bytearray(r.encode_samples(start, quality, angle, distance))
    for k in (5 * 100 + 2, 5 * 300 + 4, 5 * 500 + 1):  # one byte lost inside 3 samples
        del data[k]
    parser = r.HostParser()
    got = joined(samples_of(feed_all(parser, r.SCAN_DESCRIPTOR + bytes(data), 64)))
    truth = {tuple(x) for x in zip(angle.tolist(), distance.tolist(), strict=False)}
    recovered = list(zip(got["angle_q6"].tolist(), got["distance_q2"].tolist(), strict=False))
    genuine = sum(1 for x in recovered if x in truth)
    assert genuine >= 600 - 3 - 15  # the damaged samples plus at most a few around each
    # the A1's check is weak (2 bits): a few false samples pass while misaligned
    assert len(recovered) - genuine <= 4 * 3
    assert parser.dropped_bytes > 0


def test_descriptor_bytes_inside_samples_are_samples():
    # angle word high byte 0xA5 and distance low byte 0x5A put "A5 5A" inside a sample.
    angle_q6 = (0xA5 << 8 | 0x21) >> 1
    data = r.encode_samples([False, False], [20, 20], [angle_q6, angle_q6], [0x005A, 0x005A])
    assert b"\xa5\x5a" in data
    events = r.HostParser().feed(r.SCAN_DESCRIPTOR + data)
    assert [len(b) for b in samples_of(events)] == [2]


@pytest.mark.parametrize("step", [1, 2, 3, 5, 7, 1000])
def test_new_descriptor_ends_a_scan_and_reset_forgets_it(step):
    rng = np.random.default_rng(3)
    scan = r.encode_samples(*random_scan(rng, 20))
    parser = r.HostParser()
    events = feed_all(
        parser,
        r.SCAN_DESCRIPTOR + scan + scan[:3]  # a sample cut off by STOP
        + r.HEALTH_DESCRIPTOR + r.encode_health(r.DeviceHealth(0, 0)),
        step,
    )
    assert [e for e in events if not isinstance(e, r.ScanSamples)] == [
        r.Descriptor(5, r.SendMode.MULTIPLE, r.DataType.SCAN),
        r.Descriptor(3, r.SendMode.SINGLE, r.DataType.HEALTH),
        r.DeviceHealth(0, 0),
    ]
    assert parser.samples == 20 and parser.dropped_bytes == 3 and not parser.scanning

    parser.feed(r.SCAN_DESCRIPTOR + scan[:12])
    assert parser.scanning
    parser.reset()
    banner = b"RP LIDAR System.\r\nFirmware Ver 1.29 - rtm, HW Ver 7\r\nModel: 24\r\n"
    assert parser.feed(banner) == [] and not parser.scanning


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=1500), st.integers(1, 300))
def test_host_parser_never_raises_on_garbage(data, step):
    parser = r.HostParser()
    feed_all(parser, r.SCAN_DESCRIPTOR + data, step)
    feed_all(parser, data, step)
    assert parser.dropped_bytes <= 2 * len(data)


# ----------------------------------------------------------------- device parser


def test_device_parser_requests_ignores_pwm_and_garbage():
    bad_checksum = bytes.fromhex("a5820500000000000f")
    stream = (
        b"\x00\x13"
        + r.request(r.Command.SCAN)
        + r.request(r.Command.SET_MOTOR_PWM, bytes.fromhex("9402"))
        + b"\xa5" + r.request(r.Command.GET_INFO)  # "A5 A5 50"
        + bad_checksum
        + r.request(r.Command.EXPRESS_SCAN, bytes(5))
        + r.request(r.Command.STOP)
    )
    expected = [
        r.Request(r.Command.SCAN), r.Request(r.Command.GET_INFO),
        r.Request(r.Command.EXPRESS_SCAN, bytes(5)), r.Request(r.Command.STOP),
    ]
    for step in (1, 2, 5, len(stream)):
        parser = r.DeviceParser()
        assert feed_all(parser, stream, step) == expected
        assert parser.ignored_requests == 1
        # 2 garbage + the extra A5 + the bad-checksum frame's 9 bytes
        assert parser.dropped_bytes == 2 + 1 + 9


@given(st.lists(st.sampled_from(sorted(r.A1_COMMANDS)), max_size=10), st.binary(max_size=30))
def test_device_parser_finds_requests_after_garbage(commands, garbage):
    garbage = garbage.replace(b"\xa5", b"\x00")
    stream = b"".join(
        garbage + r.request(c, bytes(5) if c & 0x80 else b"") for c in commands
    )
    got = r.DeviceParser().feed(stream)
    assert [q.cmd for q in got] == commands


# ----------------------------------------------------------------- GET_LIDAR_CONF, express


def test_conf_and_express_request_layouts():
    # What Slamtec's SDK 2.1.0 sends first to an A1 (the desired motor speed, type 0x01).
    assert r.lidar_conf_request(r.ConfType.DESIRED_ROT_FREQ) == bytes.fromhex("a584040100000024")
    assert r.lidar_conf_request(r.ConfType.SCAN_MODE_COUNT) == bytes.fromhex("a584047000000055")
    assert r.lidar_conf_request(r.ConfType.SCAN_MODE_US_PER_SAMPLE, 1) == bytes.fromhex(
        "a5840671000000010057"
    )
    padded = r.lidar_conf_request(r.ConfType.SCAN_MODE_TYPICAL, pad_to=36)
    assert padded[:7] == bytes.fromhex("a584247c000000") and len(padded) == 3 + 36 + 1
    assert r.express_scan_request(1) == bytes.fromhex("a58205010000000023")
    assert r.parse_lidar_conf_request(bytes.fromhex("7100000001002233")) == (0x71, 1)
    assert r.parse_lidar_conf_request(bytes.fromhex("7c000000")) == (0x7C, 0)
    assert r.parse_lidar_conf_request(b"\x70\x00") is None


def test_capsule_and_conf_descriptor_layouts():
    assert r.EXPRESS_DESCRIPTOR == bytes.fromhex("a55a5400004082")
    assert r.ULTRA_DESCRIPTOR == bytes.fromhex("a55a8400004084")
    assert r.encode_lidar_conf(0x70, b"\x02\x00") == bytes.fromhex("a55a0600000020700000000200")
    with pytest.raises(ValueError):
        r.encode_lidar_conf(0x7F, bytes(r.CONF_DATA_MAX + 1))


def test_conf_answers_are_events():
    stream = (
        r.encode_lidar_conf(r.ConfType.SCAN_MODE_COUNT, b"\x02\x00")
        + r.encode_lidar_conf(r.ConfType.SCAN_MODE_US_PER_SAMPLE, (126 << 8).to_bytes(4, "little"))
        + r.encode_lidar_conf(r.ConfType.SCAN_MODE_NAME, b"Sensitivity\0")
        + r.encode_lidar_conf(r.ConfType.DESIRED_ROT_FREQ)  # not supported: no data
    )
    parser = r.HostParser()
    confs = [e for e in feed_all(parser, stream, 5) if isinstance(e, r.LidarConf)]
    assert [c.conf_type for c in confs] == [0x70, 0x71, 0x7F, 0x01]
    assert confs[0].integer() == 2 and confs[1].q8() == 126.0 and confs[2].text() == "Sensitivity"
    assert confs[3].data == b"" and confs[3].integer() is None and confs[3].q8() is None
    assert parser.dropped_bytes == 0 and not parser.scanning


def test_varbitscale_code_steps():
    mm, shift = r.varbitscale_decode([0, 511, 512, 513, 1280, 1792, 3328, 4095])
    assert mm.tolist() == [0, 511, 512, 514, 2048, 4096, 16384, 16384 + 767 * 16]
    assert shift.tolist() == [0, 0, 1, 1, 2, 3, 4, 4]


@given(st.integers(0, 16000))
def test_varbitscale_encodes_to_the_nearest_step(mm):
    back, shift = r.varbitscale_decode(r.varbitscale_encode([mm]))
    assert abs(int(back[0]) - mm) <= (1 << int(shift[0])) // 2


def test_ultra_angle_compensation_grows_with_distance():
    d_m = np.array([0.3, 0.72, 1.0, 2.0, 5.0, 12.0])
    deg = r.angle_offset_deg(d_m)
    assert np.all(np.diff(deg) > 0) and 1.0 < deg[0] and deg[-1] < 8.0
    assert deg[2] == pytest.approx(6.657, abs=0.01)  # 1 m: 8° − 1.34° (k2 = 24 → 24 · 64 q16 rad)
    assert r.angle_offset_deg([0.0])[0] == pytest.approx(7.5, abs=0.01)  # no return: the mean


def _capsule(start_q6: int, body: bytes, first: bool = False) -> bytes:
    """A capsule built by hand from the documented layout (not with the module's packer)."""
    tail = ((start_q6 | (0x8000 if first else 0)).to_bytes(2, "little")) + body
    cs = 0
    for b in tail:
        cs ^= b
    return bytes((0xA0 | (cs & 0xF), 0x50 | (cs >> 4))) + tail


def test_legacy_capsule_decodes_as_documented():
    # Cabin 0: 1000 mm with dθ = 2° (q3 16: low nibble 0, high bits 1 in the distance word),
    # then no return; the next capsule starts 1° later (1/32° a sample).
    cabin = (
        (1000 << 2 | 16 >> 4).to_bytes(2, "little") + (0).to_bytes(2, "little") + bytes((16 & 0xF,))
    )
    a = _capsule(640, cabin + bytes(5 * 15), first=True)
    b = _capsule(704, bytes(80))
    c = _capsule(768, bytes(80))
    parser = r.HostParser()
    batches = samples_of(parser.feed(r.EXPRESS_DESCRIPTOR + a + b + c))
    got = joined(batches)
    assert len(got["angle_q6"]) == 64  # a and b; c waits for its successor
    assert got["angle_q6"][0] == 8 * 64  # 10° − 2°
    assert got["distance_q2"][0] == 4000 and got["quality"][0] == r.CAPSULE_QUALITY
    assert got["distance_q2"][1] == 0 and got["quality"][1] == 0
    assert got["angle_q6"][1] == 640 + 2  # 10° + 1/32°, no compensation
    assert got["angle_q6"][32] == 704  # b's first sample, 11°
    assert parser.dropped_bytes == 0


def test_ultra_capsule_decodes_as_documented():
    def word(major, p1, p2):
        return (major | (p1 & 0x3FF) << 12 | (p2 & 0x3FF) << 22).to_bytes(4, "little")

    # Cabin 0: 1000 mm (code 756, 2 mm steps), +10 steps, then the next cabin's 2000 mm − 3 steps.
    body = word(756, 10, -3) + word(1256, -512, -512) + bytes(4 * 30)
    a = _capsule(640, body)
    b = _capsule(640 + 3 * 64, bytes(128))  # 3° on: 1/32° a sample
    got = joined(samples_of(r.HostParser().feed(r.ULTRA_DESCRIPTOR + a + b)))
    assert (got["distance_q2"][:6] // 4).tolist() == [1000, 1020, 1994, 2000, 0, 0]
    expected = (
        640 * 1024 + np.arange(3) * 2048 - r.ultra_angle_offset_q16(got["distance_q2"][:3])
    ) >> 10
    assert got["angle_q6"][:3].tolist() == expected.tolist()
    assert got["angle_q6"][0] == 213  # ⌊(10° − 6.657° at 1 m) · 64⌋


def test_ultra_capsule_predictions_of_511_and_minus_512_are_no_return():
    def word(major, p1, p2):
        return (major | (p1 & 0x3FF) << 12 | (p2 & 0x3FF) << 22).to_bytes(4, "little")

    # Cabin 0: 1000 mm, both predictions invalid; cabin 1: 2000 mm (code 1256), +10 steps of
    # 2 mm, then -512 (invalid, else 1664 mm) against cabin 2's 5760 mm (code 2000, 8 mm steps).
    body = word(756, 511, 511) + word(1256, 10, -512) + word(2000, 0, 0) + bytes(4 * 29)
    a = _capsule(640, body)
    b = _capsule(640 + 3 * 64, bytes(128))
    got = joined(samples_of(r.HostParser().feed(r.ULTRA_DESCRIPTOR + a + b)))
    assert (got["distance_q2"][:6] // 4).tolist() == [1000, 0, 0, 2000, 2020, 0]


def _turret_scan(rng, n, step_deg):
    """Bearings and distances as a spinning A1 measures them: the turret turns evenly, each
    return seen at turret − its distance's compensation; distances smooth, with dropouts."""
    turret = (rng.uniform(0, 360) + step_deg * np.arange(n)) % 360
    walk = np.cumsum(rng.normal(0, 0.01, n))
    dist_m = np.clip(2.0 + walk + 1.5 * np.sin(np.arange(n) / 40), 0.3, 11.0)
    dist_m[rng.random(n) < 0.03] = 0.0
    bearing = (
        np.round((turret - r.angle_offset_deg(dist_m)) % 360 * 64).astype(np.int64) % r.Q6_TURN
    )
    return bearing, np.round(dist_m * 4000).astype(np.int64)


@settings(max_examples=30, deadline=None)
@given(st.sampled_from([r.DataType.EXPRESS_SCAN, r.DataType.ULTRA_SCAN]),
       st.integers(0, 2**32 - 1), st.integers(7, 400))
def test_capsule_round_trip_in_any_chunking(kind, seed, step):
    rng = np.random.default_rng(seed)
    n = 1200
    bearing, dist_q2 = _turret_scan(rng, n, 360 * 7.5 / 7937)
    writer = r.CapsuleWriter(kind)
    data = writer.add(bearing[:500], dist_q2[:500]) + writer.add(bearing[500:], dist_q2[500:])
    parser = r.HostParser()
    got = joined(samples_of(feed_all(parser, r.SCAN_DESCRIPTORS[kind] + data, step)))
    m = len(got["angle_q6"])
    assert m == (n // writer.n - 1) * writer.n  # all but the last capsule (waits for its successor)
    assert parser.dropped_bytes == 0 and parser.samples == m
    err = (got["angle_q6"].astype(int) - bearing[:m] + 180 * 64) % r.Q6_TURN - 180 * 64
    back = got["distance_q2"].astype(int)
    both = (back > 0) & (dist_q2[:m] > 0)
    # within 0.11°: the capsule's start angle, the per-sample increment and the distance
    # compensation are each rounded (seed 116781959, step 7 meets 7 q6 units once in 1 200)
    assert np.abs(err[both]).max() <= 7
    true = dist_q2[:m][both]
    # legacy: 1 mm; ultra: half a step of the cabin's scale (1–8 mm, ≤ d / 512 + 1 mm)
    tol_mm = 0.5 if kind == r.DataType.EXPRESS_SCAN else true / 4 / 512 + 1
    assert np.all(np.abs(back[both] - true) <= 4 * tol_mm + 2)
    assert np.all(back[dist_q2[:m] == 0] == 0)  # no return stays no return
    assert both.sum() >= 0.95 * (dist_q2[:m] > 0).sum()  # few returns lost to the format


def test_capsule_start_flags_and_first_capsule():
    rng = np.random.default_rng(4)
    bearing, dist_q2 = _turret_scan(rng, 4000, 360 * 7.5 / 4000)
    writer = r.CapsuleWriter(r.DataType.EXPRESS_SCAN)
    data = writer.add(bearing, dist_q2)
    got = joined(samples_of(r.HostParser().feed(r.EXPRESS_DESCRIPTOR + data)))
    a = got["angle_q6"].astype(int)
    wraps = np.flatnonzero(np.diff(a) < -180 * 64) + 1
    assert got["start_flag"].nonzero()[0].tolist() == wraps.tolist() and len(wraps) >= 6
    # A capsule flagged as a scan's first ends what came before: its predecessor is dropped.
    second = r.CapsuleWriter(r.DataType.EXPRESS_SCAN).add(bearing[:200], dist_q2[:200])
    parser = r.HostParser()
    n_before = len(
        joined(samples_of(parser.feed(r.EXPRESS_DESCRIPTOR + data[: 84 * 10])))["angle_q6"]
    )
    n_after = len(joined(samples_of(parser.feed(second)))["angle_q6"])
    assert n_before == 9 * 32 and n_after == 5 * 32  # 6 new capsules; the old 10th is lost


@pytest.mark.parametrize("kind", [r.DataType.EXPRESS_SCAN, r.DataType.ULTRA_SCAN])
def test_capsule_stream_resyncs_after_garbage_and_a_lost_byte(kind):
    rng = np.random.default_rng(9)
    bearing, dist_q2 = _turret_scan(rng, 3000, 0.5)
    writer = r.CapsuleWriter(kind)
    data = bytearray(writer.add(bearing, dist_q2))
    size = len(data) // writer.capsules
    clean = joined(samples_of(r.HostParser().feed(r.SCAN_DESCRIPTORS[kind] + bytes(data))))
    garbage = bytes(17)  # 0x00 never passes the 0xA sync nibble
    damaged = data[: 5 * size] + garbage + data[5 * size : 12 * size] + data[12 * size + 1 :]
    parser = r.HostParser()
    got = joined(samples_of(feed_all(parser, r.SCAN_DESCRIPTORS[kind] + bytes(damaged), 97)))
    n = writer.n
    # Capsule 4 (before the garbage) and 11, 12 (before and with the lost byte) are lost.
    assert len(got["angle_q6"]) == len(clean["angle_q6"]) - 3 * n
    assert got["angle_q6"][: 4 * n].tolist() == clean["angle_q6"][: 4 * n].tolist()
    assert got["angle_q6"][-n:].tolist() == clean["angle_q6"][-n:].tolist()
    assert parser.dropped_bytes == len(garbage) + size - 1


def test_capsule_writer_rejects_other_types():
    with pytest.raises(ValueError):
        r.CapsuleWriter(r.DataType.SCAN)


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(sorted(r.SCAN_DESCRIPTORS.values())), st.binary(max_size=2000),
       st.integers(1, 300))
def test_host_parser_never_raises_on_garbage_in_any_scan(descriptor, data, step):
    parser = r.HostParser()
    events = feed_all(parser, descriptor + data, step)
    events += feed_all(parser, r.encode_lidar_conf(0x7F, b"Boost\0") + data[:50], step)
    for batch in samples_of(events):
        assert len(batch.start_flag) == len(batch.quality) == len(batch.distance_q2) == len(batch)
        assert batch.angle_q6.max(initial=0) < r.Q6_TURN and batch.quality.max(initial=0) <= 63
    assert 0 <= parser.dropped_bytes <= len(data) + 50
    assert any(isinstance(e, r.LidarConf) and e.text() == "Boost" for e in events)


def test_a_capsule_lost_at_a_feed_boundary_takes_its_predecessor_along():
    rng = np.random.default_rng(12)
    bearing, dist_q2 = _turret_scan(rng, 32 * 12, 0.3)
    data = r.CapsuleWriter(r.DataType.EXPRESS_SCAN).add(bearing, dist_q2)
    caps = [data[i : i + 84] for i in range(0, len(data), 84)]
    parser = r.HostParser()
    first = joined(samples_of(parser.feed(r.EXPRESS_DESCRIPTOR + b"".join(caps[:5]) + bytes(100))))
    rest = joined(samples_of(parser.feed(b"".join(caps[6:]))))  # capsule 5 never came
    assert len(first["angle_q6"]) == 4 * 32  # capsule 4 waits for its successor…
    assert len(rest["angle_q6"]) == (len(caps) - 7) * 32  # …which is lost: 4 is not decoded
    err = (
        rest["angle_q6"].astype(int) - bearing[6 * 32 : 6 * 32 + len(rest["angle_q6"])] + 11520
    ) % 23040 - 11520
    assert np.abs(err[rest["distance_q2"] > 0]).max() <= 6
    assert parser.dropped_bytes == 100
