"""Every attack of issue 14 against a keyed robot, on both robots (``sim://``'s firmware model
and the real ELF on ``avr://``), through the same Link interface: forged, replayed, reordered
beyond the window, truncated, bit-flipped, wrong-key, other-robot, reflected and old-boot
frames, plain DRIVE / CONFIG_SET / ESTOP 0 — all refused (and counted in LINK_SECURITY), while
valid sealed traffic at the session's full rate is accepted. An attacker that can write to the
port but holds no key never moves the robot."""
from __future__ import annotations

import random

import pytest
from linksupport import LinkScript

from backend import protocol as wire
from backend.security import Endpoint

KEY = random.Random(1414).randbytes(32)
OTHER = random.Random(1515).randbytes(32)
EPOCH = 12
FAST, ATTACK_SPEED = 100, 400  # the gateway drives at 100 mm/s; every attack asks for 400


@pytest.fixture(params=["sim", "avr"])
def keyed_uri(request):
    opts = f"seed=1&key={KEY.hex()}&epoch={EPOCH}"
    if request.param == "sim":
        return f"sim://demo?{opts}"
    return f"avr://{request.getfixturevalue('firmware_elf')}?{opts}"


class KeyedLinkScript(LinkScript):
    """The scripted gateway (`LinkScript`) with the robot's key: decodes the uplink under it;
    `sealed(message)` is a SECURE frame of the next counter."""

    def __init__(self, uri: str):
        super().__init__(uri)
        self.end = Endpoint(KEY, "gateway", epoch=EPOCH)
        self.decoder = wire.Decoder(open_secure=self.end.open)

    def sealed(self, message) -> bytes:
        return self.encoder.encode(self.end.seal(message, self.encoder.seq))

    def run(self, duration: float, timeout: float = 240) -> KeyedLinkScript:
        super().run(duration, timeout)
        return self


def _reseal_raw(frame: bytes, mutate) -> bytes:
    """A captured SECURE frame changed by ``mutate(body) -> (body, length)`` and given a good
    CRC again (so only the AEAD can catch it)."""
    ver, typ, seq, length = frame[2:6]
    body, length = mutate(bytearray(frame[6:-2]), length)
    return wire.raw_frame(typ, seq, bytes(body), ver, length)


def _attacks(gw: KeyedLinkScript) -> list:
    """(name, make(gw) -> bytes) of every attack; each asks for ATTACK_SPEED."""
    drive = wire.Drive(ATTACK_SPEED, 0, wire.DriveMode.MANUAL)
    rnd = random.Random(3)
    captured = {}

    def capture(g):  # a valid frame the attacker records (and the gateway really sends)
        captured["frame"] = g.sealed(wire.Drive(FAST, 0, wire.DriveMode.MANUAL))
        return captured["frame"]

    def old_counter(g):  # sealed long ago, sent after 100 newer ones: beyond the window
        return captured["old"]

    def keep_old(g):
        captured["old"] = g.sealed(drive)
        g.end.next_counter += 100  # the gateway went on (those frames were lost on the way)
        return b""

    def other_key(key, epoch=EPOCH):
        def make(g):
            e = Endpoint(key, "gateway", epoch=epoch, next_counter=g.end.next_counter)
            return g.encoder.encode(e.seal(drive, g.encoder.seq))
        return make

    def reflected(g):  # what the robot sent, sent back at it
        robot = Endpoint(KEY, "robot", epoch=EPOCH, next_counter=5000)
        return g.encoder.encode(robot.seal(wire.Heartbeat(1, 0), g.encoder.seq))

    def flip(g):
        return _reseal_raw(g.sealed(drive), lambda b, n: (b[:6] + bytes([b[6] ^ 0x08]) + b[7:], n))

    def truncate(g):
        return _reseal_raw(g.sealed(drive), lambda b, n: (b[:4 + n - 1] + b[4 + n:], n - 1))

    def forged(g):
        f = wire.SecureFrame(
            wire.MsgType.DRIVE, g.end.next_counter + 7, rnd.randbytes(5), rnd.randbytes(16)
        )
        return g.encoder.encode(f)

    return [
        ("capture", capture),
        ("replayed", lambda g: captured["frame"]),
        ("keep_old", keep_old),
        ("reordered", old_counter),
        ("forged", forged),
        ("bit_flipped", flip),
        ("truncated", truncate),
        ("wrong_key", other_key(bytes(32 * [0x5A]))),
        ("other_robot", other_key(OTHER)),
        ("reflected", reflected),
        ("old_boot", other_key(KEY, EPOCH - 1)),
        ("plain_drive", lambda g: g.encoder.encode(drive)),
        (
            "plain_config",
            lambda g: g.encoder.encode(
                wire.ConfigSet(9, wire.ScanConfig(-500, 500, 0, 0, 100, 0, 0, 0))
            ),
        ),
        ("plain_release", lambda g: g.encoder.encode(wire.EStop(0))),
    ]


ATTACKS = 12  # frames the robot must refuse (capture and keep_old are not attacks)


def test_every_attack_is_refused_and_valid_traffic_accepted(keyed_uri):
    gw = KeyedLinkScript(keyed_uri)
    valid = 0
    # the session's rate: DRIVE at 10 Hz (HEARTBEAT at 5 Hz); attacks in between, >= 20 ms apart
    for k in range(30):
        t = 0.4 + 0.1 * k
        gw.at_call(t, lambda g: g.sealed(wire.Drive(FAST, 0, wire.DriveMode.MANUAL)))
        if k % 2 == 0:
            gw.at_call(t + 0.03, lambda g: g.sealed(wire.Heartbeat(int(g.link.clock() * 1000), 0)))
    valid = 30 + 15
    for i, (_name, make) in enumerate(_attacks(gw)):
        gw.at_call(0.45 + 0.2 * i + 0.02, make)
    valid += 1  # the captured frame is a real DRIVE
    gw.run(4.0)
    sec = gw.of(wire.LinkSecurity)[-1]
    refused = sec.bad_tag + sec.replayed + sec.too_old + sec.unsecured
    tel = gw.of(wire.Telemetry)
    assert sec.keyed == 1 and sec.epoch == EPOCH
    # never at 400 mm/s
    assert all(abs(t.motor_left) < 100 and abs(t.motor_right) < 100 for t in tel)
    assert any(t.motor_left > 0 for t in tel)  # the gateway's own drive worked
    assert gw.of(wire.ConfigApplied)[-1].config_id == 0  # the plain CONFIG_SET did nothing
    assert sec.replayed >= 1 and sec.too_old >= 1 and sec.unsecured == 3
    if keyed_uri.startswith("sim"):
        assert (sec.accepted, refused) == (valid, ATTACKS)
    else:  # the soft UART may corrupt a frame (a CRC error, counted in rx_bad, never acted on)
        lost = valid + ATTACKS - sec.accepted - refused
        assert refused <= ATTACKS and 0 <= lost <= 3 and (lost > 0) == (tel[-1].rx_bad > refused)
    assert gw.end.stats.rejected.total() == 0  # every uplink frame authenticated


def test_an_attacker_who_can_write_to_the_port_cannot_move_the_robot(keyed_uri):
    gw = KeyedLinkScript(keyed_uri)
    attacks = [
        make
        for name, make in _attacks(gw)
        if name not in ("capture", "replayed", "keep_old", "reordered")
    ]
    for k in range(40):
        gw.at_call(0.3 + 0.05 * k, attacks[k % len(attacks)])
    gw.run(2.8)
    tel = gw.of(wire.Telemetry)
    assert tel and all(t.motor_left == 0 and t.motor_right == 0 for t in tel)
    assert all(not t.state & wire.State.MOTORS_ENABLED for t in tel)
    sec = gw.of(wire.LinkSecurity)[-1]
    assert sec.accepted == 0 and sec.bad_tag + sec.too_old + sec.unsecured > 0


def test_an_unauthenticated_estop_stops_but_never_releases(keyed_uri):
    gw = KeyedLinkScript(keyed_uri)
    for k in range(25):
        gw.at_call(0.3 + 0.1 * k, lambda g: g.sealed(wire.Drive(FAST, 0, wire.DriveMode.MANUAL)))
    gw.at_call(1.0, lambda g: g.encoder.encode(wire.EStop(1)))        # anyone may stop it
    gw.at_call(1.52, lambda g: g.encoder.encode(wire.EStop(0)))       # nobody unkeyed may release
    gw.at_call(2.02, lambda g: g.sealed(wire.EStop(0)))               # the gateway may
    gw.run(3.0)
    timed = [(t, m) for t, m in gw.log if isinstance(m, wire.Heartbeat)]
    latched = [t for t, m in timed if m.state & wire.State.ESTOP_LATCHED]
    assert latched and 1.0 < min(latched) < 1.3 and 1.9 < max(latched) < 2.3
    tel = [(t, m) for t, m in gw.log if isinstance(m, wire.Telemetry)]
    assert any(m.motor_left > 0 for t, m in tel if t > 2.3)  # driving again after the release
