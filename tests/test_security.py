"""backend/security.py: the nonce scheme, the replay window and every attack the link must
refuse, on frames that go through the real framing (protocol.Encoder / Decoder)."""
from __future__ import annotations

import random
import struct

import pytest
from cryptography.hazmat.primitives.ciphers.aead import ChaCha20Poly1305
from hypothesis import given, settings
from hypothesis import strategies as st

from backend import protocol as wire
from backend import security as sec


def keys(seed: int, n: int = 1) -> list[bytes]:
    rng = random.Random(seed)
    return [rng.randbytes(32) for _ in range(n)]


class Wire:
    """One direction of a link: the sender's Endpoint + Encoder, the receiver's Endpoint +
    Decoder. ``send`` gives the bytes; ``deliver`` feeds bytes and returns the messages."""

    def __init__(self, sender: sec.Endpoint, receiver: sec.Endpoint):
        self.sender, self.receiver = sender, receiver
        self.enc = wire.Encoder()
        self.dec = wire.Decoder(open_secure=receiver.open)

    def send(self, message) -> bytes:
        return self.enc.encode(self.sender.seal(message, self.enc.seq))

    def deliver(self, data: bytes) -> list:
        return self.dec.feed(data)


def pair(key: bytes, epoch: int = 7, *, others=()):
    robot = sec.Endpoint(key, "robot", epoch=epoch)
    gateway = sec.Endpoint(key, "gateway", epoch=epoch, next_counter=1000, others=others)
    return robot, gateway


def reframe(frame: bytes, *, body: bytes | None = None, length: int | None = None) -> bytes:
    """The frame with its secure body (counter + payload + tag) or len replaced and a good
    CRC: what an attacker who can write to the link produces."""
    ver_flags, msg_type, seq, old_len = frame[2:6]
    if body is None:
        body = frame[6:-2]
    return wire.raw_frame(msg_type, seq, body, ver_flags, old_len if length is None else length)


DRIVE = wire.Drive(300, -200, wire.DriveMode.MANUAL)


def test_a_downlink_frame_is_rfc8439_with_the_documented_nonce_and_aad():
    key = keys(1)[0]
    robot, gateway = pair(key, epoch=0x01020304)
    frame = wire.Encoder(seq=9).encode(gateway.seal(DRIVE, 9))
    assert frame[2] == 0x11 and frame[5] == 5 and len(frame) == 5 + wire.SECURE_OVERHEAD
    counter = struct.unpack_from("<I", frame, 6)[0]
    assert counter == 1000
    # an independent decryption with the nonce and AAD as docs/security.md writes them
    nonce = bytes([0x02, 0, 0, 0]) + struct.pack("<II", 0x01020304, 1000)
    aad = frame[2:10]
    plain = ChaCha20Poly1305(key).decrypt(nonce, frame[10:-2], aad)
    assert plain == DRIVE.payload()
    assert frame[10:15] != DRIVE.payload()                  # encrypted on the wire


def test_an_uplink_frame_is_authenticated_with_its_payload_in_the_clear():
    key = keys(2)[0]
    robot, gateway = pair(key, epoch=5000)
    hb = wire.Heartbeat(1234, wire.State.SWEEPING)
    frame = wire.Encoder().encode(robot.seal(hb, 0))
    counter = struct.unpack_from("<I", frame, 6)[0]
    assert counter == ((5000 % 4096) << 20) | 0
    assert frame[10:15] == hb.payload()                     # readable, not encrypted
    nonce = bytes([0x01, 0, 0, 0]) + struct.pack("<II", 5000, counter)
    ChaCha20Poly1305(key).decrypt(nonce, frame[15:31], frame[2:10] + hb.payload())  # no raise


def test_valid_traffic_is_accepted_both_ways_and_in_order():
    robot, gateway = pair(keys(3)[0])
    down, up = Wire(gateway, robot), Wire(robot, gateway)
    got_down = [m for i in range(300) for m in down.deliver(down.send(wire.Drive(i, 0)))]
    got_up = [m for i in range(300) for m in up.deliver(up.send(wire.Heartbeat(i, 0)))]
    assert [m.speed_mm_s for m in got_down] == list(range(300))
    assert [m.time_ms for m in got_up] == list(range(300))
    assert robot.stats.accepted == gateway.stats.accepted == 300
    assert not robot.stats.rejected and not gateway.stats.rejected


def test_reordering_inside_the_window_is_accepted_once_beyond_it_refused():
    robot, gateway = pair(keys(4)[0])
    down = Wire(gateway, robot)
    frames = [down.send(wire.Drive(i, 0)) for i in range(100)]
    assert down.deliver(frames[80])                          # counter 1080 first
    assert down.deliver(frames[20])                          # 60 behind: inside 64
    assert not down.deliver(frames[20])                      # again: replay
    assert not down.deliver(frames[10])                      # 70 behind: beyond the window
    assert robot.stats.rejected == {"replayed": 1, "too_old": 1}


def attacks_on_downlink(seed: int):
    """(name, bytes an attacker sends, the reason the robot must give) for every attack."""
    key, other_key, wrong_key = keys(seed, 3)
    robot, gateway = pair(key, epoch=40, others=(other_key,))
    down, up = Wire(gateway, robot), Wire(robot, gateway)
    rng = random.Random(seed)
    # some genuine traffic first, recorded by the attacker
    recorded = [down.send(wire.Drive(100, 0)) for _ in range(80)]
    for f in recorded:
        assert down.deliver(f)
    last = recorded[-1]
    ct_off = 10
    cases = []
    forged_body = struct.pack("<I", 5000) + rng.randbytes(5) + rng.randbytes(16)
    cases.append(("forged", reframe(last, body=forged_body), "bad_tag"))
    fresh = down.send(wire.Drive(500, 0))                    # never delivered as such
    flipped = bytearray(fresh[6:-2])
    flipped[ct_off - 6 + 1] ^= 0x04
    cases.append(("bit-flipped", reframe(fresh, body=bytes(flipped)), "bad_tag"))
    body = fresh[6:-2]
    cases.append(("truncated", reframe(fresh, body=body[:4] + body[5:], length=4), "bad_tag"))
    cases.append(("replayed", recorded[-3], "replayed"))
    cases.append(("reordered beyond the window", recorded[0], "too_old"))
    attacker = sec.Endpoint(wrong_key, "gateway", epoch=40, next_counter=99_999)
    cases.append(("wrong key", wire.encode(attacker.seal(DRIVE, 0)), "bad_tag"))
    # a frame made for another robot (its own gateway link, same epoch and counters)
    other_gw = sec.Endpoint(other_key, "gateway", epoch=40, next_counter=77_777)
    cases.append(("other robot", wire.encode(other_gw.seal(DRIVE, 0)), "bad_tag"))
    # the robot's own uplink heartbeat sent back to it: decodes as a frame for it
    reflected = up.send(wire.Heartbeat(1, 0))
    cases.append(("reflected", reflected, "reflected"))
    # a command sealed for the robot's previous boot (epoch 39), never delivered then
    old = sec.Endpoint(key, "gateway", epoch=39, next_counter=50_000)
    cases.append(("old boot", wire.encode(old.seal(DRIVE, 0)), "old_epoch"))
    return robot, down, cases


@pytest.mark.parametrize("seed", range(5))
def test_every_downlink_attack_is_refused_and_counted_by_reason(seed):
    robot, down, cases = attacks_on_downlink(seed)
    before = robot.stats.accepted
    for name, data, reason in cases:
        counts = dict(robot.stats.rejected)
        got = down.deliver(data)
        assert got == [], name
        diff = {
            k: v - counts.get(k, 0)
            for k, v in robot.stats.rejected.items()
            if v != counts.get(k, 0)
        }
        assert diff == {reason: 1}, (name, diff)
    assert robot.stats.accepted == before
    # and the link still works afterwards
    assert down.deliver(down.send(wire.Drive(1, 0)))


def test_uplink_attacks_are_refused_by_the_gateway_by_reason():
    key, other_key = keys(6, 2)
    robot, gateway = pair(key, epoch=10, others=(other_key,))
    up = Wire(robot, gateway)
    recorded = [up.send(wire.Telemetry(*([0] * 11))) for _ in range(70)]
    for f in recorded:
        assert up.deliver(f)
    other_robot = sec.Endpoint(other_key, "robot", epoch=10)
    down = Wire(gateway, robot)
    cases = [
        ("replayed", recorded[-2], "replayed"),
        ("beyond the window", recorded[0], "too_old"),
        ("other robot", wire.encode(other_robot.seal(wire.Heartbeat(0, 0), 0)), "other_robot"),
        ("reflected", down.send(wire.Heartbeat(0, 0)), "reflected"),
    ]
    # a frame of the robot's previous epoch, captured then, played now
    prev = sec.Endpoint(key, "robot", epoch=9)
    cases.append(("old boot", wire.encode(prev.seal(wire.Heartbeat(0, 0), 0)), "old_epoch"))
    tampered = bytearray(up.send(wire.Heartbeat(5, 0)))
    tampered[11] ^= 1                                        # the clear payload
    cases.append(("bit-flipped", reframe(bytes(tampered)), "bad_tag"))
    for name, data, reason in cases:
        n = gateway.stats.rejected[reason]
        assert up.deliver(data) == [], name
        assert gateway.stats.rejected[reason] == n + 1, name


def test_the_gateway_follows_a_reboot_and_then_refuses_the_old_boot():
    key = keys(7)[0]
    robot, gateway = pair(key, epoch=100)
    up = Wire(robot, gateway)
    old = [up.send(wire.Heartbeat(i, 0)) for i in range(5)]
    for f in old:
        assert up.deliver(f)
    rebooted = sec.Endpoint(key, "robot", epoch=101)         # counter back at frame 0
    up2 = Wire(rebooted, gateway)
    assert up2.deliver(up2.send(wire.Heartbeat(99, 0)))
    assert gateway.epoch == 101
    assert up.deliver(old[-1]) == []
    assert gateway.stats.rejected["old_epoch"] == 1
    # commands now carry the new epoch, which the rebooted robot accepts
    down = Wire(gateway, rebooted)
    assert down.deliver(down.send(DRIVE))


@settings(max_examples=300, deadline=None)
@given(
    known=st.integers(0, 2**32 - 5000), ahead=st.integers(0, 4095), frame=st.integers(0, 2**20 - 1)
)
def test_the_uplink_epoch_is_rebuilt_from_its_low_bits(known, ahead, frame):
    epoch = known + ahead
    assert sec.epoch_from_counter(sec.uplink_counter(epoch, frame), known) == epoch


def test_nonces_never_repeat_across_epochs_directions_and_counters():
    seen = set()
    for epoch in range(0, 3 * 4096, 97):                      # epochs wrap the 12 low bits
        for frame in (0, 1, 2**20 - 1):
            seen.add(sec.nonce(sec.UPLINK, epoch, sec.uplink_counter(epoch, frame)))
        for counter in (0, 1, 2**32 - 1):
            seen.add(sec.nonce(sec.DOWNLINK, epoch, counter))
    assert len(seen) == len(range(0, 3 * 4096, 97)) * 6


def test_the_uplink_refuses_to_run_past_its_epoch():
    robot = sec.Endpoint(keys(8)[0], "robot", epoch=1, next_counter=sec.FRAMES_PER_EPOCH - 1)
    robot.seal(wire.Heartbeat(0, 0), 0)
    with pytest.raises(OverflowError):
        robot.seal(wire.Heartbeat(0, 0), 1)


def test_replay_window_bookkeeping():
    w = sec.ReplayWindow(size=8)
    assert w.check(0) is None
    for c in (5, 3, 12):
        w.accept(c)
    assert w.check(12) == "replayed" and w.check(5) == "replayed"
    assert w.check(6) is None and w.check(11) is None
    assert w.check(4) == "too_old" and w.check(3) == "too_old"   # 12 - 4 = 8 >= 8
    w.accept(100)
    assert w.check(12) == "too_old" and w.check(99) is None


def test_bad_keys_and_roles_are_refused_with_a_clear_message():
    with pytest.raises(ValueError, match="32 bytes"):
        sec.Endpoint(b"short", "robot")
    with pytest.raises(ValueError, match="role"):
        sec.Endpoint(bytes(32), "attacker")
