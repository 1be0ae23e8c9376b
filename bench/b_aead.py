"""The keyed link's cost in the gateway (docs/security.md): frames/s one core opens and seals
with ChaCha20-Poly1305 (pyca `cryptography`), against the same work unsecured, in the same run.

Uplink: the virtual robot's stream (demo scene, default config) decoded by `protocol.Decoder`
three ways — plain (baseline); as a keyed firmware sends it (state, telemetry, config answers
and errors authenticated, scan slices and planar chunks plain: the default); and with every
frame authenticated (the firmware's SECURE_SCANS option). The keyed streams are the plain
one's messages sealed by a robot `Endpoint`; each repeat opens them with a fresh gateway
`Endpoint` (its replay window starts empty) in 4096-byte reads, as a serial link delivers.

Downlink: encoding DRIVE frames, plain vs sealed (encrypted and authenticated), as the
session sends commands.

Baseline for the speed: one robot sends ~55 frames/s and the session ~25 commands/s; the
ratios say how much of one core's frame rate the keyed link keeps (goal: the default uplink
keeps ≥ 50 % of the unsecured decode rate, and one core opens ≥ 100 robots' uplink).
"""

from __future__ import annotations

from .measure import Context, NotAvailable, paired
from .streams import capture

READ_SIZE = 4096
KEY = bytes(range(32))


def _feed(decoder, stream: bytes) -> list:
    out = []
    for i in range(0, len(stream), READ_SIZE):
        out += decoder.feed(stream[i : i + READ_SIZE])
    return out


def run(ctx: Context) -> None:
    try:
        from backend import protocol as p
        from backend.security import Endpoint
    except ImportError as exc:
        raise NotAvailable(f"backend.security: {exc}") from None
    r = ctx.result
    seconds = ctx.pick(10.0, 30.0)
    plain, source = capture(seconds)
    repeats = ctx.pick(5, 9)
    messages = p.Decoder().feed(plain)
    robot_fps = len(messages) / seconds  # one robot's uplink frames/s (~55 in the demo)
    scans = (p.ScanSlice, p.PlanarScan)

    def sealed_stream(authenticate_scans: bool) -> bytes:
        robot, enc, out = Endpoint(KEY, "robot", epoch=5), p.Encoder(), []
        for m in messages:
            if isinstance(m, scans) and not authenticate_scans:
                out.append(enc.encode(m))
            else:
                out.append(enc.encode(robot.seal(m, enc.seq)))
        return b"".join(out)

    keyed, all_keyed = sealed_stream(False), sealed_stream(True)
    n_small = sum(1 for m in messages if not isinstance(m, scans))
    r.note(
        f"stream: {source}: {len(messages)} frames ({n_small} state/telemetry/config), "
        f"{len(plain)} B plain, {len(keyed)} B keyed, {len(all_keyed)} B all authenticated"
    )

    def opener(stream: bytes):
        def go():
            gw = Endpoint(KEY, "gateway", epoch=5)
            got = _feed(p.Decoder(open_secure=gw.open), stream)
            assert len(got) == len(messages) and gw.stats.rejected.total() == 0
            return got

        return go

    def plain_decode():
        return _feed(p.Decoder(), plain)

    for name, stream in (("keyed", keyed), ("all_authenticated", all_keyed)):
        base_s, keyed_s = paired(plain_decode, opener(stream), repeats)
        r.metric(
            f"uplink_plain_frames_per_s ({name} run)",
            [len(messages) / s for s in base_s],
            "frames/s",
        )
        r.metric(f"uplink_{name}_frames_per_s", [len(messages) / s for s in keyed_s], "frames/s")
        ratio = r.metric(
            f"uplink_{name}_rate_vs_plain",
            [b / k for b, k in zip(base_s, keyed_s, strict=True)],
            "×",
        )
        robots = r.metric(
            f"uplink_{name}_robots_per_core",
            [len(messages) / s / robot_fps for s in keyed_s],
            "robots",
        )
        if name == "keyed":
            r.goal(
                "default keyed uplink keeps ≥ 50 % of the plain decode rate",
                ratio.median,
                0.5,
                True,
                "×",
            )
            r.goal("one core opens ≥ 100 robots' keyed uplink", robots.median, 100, True, "robots")

    drive = p.Drive(150, -300, p.DriveMode.MANUAL)
    n_cmd = 2000

    def plain_commands():
        enc = p.Encoder()
        for _ in range(n_cmd):
            enc.encode(drive)

    def sealed_commands():
        gw, enc = Endpoint(KEY, "gateway"), p.Encoder()
        for _ in range(n_cmd):
            enc.encode(gw.seal(drive, enc.seq))

    base_s, sealed_s = paired(plain_commands, sealed_commands, repeats)
    r.metric("downlink_plain_commands_per_s", [n_cmd / s for s in base_s], "frames/s")
    r.metric("downlink_sealed_commands_per_s", [n_cmd / s for s in sealed_s], "frames/s")
    r.metric(
        "downlink_sealed_rate_vs_plain", [b / s for b, s in zip(base_s, sealed_s, strict=True)], "×"
    )
