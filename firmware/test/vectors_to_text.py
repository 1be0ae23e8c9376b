"""Turn tests/vectors/frames.json into the line format the C host tests read.

Standard library only, so `make host-test` needs nothing but python3. One record a line,
fields separated by single spaces (names and hex contain none):

    crc <input as hex> <crc hex>
    frame <name> <seq> <msg_type> <secure 0/1> <payload hex|-> <frame hex> key=value ...
    stream <name> <hex> frames=N bad_frames=N discarded_bytes=N unknown_frames=N
           lost_frames=N secure=N pending=N payloads=<type:hex,...|->

Message fields are flattened (the nested config block's fields join the others); hex
fields (samples, ciphertext, tag) stay hex.
"""
import json
import sys


def flat_fields(message):
    out = {}
    for key, value in message.items():
        if key == "type":
            continue
        if isinstance(value, dict):
            out.update(value)
        else:
            out[key] = value
    return out


def main(path):
    with open(path, encoding="utf-8") as f:
        vectors = json.load(f)
    lines = []
    check = vectors["crc_check"]
    lines.append(f"crc {check['input_ascii'].encode().hex()} {check['crc']}")
    for fr in vectors["frames"]:
        secure = 1 if fr["message"]["type"] == "SecureFrame" else 0
        fields = " ".join(f"{k}={v}" for k, v in flat_fields(fr["message"]).items())
        lines.append(f"frame {fr['name']} {fr['seq']} {fr['msg_type']} {secure} "
                     f"{fr['payload'] or '-'} {fr['hex']} {fields}".rstrip())
    for st in vectors["streams"]:
        s = st["stats"]
        payloads = ",".join(f"{p['msg_type']}:{p['payload'] or '-'}" for p in st["payloads"]) or "-"
        secure = s.get("secure_frames_unverified", 0) + s.get("secure_frames_rejected", 0)
        lines.append(
            f"stream {st['name']} {st['hex']} frames={s['frames']} bad_frames={s['bad_frames']} "
            f"discarded_bytes={s['discarded_bytes']} unknown_frames={s['unknown_frames']} "
            f"lost_frames={s['lost_frames']} secure={secure} pending={s['pending']} payloads={payloads}")
    sys.stdout.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main(sys.argv[1])
