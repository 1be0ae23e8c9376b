"""Wire protocol v1 (backend/protocol.py) against docs/protocol.md and tests/vectors."""

from __future__ import annotations

import dataclasses
import json
import pathlib
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from backend import protocol as p

VECTORS = json.loads(
    (pathlib.Path(__file__).parent / "vectors" / "frames.json").read_text()
)


# ----------------------------------------------------------------- independent references


def crc_ccitt_update(crc: int, byte: int) -> int:
    """avr-libc's documented C equivalent of _crc_ccitt_update() (util/crc16.h)."""
    byte ^= crc & 0xFF
    byte ^= (byte << 4) & 0xFF
    return (((byte << 8) | (crc >> 8)) ^ (byte >> 4) ^ (byte << 3)) & 0xFFFF


def crc_reference(data: bytes, crc: int = 0xFFFF) -> int:
    for byte in data:
        crc = crc_ccitt_update(crc, byte)
    return crc


def message_from_json(d: dict):
    if d["type"] == "SecureFrame":
        return p.SecureFrame(
            d["msg_type"], d["counter"], bytes.fromhex(d["ciphertext"]), bytes.fromhex(d["tag"])
        )
    return p.message_from_dict(d)


# ----------------------------------------------------------------- message strategies


def ints(code: str):
    lo, hi = p._INT_RANGES[code]
    return st.integers(lo, hi)


def samples(max_n: int):
    return st.integers(0, max_n).flatmap(lambda n: st.binary(min_size=3 * n, max_size=3 * n))


configs = st.builds(
    p.ScanConfig, ints("h"), ints("h"), ints("h"), ints("h"), ints("H"), ints("H"),
    ints("B"), ints("B"),
)
messages = st.one_of(
    st.builds(p.Heartbeat, ints("I"), ints("B")),
    st.builds(
        p.ScanSlice, ints("H"), ints("B"), ints("B"), ints("h"), ints("h"), ints("h"),
        samples(p.SCAN_SLICE_MAX_SAMPLES),
    ),
    st.builds(
        p.PlanarScan, ints("H"), ints("B"), ints("B"), ints("h"),
        samples(p.PLANAR_SCAN_MAX_SAMPLES),
    ),
    st.builds(p.ConfigApplied, ints("B"), configs, ints("B")),
    st.builds(p.Telemetry, *(ints(c) for c in "IHHHHHHHhhB")),
    st.builds(p.Odometry, ints("I"), ints("i"), ints("i"), ints("h")),
    st.builds(p.Error, ints("B"), ints("H")),
    st.builds(p.ConfigSet, ints("B"), configs),
    st.builds(p.Drive, ints("h"), ints("h"), ints("B")),
    st.builds(p.EStop, ints("B")),
    st.builds(p.Request, ints("B")),
)


def chunked(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    edges = [0, *points, len(data)]
    return [data[a:b] for a, b in zip(edges, edges[1:], strict=False)]


def feed_chunks(decoder: p.Decoder, chunks) -> list:
    out = []
    for chunk in chunks:
        out.extend(decoder.feed(chunk))
    return out


# ----------------------------------------------------------------- CRC


def test_crc_check_value_matches_catalogue_and_vector():
    assert p.crc16_mcrf4xx(b"123456789") == 0x6F91
    check = VECTORS["crc_check"]
    assert f"{p.crc16_mcrf4xx(check['input_ascii'].encode()):04x}" == check["crc"] == "6f91"


@given(st.binary(max_size=300), st.integers(0, 0xFFFF))
def test_crc_matches_avr_libc_update_and_continues(data, seed):
    assert p.crc16_mcrf4xx(data, seed) == crc_reference(data, seed)
    half = len(data) // 2
    assert p.crc16_mcrf4xx(data[half:], p.crc16_mcrf4xx(data[:half])) == crc_reference(data)


# ----------------------------------------------------------------- layout by hand


def test_heartbeat_layout_built_by_hand():
    body = bytes([0x10, 0x01, 0x07, 0x05]) + struct.pack("<IB", 0x12345678, 0x0A)
    expected = b"MS" + body + struct.pack("<H", crc_reference(body))
    assert p.encode(p.Heartbeat(0x12345678, 0x0A), seq=7) == expected


def test_scan_slice_layout_and_sample_bits():
    # one sample: 1234 mm at +2.5 degrees (offset 20 in 1/8 degree)
    word = 1234 | (20 << 14)
    payload = struct.pack("<HBBhhh", 513, 4, 1, 1500, 1490, -640) + word.to_bytes(3, "little")
    message = p.ScanSlice(513, 4, 1, 1500, 1490, -640, word.to_bytes(3, "little"))
    frame = p.encode(message, seq=200)
    assert frame[:6] == bytes([0x4D, 0x53, 0x10, 0x10, 200, len(payload)])
    assert frame[6:-2] == payload
    assert message.distance_mm().tolist() == [1234]
    assert message.beta_q6().tolist() == [-640 + 160]
    assert len(frame) == 8 + 10 + 3


def test_fixed_payload_sizes_follow_the_doc():
    sizes = {
        p.Heartbeat: 5, p.ConfigApplied: 16, p.Telemetry: 23, p.Odometry: 14, p.Error: 3,
        p.ConfigSet: 15, p.Drive: 5, p.EStop: 1, p.Request: 1,
    }
    examples = {
        p.Heartbeat: p.Heartbeat(1), p.ConfigApplied: p.ConfigApplied(1, p.ScanConfig.DEFAULT),
        p.Telemetry: p.Telemetry(*range(11)), p.Odometry: p.Odometry(1, 2, 3, 4),
        p.Error: p.Error(1, 2), p.ConfigSet: p.ConfigSet(1, p.ScanConfig.DEFAULT),
        p.Drive: p.Drive(1, 2), p.EStop: p.EStop(1), p.Request: p.Request(0x21),
    }
    for cls, size in sizes.items():
        assert len(examples[cls].payload()) == size, cls.__name__
    assert p.CONFIG_BLOCK_LEN == 14


def test_boot_defaults():
    c = p.ScanConfig.DEFAULT
    assert (c.beta_min_cdeg, c.beta_max_cdeg) == (-2000, 2000)
    assert (c.alpha_min_cdeg, c.alpha_max_cdeg, c.alpha_step_cdeg) == (0, 2000, 100)
    assert (c.settle_ms, c.order, c.planar_every) == (20, p.ScanOrder.INTERLACED, 1)


def test_clamped_bits_name_fields_in_block_order():
    applied = p.ConfigApplied(1, p.ScanConfig.DEFAULT, clamped=0b10000101)
    assert list(applied.clamped.names()) == ["beta_min_cdeg", "alpha_min_cdeg", "planar_every"]


def test_clamped_is_one_config_field_type_from_wire_to_names():
    # bit i of the wire's mask is field i of the block, and a parsed answer carries the type
    assert [f.name for f in p.ConfigField] == list(p.ScanConfig.FIELD_NAMES)
    assert [f.value for f in p.ConfigField] == [
        1 << i for i in range(len(p.ScanConfig.FIELD_NAMES))
    ]
    (parsed,) = p.decode(p.encode(p.ConfigApplied(2, p.ScanConfig.DEFAULT, 0b01001000)))
    assert isinstance(parsed.clamped, p.ConfigField)
    assert parsed.clamped == p.ConfigField.alpha_max_cdeg | p.ConfigField.order


# ----------------------------------------------------------------- vectors


@pytest.mark.parametrize("vector", VECTORS["frames"], ids=lambda v: v["name"])
def test_frame_vectors_both_directions(vector):
    message = message_from_json(vector["message"])
    frame = bytes.fromhex(vector["hex"])
    assert p.encode(message, vector["seq"]) == frame
    header = 10 if isinstance(message, p.SecureFrame) else 6
    assert frame[3] == vector["msg_type"] and frame[5] == len(vector["payload"]) // 2
    assert frame[header : header + frame[5]].hex() == vector["payload"]
    if isinstance(message, p.SecureFrame):
        seen = []
        decoder = p.Decoder(open_secure=lambda f, aad: seen.append((f, aad)))
        assert decoder.feed(frame) == []
        assert seen[0][0] == message
        assert seen[0][1] == frame[2:10]
    else:
        decoder = p.Decoder()
        assert decoder.feed(frame) == [message]
        assert decoder.stats.frames == 1 and decoder.pending == 0


def test_vectors_cover_every_message_type_and_max_sizes():
    names = {v["message"]["type"] for v in VECTORS["frames"]}
    assert names >= {cls.__name__ for cls in p.MESSAGE_TYPES.values()} | {"SecureFrame"}
    by_name = {v["name"]: v for v in VECTORS["frames"]}
    assert len(bytes.fromhex(by_name["scan_slice_max"]["hex"])) == 8 + 10 + 3 * 81
    assert len(bytes.fromhex(by_name["planar_scan_max"]["hex"])) == 8 + 255


@pytest.mark.parametrize("vector", VECTORS["streams"], ids=lambda v: v["name"])
@pytest.mark.parametrize("chunk", [None, 1, 7])
def test_stream_vectors(vector, chunk):
    data = bytes.fromhex(vector["hex"])
    decoder = p.Decoder()
    step = chunk or len(data)
    got = feed_chunks(decoder, [data[i : i + step] for i in range(0, len(data), step)])
    assert got == [message_from_json(m) for m in vector["messages"]]
    assert [(m.TYPE, m.payload().hex()) for m in got] == [
        (q["msg_type"], q["payload"]) for q in vector["payloads"]
    ]
    stats = dataclasses.asdict(decoder.stats) | {"pending": decoder.pending}
    assert stats == vector["stats"]


def test_vectors_file_is_up_to_date():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "make_vectors", pathlib.Path(__file__).parent / "vectors" / "make_vectors.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.build() == VECTORS


# ----------------------------------------------------------------- round trips


@given(messages, st.integers(0, 255))
def test_round_trip_every_type(message, seq):
    frame = p.encode(message, seq)
    assert p.decode(frame) == [message]
    assert frame[4] == seq


@given(st.lists(messages, max_size=20))
def test_encoder_counts_seq_and_decoder_sees_no_loss(batch):
    encoder = p.Encoder(seq=250)
    decoder = p.Decoder()
    stream = b"".join(encoder.encode(m) for m in batch)
    assert decoder.feed(stream) == batch
    assert encoder.seq == (250 + len(batch)) % 256
    assert decoder.stats.lost_frames == 0


def test_messages_are_hashable_and_frozen():
    m = p.ScanSlice.from_samples(1, 2, 0, 100, 101, [0, 80], [500, 600])
    assert hash(m) == hash(p.decode(p.encode(m))[0])
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.rotation = 5


# ----------------------------------------------------------------- samples


@given(
    st.lists(st.tuples(st.integers(0, p.DISTANCE_MAX_MM), st.integers(0, p.OFFSET_MAX_Q3)),
             max_size=90)
)
def test_pack_unpack_samples(pairs):
    distance = np.array([d for d, _ in pairs], dtype=np.int64)
    offset = np.array([o for _, o in pairs], dtype=np.int64)
    packed = p.pack_samples(distance, offset)
    assert len(packed) == 3 * len(pairs)
    d, o = p.unpack_samples(packed)
    assert d.dtype == np.uint16 and o.dtype == np.uint16
    assert d.tolist() == distance.tolist() and o.tolist() == offset.tolist()


_SAMPLES = st.lists(st.tuples(st.integers(0, p.DISTANCE_MAX_MM), st.integers(0, p.OFFSET_MAX_Q3)),
                    max_size=83)


@given(_SAMPLES, st.integers(-11520, 11520))
def test_unpack_returns_is_the_absolute_beta_of_the_samples_with_a_return(pairs, start):
    packed = p.pack_samples([d for d, _ in pairs], [o for _, o in pairs])
    beta_q6, distance_mm = p.unpack_returns(packed, start)
    hits = [(start + 8 * o, d) for d, o in pairs if d > 0]
    assert beta_q6.dtype == np.int32 and distance_mm.dtype == np.uint32
    assert list(zip(beta_q6.tolist(), distance_mm.tolist(), strict=True)) == hits


@given(st.lists(st.tuples(_SAMPLES, st.integers(-11520, 11520)), min_size=1, max_size=6))
def test_unpack_chunks_is_unpack_returns_of_each_chunk_in_order(chunks):
    messages = [
        (p.pack_samples([d for d, _ in s], [o for _, o in s]), start) for s, start in chunks
    ]
    beta_q6, distance_mm, kept = p.unpack_chunks(messages)
    each = [p.unpack_returns(samples, start) for samples, start in messages]
    assert kept == [b.size for b, _ in each]
    assert beta_q6.tolist() == [v for b, _ in each for v in b.tolist()]
    assert distance_mm.tolist() == [v for _, d in each for v in d.tolist()]


def test_from_samples_rounds_to_eighth_degree_and_keeps_first_beta():
    beta = np.array([-1283, -1270, -1190, 5000])
    s = p.ScanSlice.from_samples(9, 1, 0, 500, 498, beta, [10, 20, 30, 12000])
    assert s.beta_start_q6 == -1283
    assert np.all(np.abs(s.beta_q6() - beta) <= 4)
    assert s.beta_q6().dtype == np.int32
    assert s.distance_mm().tolist() == [10, 20, 30, 12000]
    planar = p.PlanarScan.from_samples(3, 1, 1, [100, 164], [7, 8])
    assert planar.beta_q6().tolist() == [100, 164] and planar.n_samples == 2


def test_from_samples_limits():
    span_ok = [0, 127 * 64 + 56]  # 127.875 degrees
    assert p.ScanSlice.from_samples(0, 0, 0, 0, 0, span_ok, [1, 1]).n_samples == 2
    with pytest.raises(ValueError, match="span"):
        p.ScanSlice.from_samples(0, 0, 0, 0, 0, [0, 128 * 64], [1, 1])
    with pytest.raises(ValueError, match="at most 81"):
        p.ScanSlice.from_samples(0, 0, 0, 0, 0, np.arange(82) * 8, np.ones(82))
    assert p.PlanarScan.from_samples(0, 0, 0, np.arange(83) * 8, np.ones(83)).n_samples == 83
    with pytest.raises(ValueError, match="at most 83"):
        p.PlanarScan.from_samples(0, 0, 0, np.arange(84) * 8, np.ones(84))
    with pytest.raises(ValueError, match="distance"):
        p.ScanSlice.from_samples(0, 0, 0, 0, 0, [0], [16384])
    with pytest.raises(ValueError, match="below"):
        p.ScanSlice.from_samples(0, 0, 0, 0, 0, [0, -64], [1, 1])


# ----------------------------------------------------------------- encode range checks


@pytest.mark.parametrize(
    "message, field",
    [
        (p.Heartbeat(-1), "time_ms"),
        (p.Heartbeat(0, 256), "state"),
        (p.Drive(40000, 0), "speed_mm_s"),
        (p.Odometry(0, 2**31, 0, 0), "x_mm"),
        (p.ConfigSet(1, dataclasses.replace(p.ScanConfig.DEFAULT, settle_ms=-5)), "settle_ms"),
        (p.ConfigApplied(1, p.ScanConfig.DEFAULT, 300), "clamped"),
        (p.ScanSlice(0, 0, 0, 0, 0, 0, b"\x00\x00"), "samples"),
        (p.ScanSlice(0, 0, 0, 0, 0, 0, bytes(3 * 82)), "samples"),
        (p.PlanarScan(0, 0, 0, 40000, b""), "beta_start_q6"),
        (p.EStop(1.5), "engage"),
        (p.SecureFrame(p.MsgType.DRIVE, 1, b"", b"short"), "tag"),
    ],
)
def test_encode_rejects_out_of_range_fields(message, field):
    with pytest.raises(ValueError, match=field):
        p.encode(message)


def test_encode_rejects_bad_seq_and_non_messages():
    with pytest.raises(ValueError, match="seq"):
        p.encode(p.EStop(1), seq=256)
    with pytest.raises(ValueError, match="not a protocol message"):
        p.encode(p.ScanConfig.DEFAULT)


# ----------------------------------------------------------------- robustness (properties)

garbage = st.one_of(
    st.binary(max_size=40),
    st.binary(max_size=10).map(lambda b: b"MS" + b),  # false starts
    st.binary(max_size=5).map(lambda b: b"M" + b),
)


@st.composite
def damaged(draw, frame: bytes) -> bytes:
    """A frame truncated or with one bit flipped (either way it must not decode)."""
    if draw(st.booleans()):
        return frame[: draw(st.integers(0, len(frame) - 1))]
    bit = draw(st.integers(0, 8 * len(frame) - 1))
    out = bytearray(frame)
    out[bit // 8] ^= 1 << (bit % 8)
    return bytes(out)


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_garbage_damage_and_chunking_never_lose_intact_frames(data):
    batch = data.draw(st.lists(messages, min_size=1, max_size=12))
    encoder = p.Encoder(seq=data.draw(st.integers(0, 255)))
    stream = bytearray()
    intact, intact_bytes, damaged_count = [], 0, 0
    for message in batch:
        stream += data.draw(garbage)
        frame = encoder.encode(message)
        if data.draw(st.integers(0, 4)) == 0:
            stream += data.draw(damaged(frame))
            damaged_count += 1
        else:
            stream += frame
            intact.append(message)
            intact_bytes += len(frame)
    cuts = data.draw(st.lists(st.integers(0, len(stream)), max_size=12))
    decoder = p.Decoder()
    got = feed_chunks(decoder, chunked(bytes(stream), cuts))
    # Pending bytes are a frame start still waiting for its end: flush them with garbage.
    got += decoder.feed(b"\x00" * p.MAX_FRAME_LEN)

    assert got == intact
    s = decoder.stats
    assert s.frames == len(intact)
    assert s.bytes == len(stream) + p.MAX_FRAME_LEN
    # every byte is in a good frame, discarded, or the dropped 'M' of a bad frame
    assert s.bytes == intact_bytes + s.discarded_bytes + s.bad_frames + decoder.pending
    assert decoder.pending < p.HEADER_LEN
    if damaged_count and intact:
        assert s.discarded_bytes + s.bad_frames > 0
    # damaged frames still used up their seq: a gap counts as lost (damage at the ends
    # of the stream is invisible to the receiver)
    assert s.lost_frames <= damaged_count


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=2000), st.lists(st.integers(0, 2000), max_size=20))
def test_random_bytes_never_raise_and_buffer_stays_bounded(stream, cuts):
    decoder = p.Decoder()
    for chunk in chunked(stream, cuts):
        decoder.feed(chunk)
        assert decoder.pending < p.MAX_FRAME_LEN
    assert decoder.stats.bytes == len(stream)


def test_lost_frames_count_seq_gaps_with_wraparound():
    decoder = p.Decoder()
    for seq in (254, 255, 2, 3, 3):
        decoder.feed(p.encode(p.Heartbeat(seq), seq))
    # 255 -> 2 skips 0 and 1; 3 -> 3 is a repeat, i.e. 255 frames missed
    assert decoder.stats.lost_frames == 2 + 255
    assert decoder.stats.frames == 5


def test_unknown_type_and_bad_length_are_skipped_whole():
    unknown = p.raw_frame(0x30, 0, b"\x01\x02")
    short = p.raw_frame(p.MsgType.TELEMETRY, 1, bytes(22))
    ragged = p.raw_frame(p.MsgType.SCAN_SLICE, 2, bytes(11))
    tail = p.encode(p.EStop(1), 3)
    decoder = p.Decoder()
    assert decoder.feed(unknown + short + ragged + tail) == [p.EStop(1)]
    s = decoder.stats
    assert (s.unknown_frames, s.bad_frames, s.discarded_bytes, s.lost_frames) == (1, 2, 0, 0)


def test_reserved_flag_and_wrong_version_are_bad_frames():
    good = p.encode(p.Request(0x21))
    for ver_flags in (0x12, 0x14, 0x18, 0x00, 0x20):
        bad = p.raw_frame(p.MsgType.REQUEST, 0, b"\x21", ver_flags=ver_flags)
        decoder = p.Decoder()
        assert decoder.feed(bad + good) == [p.Request(0x21)]
        assert decoder.stats.bad_frames == 1


# ----------------------------------------------------------------- secure framing


def test_secure_frame_layout_and_overhead():
    ciphertext, tag = b"\x01\x02\x03\x04\x05", bytes(range(100, 116))
    frame = p.encode(p.SecureFrame(p.MsgType.DRIVE, 0x01020304, ciphertext, tag), seq=9)
    assert len(frame) == p.SECURE_OVERHEAD + 5 == 33
    assert frame[2] == 0x11 and frame[3] == 0x41 and frame[4] == 9 and frame[5] == 5
    assert frame[6:10] == bytes([4, 3, 2, 1])
    assert frame[10:15] == ciphertext and frame[15:31] == tag
    assert int.from_bytes(frame[-2:], "little") == crc_reference(frame[2:-2])
    assert p.secure_aad(p.MsgType.DRIVE, 9, 5, 0x01020304) == frame[2:10]


def test_secure_frames_without_hook_are_counted_not_yielded():
    secure = p.encode(p.SecureFrame(p.MsgType.ESTOP, 1, b"\x01", bytes(16)), 0)
    decoder = p.Decoder()
    assert decoder.feed(secure + p.encode(p.EStop(0), 1)) == [p.EStop(0)]
    assert decoder.stats.secure_frames_unverified == 1
    assert decoder.stats.frames == 1 and decoder.stats.lost_frames == 0


def test_secure_hook_opens_rejects_and_survives_exceptions():
    # A toy "cipher": XOR with 0x5A, tag = 16 copies of the counter's low byte.
    def seal(message, counter, seq):
        plain = message.payload()
        return p.SecureFrame(message.TYPE, counter, bytes(b ^ 0x5A for b in plain),
                             bytes([counter & 0xFF]) * 16)

    def open_secure(frame, aad):
        if frame.tag != bytes([frame.counter & 0xFF]) * 16:
            return None
        if frame.counter == 99:
            raise RuntimeError("hook bug")
        assert aad == p.secure_aad(frame.msg_type, aad[2], len(frame.ciphertext), frame.counter)
        return bytes(b ^ 0x5A for b in frame.ciphertext)

    good = p.encode(seal(p.Drive(120, -40, 2), 7, 0), 0)
    forged = p.encode(p.SecureFrame(p.MsgType.DRIVE, 8, bytes(5), bytes(16)), 1)
    crashing = p.encode(seal(p.EStop(1), 99, 2), 2)
    wrong_len = p.encode(p.SecureFrame(p.MsgType.ESTOP, 3, b"\x00\x00", b"\x03" * 16), 3)
    decoder = p.Decoder(open_secure=open_secure)
    assert decoder.feed(good + forged + crashing + wrong_len) == [p.Drive(120, -40, 2)]
    s = decoder.stats
    assert (s.frames, s.secure_frames_rejected, s.bad_frames) == (1, 2, 1)


def test_message_dict_round_trip():
    for message in (
        p.ConfigApplied(4, p.ScanConfig.DEFAULT, 3),
        p.PlanarScan.from_samples(1, 0, 1, [10, 20], [30, 40]),
    ):
        assert p.message_from_dict(json.loads(json.dumps(p.message_to_dict(message)))) == message
    with pytest.raises(ValueError, match="unknown message type"):
        p.message_from_dict({"type": "Nope"})
