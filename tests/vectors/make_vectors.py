"""Regenerate tests/vectors/frames.json from backend/protocol/.

    .venv/bin/python tests/vectors/make_vectors.py

The file is the shared contract of the Python and the C implementation of
docs/protocol.md: tests/test_protocol.py checks both directions against it, the firmware's
host tests read it too. Regenerate only on a deliberate protocol change, and review the diff.

Layout (all byte strings are flat lowercase hex):
- ``crc_check``: ``{"input_ascii", "crc"}`` — the catalogue check value;
- ``frames``: ``[{"name", "seq", "msg_type", "payload", "message", "hex"}]``: ``hex`` is
  the whole frame, ``payload`` its payload (a secure frame's: the ciphertext), ``message``
  ``{"type": ClassName, field: value...}`` with ``samples`` / ``ciphertext`` / ``tag`` as
  hex and ``config`` a nested object of the 8 block fields; a ``SecureFrame`` message has
  ``msg_type, counter, ciphertext, tag``;
- ``streams``: ``[{"name", "hex", "messages", "payloads", "stats"}]`` — the whole ``hex``
  fed to a fresh decoder (in any chunking) yields ``messages`` (``payloads``: the same as
  ``{"msg_type", "payload"}``) and ends with ``stats`` (``pending`` = bytes left in the
  decoder's buffer; a bad header or CRC drops only its 0x4D, which is not counted in
  ``discarded_bytes``).
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from backend import protocol as p  # noqa: E402

OUT = pathlib.Path(__file__).with_name("frames.json")


def message_json(message) -> dict:
    if isinstance(message, p.SecureFrame):
        return {
            "type": "SecureFrame",
            "msg_type": message.msg_type,
            "counter": message.counter,
            "ciphertext": message.ciphertext.hex(),
            "tag": message.tag.hex(),
        }
    return p.message_to_dict(message)


def type_and_payload(message) -> tuple[int, str]:
    """(type byte, payload hex) — what a C decoder hands on; a secure frame's ciphertext."""
    if isinstance(message, p.SecureFrame):
        return message.msg_type, message.ciphertext.hex()
    return int(message.TYPE), message.payload().hex()


def ramp_slice(n: int) -> p.ScanSlice:
    """A slice of n samples, beta rising from -20 degrees in ~1.35 degree steps."""
    beta = [-1280 + (i * 1380) // 16 for i in range(n)]
    distance = [(150 + 197 * i) % 16384 for i in range(n)]
    return p.ScanSlice.from_samples(4660, 3, p.SliceFlag.FIRST_OF_SWEEP, 1200, 1187, beta, distance)


def frame_vectors() -> list[dict]:
    config = p.ScanConfig.DEFAULT
    odd = p.ScanConfig(-2500, 2500, 0, 3000, 300, 1000, 1, 255)
    max_slice = p.ScanSlice.from_samples(
        65535, 255, 3, -32768, 32767, [-1024 + 8 * i for i in range(81)],
        [16383 - 200 * i for i in range(81)],
    )
    max_planar = p.PlanarScan.from_samples(
        7, 2, p.PlanarFlag.LAST_CHUNK, [2000 + 86 * i for i in range(83)],
        [(i * 613) % 12001 for i in range(83)],
    )
    cases = [
        ("heartbeat_robot", p.Heartbeat(0x12345678, p.State.SWEEPING | p.State.MOTORS_ENABLED), 0),
        ("heartbeat_gateway", p.Heartbeat(200, 0), 255),
        ("scan_slice_typical", ramp_slice(30), 17),
        ("scan_slice_empty", p.ScanSlice(1, 0, 2, 0, 0, 0, b""), 18),
        ("scan_slice_max", max_slice, 19),
        ("planar_scan_max", max_planar, 20),
        ("planar_scan_small", p.PlanarScan.from_samples(8, 0, 0, [-11520, -11500], [0, 4000]), 21),
        ("config_applied_boot", p.ConfigApplied(0, config, 0), 1),
        ("config_applied_clamped", p.ConfigApplied(9, odd, 0b10000001), 2),
        ("telemetry", p.Telemetry(123456, 7400, 1830, 922, 17, 1, 345, 2, -255, 255, 0x0B), 3),
        ("odometry", p.Odometry(4000000000, -1234567, 7654321, -3142), 4),
        ("error_drive_timeout", p.Error(p.ErrorCode.DRIVE_TIMEOUT, 0), 5),
        ("error_reset", p.Error(p.ErrorCode.RESET, 0x0102), 6),
        ("config_set", p.ConfigSet(42, odd), 7),
        ("drive", p.Drive(-350, 1200, p.DriveMode.MANUAL), 8),
        ("estop_engage", p.EStop(1), 9),
        ("estop_release", p.EStop(0), 10),
        ("request_config", p.Request(p.MsgType.CONFIG_APPLIED), 11),
        ("link_security", p.LinkSecurity(1, 0x01020304, 900, 7, 3, 2, 11), 13),
        ("pair", p.Pair(bytes(range(0x80, 0xA0))), 14),
        (
            "secure_drive",
            p.SecureFrame(
                p.MsgType.DRIVE, 0xA1B2C3D4, bytes.fromhex("0badc0ffee"), bytes(range(16))
            ),
            12,
        ),
    ]
    return [
        {
            "name": name,
            "seq": seq,
            "msg_type": type_and_payload(m)[0],
            "payload": type_and_payload(m)[1],
            "message": message_json(m),
            "hex": p.encode(m, seq).hex(),
        }
        for name, m, seq in cases
    ]


def stream_vectors() -> list[dict]:
    hb = [p.encode(p.Heartbeat(1000 * i, 0), i) for i in range(6)]
    slice_frame = p.encode(ramp_slice(5), 6)
    corrupt = bytearray(p.encode(p.Drive(100, 0, 1), 3))
    corrupt[7] ^= 0x01  # a payload bit flipped: CRC fails
    # A header that claims 200 payload bytes; the real frame inside it must still be found.
    false_start = bytes.fromhex("4d53104005c8") + b"\x00" * 3
    unknown = p.raw_frame(0x3F, 1, bytes([0x20]))  # type 0x3F is unassigned
    short_heartbeat = p.raw_frame(p.MsgType.HEARTBEAT, 2, b"\x01\x02\x03\x04")
    secure = p.encode(p.SecureFrame(p.MsgType.ESTOP, 5, b"\x99", b"\x55" * 16), 1)
    cases = [
        ("garbage_then_frames", bytes.fromhex("00ff4d12534d") + hb[0] + b"\x4d" + hb[1]),
        ("corrupt_frame_then_frame", corrupt + hb[4]),
        ("frame_inside_false_header", false_start + hb[0] + slice_frame + b"\xaa" * 200),
        (
            "bad_version_and_reserved_flag",
            bytes.fromhex("4d53200100") + bytes.fromhex("4d531201") + hb[2],
        ),
        ("unknown_type_skipped", hb[0] + unknown + hb[2]),
        ("bad_length_skipped", hb[1] + short_heartbeat + hb[3]),
        ("seq_gap_counts_lost", hb[0] + hb[1] + hb[5] + hb[0]),
        ("secure_without_key", hb[0] + secure + hb[2]),
        ("truncated_tail_pending", hb[0] + hb[1][:7]),
    ]
    out = []
    for name, data in cases:
        decoder = p.Decoder()
        messages = decoder.feed(bytes(data))
        stats = dataclasses.asdict(decoder.stats)
        stats["pending"] = decoder.pending
        out.append(
            {
                "name": name,
                "hex": bytes(data).hex(),
                "messages": [message_json(m) for m in messages],
                "payloads": [
                    {"msg_type": t, "payload": h} for t, h in map(type_and_payload, messages)
                ],
                "stats": stats,
            }
        )
    return out


def build() -> dict:
    return {
        "protocol_version": p.VERSION,
        "crc_check": {"input_ascii": "123456789", "crc": f"{p.crc16_mcrf4xx(b'123456789'):04x}"},
        "frames": frame_vectors(),
        "streams": stream_vectors(),
    }


if __name__ == "__main__":
    OUT.write_text(json.dumps(build(), indent=1) + "\n")
    print(f"wrote {OUT}")
