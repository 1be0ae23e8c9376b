"""The gateway side of the keyed link's limits (docs/security.md "Spacing", "Policy"): a keyed
session never puts two SECURE frames closer than SECURE_SPACING_S on the wire (the MCU opens
one at a time while the soft UART takes most of it), the longest SECURE command fits the
firmware's soft UART ring and frame buffer, and a session told to refuse unsecured robots
refuses a robot without a key with one clear line."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from backend import protocol as wire
from backend.keystore import KeyStore, generate_key
from backend.links import LinkError, open_link
from backend.security import Endpoint
from backend.session import SECURE_SPACING_S, RobotSession

SRC = Path(__file__).resolve().parents[1] / "firmware" / "mirrorscan" / "src"
BAUD = 115200


def _define(header: str, name: str) -> int:
    m = re.search(rf"#define\s+{name}\s+(\d+)", (SRC / header).read_text())
    assert m, f"{name} not in {header}"
    return int(m.group(1))


@pytest.fixture
def keyed(tmp_path):
    """A keyed session on a virtual robot that is not started: the test plays its clock and
    ticks, and records what it writes."""
    store = KeyStore(tmp_path / "keys.json")
    key = generate_key()
    store.store("r", key)
    link = open_link(f"sim://demo?key={key.hex()}", autostart=0)
    session = RobotSession(link, name="r", keys=store)
    clock = {"t": 1.0}
    written: list[tuple[float, bytes]] = []
    session.link.clock = lambda: clock["t"]
    session.link.write = lambda frame: written.append((clock["t"], frame))
    yield session, key, clock, written
    session.link.close()


def _opened(key: bytes, written) -> list:
    """What the robot makes of the frames written: (time, message) of each that opens."""
    robot = Endpoint(key, "robot")
    decoder = wire.Decoder(open_secure=robot.open)
    out = []
    for t, frame in written:
        messages = decoder.feed(frame)
        assert decoder.secured == [True] * len(messages)  # every command sealed
        out += [(t, m) for m in messages]
    assert robot.stats.rejected.total() == 0 and decoder.stats.bad_frames == 0
    return out


def test_secure_commands_are_spaced_and_none_is_lost_or_stale(keyed):
    session, key, clock, written = keyed
    cfg = wire.ScanConfig(-1000, 1000, 0, 700, 100, 20, 2, 0)
    ticks = []
    session.link.request_tick = lambda: ticks.append(clock["t"])  # a sleeping link is woken
    session.request(wire.MsgType.TELEMETRY)  # goes at once
    assert not ticks
    session.set_config(cfg)  # the same instant: waits
    assert ticks == [1.0]
    session.wire.send(wire.Drive(100, 0, wire.DriveMode.MANUAL))
    session.wire.send(wire.Drive(200, 0, wire.DriveMode.MANUAL))  # a newer setpoint replaces it
    assert len(written) == 1
    for k in range(1, 8):  # link ticks every 5 ms (the links tick at least every 10 ms)
        clock["t"] = 1.0 + 0.005 * k
        session.wire.send_spaced(clock["t"])
    session.estop(True)  # ESTOP never waits
    got = _opened(key, written)
    times = [t for t, _ in written]
    assert all(b - a >= SECURE_SPACING_S - 1e-9 for a, b in zip(times[:2], times[1:3], strict=True))
    kinds = [type(m) for _, m in got]
    assert kinds[:3] == [wire.Request, wire.ConfigSet, wire.Drive] and wire.EStop in kinds
    assert [m.speed_mm_s for _, m in got if isinstance(m, wire.Drive)] == [200]


def test_plain_sessions_are_not_held_back(tmp_path):
    session = RobotSession(open_link("sim://demo", autostart=0), name="plain")
    written = []
    session.link.write = written.append
    try:
        for _ in range(3):
            session.request(wire.MsgType.TELEMETRY)
        assert len(written) == 3
    finally:
        session.link.close()


def test_the_longest_secure_command_fits_the_soft_uart_ring_and_the_frame_buffer():
    key = generate_key()
    gw = Endpoint(key, "gateway")
    enc = wire.Encoder()
    commands = [
        wire.Drive(-500, 2000, wire.DriveMode.AUTO),
        wire.ConfigSet(255, wire.ScanConfig(-9000, 9000, -3000, 3000, 100, 200, 2, 1)),
        wire.EStop(0),
        wire.Request(wire.MsgType.TELEMETRY),
        wire.Heartbeat(2**32 - 1, 0),
    ]
    longest = max(len(enc.encode(gw.seal(m, enc.seq))) for m in commands)
    ring = _define("softuart.h", "SOFTUART_RX_RING")
    buffer = _define("wire.h", "WIRE_RX_ROBOT_BUFFER")
    # the firmware holds a frame's header and payload (not the two CRC bytes) in its buffer,
    # and while it opens one frame the next one waits whole in the soft UART's ring
    assert longest - 2 <= buffer and longest <= ring, (longest, buffer, ring)
    assert ring & (ring - 1) == 0  # the ISR wraps with a mask
    # spaced by SECURE_SPACING_S a frame is on the wire and opened (~2 ms) before the next
    on_wire_s = longest * 10 / BAUD
    assert on_wire_s + 0.002 < SECURE_SPACING_S


def test_refusing_unsecured_robots_is_one_clear_line(tmp_path):
    store = KeyStore(tmp_path / "keys.json")
    session = RobotSession(
        open_link("sim://demo", autostart=0), name="stranger", keys=store, refuse_unsecured=True
    )
    with pytest.raises(LinkError) as exc:
        session.start()
    text = str(exc.value)
    assert "\n" not in text and "refused: stranger is not paired (link not secured)" in text
    session.link.close()
    key = generate_key()
    store.store("friend", key)
    friend = RobotSession(
        open_link(f"sim://demo?key={key.hex()}&speed=max"),
        name="friend",
        keys=store,
        refuse_unsecured=True,
    )
    friend.link.stop_at = 1.0
    friend.start()
    assert friend.link.wait(timeout=30)
    friend.stop()
    assert friend.stats().link_accepted > 5


def test_the_robots_own_refusals_reach_the_session(tmp_path):
    """Counted on both sides: the keyed robot's LINK_SECURITY (its refusals of downlink frames)
    is in the session's stats next to the session's own."""
    store = KeyStore(tmp_path / "keys.json")
    key = generate_key()
    store.store("r", key)
    session = RobotSession(open_link(f"sim://demo?key={key.hex()}&speed=max"), name="r", keys=store)
    attacker = wire.Encoder()
    session.link.stop_at = 2.5
    session.start()
    for _ in range(5):  # plain DRIVEs written to the port next to the session's frames
        session.link.write(attacker.encode(wire.Drive(300, 0, wire.DriveMode.MANUAL)))
    assert session.link.wait(timeout=60)
    session.stop()
    stats = session.stats()
    assert stats.link_secured and sum(stats.link_refused.values()) == 0
    assert stats.robot_refused["unsecured"] == 5
    assert stats.robot_refused["bad_tag"] == stats.robot_refused["replayed"] == 0
