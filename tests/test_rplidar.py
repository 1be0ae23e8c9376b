"""RPLIDAR A1 protocol (backend/rplidar.py): byte layouts, both parsers, resync."""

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
    truth = {tuple(x) for x in zip(angle.tolist(), distance.tolist())}
    recovered = list(zip(got["angle_q6"].tolist(), got["distance_q2"].tolist()))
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
