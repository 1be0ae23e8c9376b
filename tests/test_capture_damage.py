"""Damaged captures: skipped chunk by chunk, the rest recovered, the skipped bytes reported
(stderr, report, exit 3); the rig in a capture's header checked (one line, exit 2)."""

import json
import math
import random
import re
import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from linksupport import CollectingSink

from app.main import main
from backend import protocol as p
from backend.geometry import Mount
from backend.links import LinkError, open_link
from backend.recording import MAGIC, RX, TX, CaptureReader, CaptureWriter
from backend.session import RobotSession

OVERHEAD = 15  # a chunk's bytes besides its data


# -- a capture made of chunks of whole frames, and what damage does to it ----------------------

def _frames(rng: random.Random, enc: p.Encoder, n: int) -> bytes:
    out = []
    for _ in range(n):
        if rng.random() < 0.3:
            out.append(
                enc.encode(p.Odometry(rng.randrange(1 << 32), rng.randrange(-999, 999), 0, 0))
            )
        else:  # random sample bytes: a chunk's data is full of 'R' and 'T' look-alikes
            samples = rng.randbytes(3 * rng.randrange(1, 60))
            out.append(enc.encode(p.ScanSlice(0, 0, 0, 0, 0, 0, samples)))
    return b"".join(out)


def _write_capture(path, seed: int, n_chunks: int):
    """A capture whose chunks each hold whole frames; returns (chunks, file bytes, data start)."""
    rng = random.Random(seed)
    enc = p.Encoder()
    chunks, t = [], 0.0
    with CaptureWriter(path, {"uri": "test", "mount": {"mirror_offset": 0.05}}) as w:
        for _ in range(n_chunks):
            t += rng.choice([0.0, 0.001, 0.01, 0.5])
            direction = RX if rng.random() < 0.85 else TX
            data = _frames(rng, enc, rng.randrange(1, 4))
            w.write(direction, t, data)
            chunks.append((direction, t, data))
    raw = path.read_bytes()
    start = len(raw) - sum(OVERHEAD + len(d) for _, _, d in chunks)
    return chunks, raw, start


def _spans(chunks, start):
    spans, at = [], start
    for _, _, data in chunks:
        spans.append((at, at + OVERHEAD + len(data)))
        at += OVERHEAD + len(data)
    return spans


damage_ops = st.tuples(
    # bit flips
    st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 7)), max_size=5),
    st.sampled_from(["none", "truncate", "insert", "delete"]),
    st.floats(0, 1, exclude_max=True),
    st.floats(0, 1, exclude_max=True),  # where, how much
    # the garbage
    st.binary(min_size=1, max_size=400),
)


def _damage(raw: bytes, start: int, spans, ops):
    """The damaged file and the indices of the chunks the damage touched."""
    flips, kind, where, size, garbage = ops
    body = len(raw) - start
    out = bytearray(raw)
    touched = set()
    for pos, bit in flips:
        out[start + int(pos * body)] ^= 1 << bit
    for q in {start + int(pos * body) for pos, _ in flips}:
        if out[q] != raw[q]:  # (two flips of one bit undo each other)
            touched |= {i for i, (s, e) in enumerate(spans) if s <= q < e}
    q = start + int(where * body)
    if kind == "truncate":
        out = out[:q]
        touched |= {i for i, (s, e) in enumerate(spans) if e > q}
    elif kind == "insert":
        out[q:q] = garbage
        touched |= {i for i, (s, e) in enumerate(spans) if s < q < e}
    elif kind == "delete":
        q2 = min(len(raw), q + 1 + int(size * 300))
        del out[q:q2]
        touched |= {i for i, (s, e) in enumerate(spans) if s < q2 and e > q}
    return bytes(out), touched


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 10_000), damage_ops)
def test_damage_anywhere_after_the_header_skips_only_the_chunks_it_touched(
    tmp_path_factory, seed, ops
):
    path = tmp_path_factory.mktemp("cap") / "c.bin"
    chunks, raw, start = _write_capture(path, seed, n_chunks=30)
    damaged, touched = _damage(raw, start, _spans(chunks, start), ops)
    path.write_bytes(damaged)
    with CaptureReader(path) as reader:  # never raises
        got = [(c.direction, c.t, c.data) for c in reader]
    assert got == [c for i, c in enumerate(chunks) if i not in touched]
    # every byte after the header is in a chunk replayed or in the count of those skipped
    assert len(damaged) - start == sum(OVERHEAD + len(d) for _, _, d in got) + reader.skipped_bytes
    if touched and ops[1] in ("none", "insert"):  # a damaged chunk is still in the file: skipped
        assert reader.skipped_bytes > 0
    # (a cut at a chunk boundary leaves a shorter capture, nothing to skip)
    assert sum(d.length for d in reader.damage) == reader.skipped_bytes
    assert all("\n" not in d.text(path) for d in reader.damage)


@pytest.mark.parametrize("seed", range(8))
def test_a_replay_recovers_every_frame_of_the_undamaged_chunks(tmp_path, seed):
    path = tmp_path / "c.bin"
    chunks, raw, start = _write_capture(path, seed, n_chunks=60)
    rng = random.Random(seed)
    ops = ([(rng.random(), rng.randrange(8)) for _ in range(rng.randrange(1, 4))],
           rng.choice(["none", "insert", "delete"]), rng.random(), rng.random(),
           rng.randbytes(rng.randrange(1, 200)))
    damaged, touched = _damage(raw, start, _spans(chunks, start), ops)
    path.write_bytes(damaged)
    link = open_link(f"replay://{path}", speed="max")
    sink = CollectingSink()
    link.start(sink)
    assert link.wait(10)
    link.close()
    intact = b"".join(
        d for i, (direction, _, d) in enumerate(chunks) if direction == RX and i not in touched
    )
    assert p.decode(bytes(sink.data)) == p.decode(intact)
    assert len(p.decode(intact)) > 50 and touched
    # a deletion shrinks them
    assert link.skipped_bytes >= sum(OVERHEAD + len(chunks[i][2]) for i in touched) - 400


# -- the command line: a damaged replay says so and exits 3 -------------------------------------

@pytest.fixture(scope="module")
def sim_capture(tmp_path_factory):
    """2 s of the demo robot, captured by a real session."""
    path = tmp_path_factory.mktemp("sim") / "demo.bin"
    session = RobotSession(open_link("sim://demo", seed=3, speed="max"))
    session.start_capture(path)
    session.link.stop_at = 2.0
    session.start()
    assert session.link.wait(20)
    session.stop()
    return path


def _replay(tmp_path, capture, capsys):
    report = tmp_path / "r.json"
    code = main(
        [
            "--headless",
            "--link",
            f"replay://{capture}",
            "--speed",
            "max",
            "--duration",
            "100",
            "--report",
            str(report),
        ]
    )
    err = capsys.readouterr().err
    return code, (json.loads(report.read_text()) if report.exists() else None), err


def test_an_intact_replay_exits_0_with_nothing_skipped(tmp_path, sim_capture, capsys):
    code, report, err = _replay(tmp_path, sim_capture, capsys)
    assert code == 0 and report["capture_skipped_bytes"] == 0 and "damaged" not in err


def test_a_damaged_replay_finishes_reports_the_skipped_bytes_and_exits_3(
    tmp_path, sim_capture, capsys
):
    code, clean, _ = _replay(tmp_path, sim_capture, capsys)
    raw = bytearray(sim_capture.read_bytes())
    damaged = tmp_path / "damaged.bin"
    middle = len(raw) // 2
    raw[middle] ^= 0x40  # one flipped bit in the middle: before this change, half the capture lost
    damaged.write_bytes(bytes(raw))
    code, report, err = _replay(tmp_path, damaged, capsys)
    assert code == 3
    skipped = report["capture_skipped_bytes"]
    assert 0 < skipped < 3000  # one chunk, not the rest of the file
    lines = [line for line in err.splitlines() if "damaged" in line]
    assert len(lines) == 1 and re.fullmatch(
        rf"mirrorscan: {re.escape(str(damaged))} is damaged: skipped {skipped} bytes in 1 place "
        rf"\(first at byte (\d+): checksum mismatch\); the rest was replayed", lines[0])
    assert middle - 3000 < int(re.search(r"byte (\d+)", lines[0]).group(1)) <= middle
    assert clean["frames"] - 40 < report["frames"] < clean["frames"]  # the frames of one chunk
    assert report["duration_s"] == clean["duration_s"]  # replayed to the end


# -- the rig in the header ------------------------------------------------------------------------

def _capture_with_meta(path, meta):
    """A capture with this header metadata (JSON written as is) and one good chunk."""
    meta_bytes = json.dumps(meta).encode()
    body = struct.pack("<cdH", b"R", 0.0, 3) + b"abc"
    path.write_bytes(struct.pack("<8sHH", MAGIC, 1, len(meta_bytes)) + meta_bytes
                     + body + struct.pack("<I", zlib.crc32(body)))
    return path


@pytest.mark.parametrize(
    "mount, message",
    [
        (
            {"mirror_offset": 1e300},
            r"mount\.mirror_offset: 1e\+300 out of range \(expected > 0\.0 and <= 1\.0\)",
        ),
        ({"mirror_offset": 0}, r"mount\.mirror_offset: 0 out of range"),
        ({"height": float("nan")}, r"mount\.height: expected a number"),
        ({"x": 1e9}, r"mount\.x: 1000000000\.0 out of range \(expected within -5\.0…5\.0\)"),
        ({"yaw": 100.0}, r"mount\.yaw: 100\.0 out of range"),
        ({"mirror_half_width_deg": 85}, r"mount\.mirror_half_width_deg: 85 out of range"),
        ({"upside_down": "no"}, r"mount\.upside_down: expected true or false"),
        ({"mirror_offset": "0.05"}, r"mount\.mirror_offset: expected a number"),
        ({"tilt": 3}, r"mount\.tilt: unknown field"),
        ("upright", r"mount: expected an object"),
        (None, r"mount: expected an object"),
    ],
)
def test_a_bad_rig_in_the_header_is_one_line_never_the_default(tmp_path, mount, message):
    path = _capture_with_meta(tmp_path / "c.bin", {"uri": "sim://demo", "mount": mount})
    with pytest.raises(
        LinkError, match=rf"^unusable rig in capture: {path} header: {message}"
    ) as err:
        open_link(f"replay://{path}")
    assert "\n" not in str(err.value)


def test_the_command_line_refuses_a_bad_rig_with_exit_2(tmp_path, capsys):
    path = _capture_with_meta(tmp_path / "c.bin", {"mount": {"mirror_offset": 1e300}})
    code = main(["--headless", "--link", f"replay://{path}", "--duration", "1", "--speed", "max"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("mirrorscan: unusable rig in capture:")


def test_a_sessions_rig_comes_back_and_no_rig_means_the_users(tmp_path):
    mount = Mount(
        mirror_offset=0.07,
        mirror_half_width_deg=30,
        height=0.3,
        upside_down=True,
        yaw=-0.5,
        x=0.1,
        y=-0.2,
    )
    session = RobotSession(open_link("sim://demo", speed="max"), mount=mount)
    session.start_capture(tmp_path / "s.bin")
    session.stop_capture()
    assert open_link(f"replay://{tmp_path / 's.bin'}").mount == mount
    assert (
        open_link(f"replay://{_capture_with_meta(tmp_path / 'n.bin', {'uri': 'x'})}").mount is None
    )


@settings(max_examples=100, deadline=None)
@given(st.floats(1e-3, 1.0), st.floats(0, 80), st.floats(1e-3, 5.0), st.booleans(),
       st.floats(-2 * math.pi, 2 * math.pi), st.floats(-5, 5), st.floats(-5, 5))
def test_every_rig_the_check_accepts_gives_finite_points(
    offset, half_width, height, upside_down, yaw, x, y
):
    from backend.sim.scene import mount_from_fields

    mount = mount_from_fields(
        {
            "mirror_offset": offset,
            "mirror_half_width_deg": half_width,
            "height": height,
            "upside_down": upside_down,
            "yaw": yaw,
            "x": x,
            "y": y,
        },
        "t",
    )
    beta = np.linspace(-math.radians(half_width), math.radians(half_width), 50, dtype=np.float32)
    distance = np.linspace(0.15, 12.0, 50, dtype=np.float32)  # the A1's range
    for alpha in (-0.5, 0.0, 0.5):
        assert np.isfinite(mount.points_from_samples(alpha, beta, distance)).all()
    assert np.isfinite(mount.planar_from_samples(beta, distance)).all()
