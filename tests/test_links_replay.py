"""Capture format (backend.recording) and replay:// — round trip, damage reported where it is."""

import pytest
from linksupport import CollectingSink

from backend.links import LinkError, LinkState, open_link
from backend.recording import RX, TX, CaptureError, CaptureReader, CaptureWriter, read_capture

_CHUNK = 11 + 4  # a chunk's bytes besides its data


def write_sample(path):
    chunks = [(RX, 0.01, b"\x4d\x53abc"), (TX, 0.012, b"cmd"), (RX, 0.05, bytes(range(200))),
              (RX, 0.05, b"same time"), (RX, 1.25, b"late")]
    with CaptureWriter(path, meta={"uri": "sim://demo"}) as w:
        for c in chunks:
            w.write(*c)
    return chunks


def test_round_trip(tmp_path):
    path = tmp_path / "c.bin"
    chunks = write_sample(path)
    with CaptureReader(path) as r:
        assert r.meta == {"uri": "sim://demo"}
        got = [(c.direction, c.t, c.data) for c in r]
    assert got == chunks
    assert [c.data for c in read_capture(path, RX)] == [c[2] for c in chunks if c[0] == RX]


def test_long_write_is_split_and_rejoined(tmp_path):
    path = tmp_path / "big.bin"
    blob = bytes(range(256)) * 700  # 179 200 bytes > one chunk
    with CaptureWriter(path) as w:
        w.write(RX, 2.0, blob)
    parts = read_capture(path)
    assert len(parts) == 3 and b"".join(p.data for p in parts) == blob


def test_truncated_file_reports_offset_when_strict(tmp_path):
    path = tmp_path / "c.bin"
    write_sample(path)
    raw = path.read_bytes()
    path.write_bytes(raw[:-3])
    reader = CaptureReader(path, strict=True)
    seen = []
    with pytest.raises(CaptureError) as err:
        for c in reader:
            seen.append(c.data)
    assert len(seen) == 4  # everything before the damage came out
    msg = str(err.value)
    assert "truncated" in msg and "damaged at byte" in msg and "\n" not in msg


def test_a_truncated_last_chunk_is_skipped_and_counted(tmp_path):
    path = tmp_path / "c.bin"
    write_sample(path)
    raw = path.read_bytes()
    path.write_bytes(raw[:-3])
    with CaptureReader(path) as reader:
        got = [c.data for c in reader]
    assert got == [c[2] for c in write_sample(tmp_path / "again.bin")][:4]
    last = _CHUNK + len(b"late")
    assert reader.skipped_bytes == last - 3 and reader.damaged_regions == 1
    (damage,) = reader.damage
    assert damage.offset == len(raw) - last and damage.length == last - 3
    assert damage.what == f"truncated chunk ({len(b'late') + 4 - 3} of {len(b'late') + 4} bytes)"


def test_bit_flip_is_found_by_checksum(tmp_path):
    path = tmp_path / "c.bin"
    write_sample(path)
    raw = bytearray(path.read_bytes())
    header = 8 + 4 + len(b'{"uri": "sim://demo"}')
    first_chunk = 11 + 5 + 4
    raw[header + first_chunk + 11 + 1] ^= 0x10  # inside the second chunk's data
    path.write_bytes(bytes(raw))
    with pytest.raises(CaptureError) as err:
        read_capture(path)  # strict: all or nothing
    assert f"damaged at byte {header + first_chunk}: checksum mismatch" in str(err.value)
    with CaptureReader(path) as reader:  # by default: skip the chunk, go on with the next
        got = [(c.direction, c.t, c.data) for c in reader]
    chunks = write_sample(tmp_path / "again.bin")
    assert got == chunks[:1] + chunks[2:]
    assert reader.skipped_bytes == _CHUNK + len(b"cmd")
    assert reader.damage[0].text(path) == (
        f"{path}: damaged at byte {header + first_chunk}: checksum mismatch "
        f"({_CHUNK + 3} bytes skipped)"
    )


def test_not_a_capture(tmp_path):
    path = tmp_path / "scene.json"
    path.write_text("{}")
    with pytest.raises(CaptureError, match="not a mirrorscan capture"):
        CaptureReader(path)
    with pytest.raises(CaptureError, match="cannot read capture"):
        CaptureReader(tmp_path / "missing.bin")


def test_replay_link_delivers_received_bytes_at_recorded_times(tmp_path):
    path = tmp_path / "c.bin"
    chunks = write_sample(path)
    link = open_link(f"replay://{path}?speed=max")
    assert link.clock() == pytest.approx(0.01)
    sink = CollectingSink()
    link.start(sink)
    assert link.wait(5.0)
    link.close()
    assert sink.chunks == [(t, d) for direction, t, d in chunks if direction == RX]
    assert sink.ticks == sorted(sink.ticks) and sink.ticks[-1] >= 1.25
    gaps = [b - a for a, b in zip(sink.ticks, sink.ticks[1:], strict=False)]
    assert max(gaps) <= 0.0100001
    assert [s for s, _ in sink.states] == [
        LinkState.CONNECTING,
        LinkState.CONNECTED,
        LinkState.CLOSED,
    ]
    assert sink.states[-1][1] == "end of capture"


def test_replay_of_damaged_capture_reports_lost_and_goes_on(tmp_path):
    path = tmp_path / "c.bin"
    chunks = write_sample(path)
    raw = bytearray(path.read_bytes())
    at = raw.index(b"same time")
    raw[at] ^= 0x01  # the fourth chunk is damaged; "late" after it is good
    path.write_bytes(bytes(raw))
    link = open_link(f"replay://{path}?speed=0")
    sink = CollectingSink()
    link.start(sink)
    assert link.wait(5.0)
    assert bytes(sink.data) == b"".join(
        d for direction, _, d in chunks if direction == RX and d != b"same time"
    )
    lost = [d for s, d in sink.states if s is LinkState.LOST]
    skipped = _CHUNK + len(b"same time")
    assert (
        len(lost) == 1
        and "checksum mismatch" in lost[0]
        and f"({skipped} bytes skipped)" in lost[0]
    )
    assert [s for s, _ in sink.states] == [
        LinkState.CONNECTING,
        LinkState.CONNECTED,
        LinkState.LOST,
        LinkState.CONNECTED,
        LinkState.CLOSED,
    ]
    assert sink.states[-1][1] == f"end of capture ({skipped} damaged bytes skipped)"
    assert link.skipped_bytes == skipped
    assert link.damage_summary() == (
        f"{path} is damaged: skipped {skipped} bytes in 1 place (first at byte "
        f"{at - 11}: checksum mismatch); the rest was replayed"
    )


def test_replay_stop_at(tmp_path):
    path = tmp_path / "c.bin"
    write_sample(path)
    link = open_link(f"replay://{path}", speed="max")
    link.stop_at = link.clock() + 0.5
    sink = CollectingSink()
    link.start(sink)
    assert link.wait(5.0)
    assert b"late" not in sink.data and sink.states[-1][1] == "end time reached"


@pytest.mark.parametrize(
    "uri,what",
    [
        ("replay://", "no capture file"),
        ("replay:///nonexistent.bin", "cannot read"),
        ("replay:///etc/hostname", "not a mirrorscan capture"),
    ],
)
def test_bad_replay_uris(uri, what):
    with pytest.raises(LinkError, match=what):
        open_link(uri)


def test_writer_stops_cleanly_when_the_disk_fails():
    writer = CaptureWriter("/dev/full")  # every write: ENOSPC, once the buffer is flushed
    results = [writer.write(RX, i * 0.01, bytes(1000)) for i in range(100)]
    assert results[0] is True and results[-1] is False
    assert "No space left on device" in writer.error and "\n" not in writer.error
    writer.close()
