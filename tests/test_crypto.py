"""The firmware's ChaCha20, Poly1305 and AEAD (firmware/mirrorscan/src/chacha20.c, poly1305.c,
aead.c): the same C on the host (gcc) and on the ATmega328P (avr-gcc, run on simavr), against every
RFC 8439 vector (tests/vectors/rfc8439.json, itself checked with pyca cryptography) and
differentially against `cryptography` on random keys, nonces, lengths and associated data.

The simavr part also counts the cycles of the calls the link makes per frame; cycle counts on
simavr are exact for the core, so the bounds below are deterministic, not timings.
"""
from __future__ import annotations

import json
import random
import struct
import subprocess
from pathlib import Path

import pytest
from avrsupport import have_avr_toolchain
from cryptography.hazmat.primitives.ciphers.aead import ChaCha20Poly1305
from cryptography.hazmat.primitives.poly1305 import Poly1305
from cryptotool import AvrCrypto, host_batch, request

REPO = Path(__file__).resolve().parents[1]
VECTORS = json.loads((REPO / "tests" / "vectors" / "rfc8439.json").read_text())
h = bytes.fromhex
F_CPU = 16_000_000


def _make(target: str, build: Path) -> Path:
    r = subprocess.run(["make", "-C", str(REPO / "firmware"), f"BUILD={build}", target],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "warning" not in r.stderr.lower(), r.stderr[-3000:]
    return build


@pytest.fixture(scope="module")
def host_tool(tmp_path_factory) -> Path:
    return _make("crypto-host", tmp_path_factory.mktemp("crypto")) / "host" / "crypto_tool"


@pytest.fixture(scope="module")
def avr(tmp_path_factory):
    if not have_avr_toolchain():
        pytest.skip("avr-gcc / simavr not installed (CI installs them: bash .ci/setup --test)")
    subprocess.run(["make", "-C", str(REPO / "firmware" / "sim"), "harness"], check=True,
                   capture_output=True, timeout=240)
    elf = _make("crypto-avr", tmp_path_factory.mktemp("crypto")) / "crypto_test.elf"
    with AvrCrypto(elf) as mcu:
        yield mcu


# ----------------------------------------------------------------------------- requests

def req_block(key, nonce, counter):
    return "B", key + nonce + struct.pack("<I", counter)


def req_xor(key, nonce, counter, data):
    return "X", key + nonce + struct.pack("<I", counter) + data


def req_poly(key, msg):
    return "M", key + msg


def req_keygen(key, nonce):
    return "K", key + nonce


def req_seal(key, nonce, aad, pt):
    return "S", key + nonce + struct.pack("<H", len(aad)) + aad + pt


def req_open(key, nonce, aad, ct_tag):
    return "O", key + nonce + struct.pack("<H", len(aad)) + aad + ct_tag


def req_mac(key, nonce, aad):
    return "A", key + nonce + aad


def vector_cases() -> list[tuple[str, tuple[str, bytes], bytes]]:
    """(name, request, the answer the RFC gives) for every vector."""
    cases = []
    for v in VECTORS["block"]:
        cases.append((f"block {v['where']}", req_block(h(v["key"]), h(v["nonce"]), v["counter"]),
                      h(v["block"])))
    for v in VECTORS["encrypt"]:
        cases.append((f"encrypt {v['where']}",
                      req_xor(h(v["key"]), h(v["nonce"]), v["counter"], h(v["plaintext"])),
                      h(v["ciphertext"])))
        cases.append((f"decrypt {v['where']}",
                      req_xor(h(v["key"]), h(v["nonce"]), v["counter"], h(v["ciphertext"])),
                      h(v["plaintext"])))
    for v in VECTORS["poly1305"]:
        cases.append(
            (f"poly1305 {v['where']}", req_poly(h(v["key"]), h(v["message"])), h(v["tag"]))
        )
    for v in VECTORS["poly1305_keygen"]:
        cases.append((f"keygen {v['where']}", req_keygen(h(v["key"]), h(v["nonce"])), h(v["otk"])))
    for v in VECTORS["aead"]:
        key, nonce, aad = h(v["key"]), h(v["nonce"]), h(v["aad"])
        sealed = h(v["ciphertext"]) + h(v["tag"])
        cases.append((f"seal {v['where']}", req_seal(key, nonce, aad, h(v["plaintext"])), sealed))
        cases.append((f"open {v['where']}", req_open(key, nonce, aad, sealed),
                      b"\x01" + h(v["plaintext"])))
    return cases


def test_the_vector_file_holds_every_function_and_agrees_with_cryptography():
    counts = {k: len(v) for k, v in VECTORS.items() if isinstance(v, list)}
    # 2.3.2 + A.1 ×5, 2.4.2 + A.2 ×3, 2.5.2 + A.3 ×11, 2.6.2 + A.4 ×3, 2.8.2 + A.5
    assert counts == {"block": 6, "encrypt": 4, "poly1305": 12, "poly1305_keygen": 4, "aead": 2}
    for v in VECTORS["poly1305"]:
        assert Poly1305.generate_tag(h(v["key"]), h(v["message"])) == h(v["tag"])
    for v in VECTORS["aead"]:
        sealed = ChaCha20Poly1305(h(v["key"])).encrypt(
            h(v["nonce"]), h(v["plaintext"]), h(v["aad"])
        )
        assert sealed == h(v["ciphertext"]) + h(v["tag"])


def test_every_rfc8439_vector_on_the_host(host_tool):
    cases = vector_cases()
    answers = host_batch(host_tool, [request(*c[1]) for c in cases])
    wrong = [name for (name, _, want), got in zip(cases, answers, strict=False) if got.body != want]
    assert not wrong
    assert len(cases) == 6 + 8 + 12 + 4 + 4


def _random_cases(rng: random.Random, n: int):
    """n random AEAD cases: key, nonce, aad (0..40 B), plaintext (0..300 B)."""
    out = []
    for _ in range(n):
        key = rng.randbytes(32)
        nonce = rng.randbytes(12)
        aad = rng.randbytes(rng.choice((0, 1, 8, 15, 16, 17, rng.randrange(41))))
        pt = rng.randbytes(rng.choice((0, 1, 5, 15, 16, 17, 63, 64, 65, rng.randrange(301))))
        out.append((key, nonce, aad, pt))
    return out


def test_aead_agrees_with_cryptography_on_10000_random_cases(host_tool):
    rng = random.Random(8439)
    cases = _random_cases(rng, 10_000)
    reqs, want = [], []
    for key, nonce, aad, pt in cases:
        sealed = ChaCha20Poly1305(key).encrypt(nonce, pt, aad)
        reqs.append(request(*req_seal(key, nonce, aad, pt)))
        want.append(sealed)
        # open: the right frame, and one with a bit flipped in a random place
        reqs.append(request(*req_open(key, nonce, aad, sealed)))
        want.append(b"\x01" + pt)
        flipped = bytearray(sealed)
        bit = rng.randrange(8 * len(flipped))
        flipped[bit // 8] ^= 1 << (bit % 8)
        reqs.append(request(*req_open(key, nonce, aad, bytes(flipped))))
        want.append(b"\x00" + bytes(flipped[:-16]))        # rejected, data left as it came
        # authentication only (the uplink's streaming MAC) = the AEAD with no plaintext
        reqs.append(request(*req_mac(key, nonce, aad + pt)))
        want.append(ChaCha20Poly1305(key).encrypt(nonce, b"", aad + pt))
    answers = host_batch(host_tool, reqs)
    wrong = [i for i, (a, w) in enumerate(zip(answers, want, strict=False)) if a.body != w]
    assert not wrong, f"{len(wrong)} of {len(reqs)} differ, first request #{wrong[0]}"


def test_poly1305_and_chacha20_agree_with_cryptography_at_every_length(host_tool):
    from cryptography.hazmat.primitives.ciphers import Cipher, algorithms
    rng = random.Random(1305)
    reqs, want = [], []
    for n in range(0, 400):
        key, nonce, msg = rng.randbytes(32), rng.randbytes(12), rng.randbytes(n)
        counter = rng.choice((0, 1, rng.randrange(1 << 31)))
        reqs.append(request(*req_poly(key, msg)))
        want.append(Poly1305.generate_tag(key, msg))
        ks = Cipher(algorithms.ChaCha20(key, struct.pack("<I", counter) + nonce), None).encryptor()
        reqs.append(request(*req_xor(key, nonce, counter, msg)))
        want.append(ks.update(msg))
    # Poly1305's edge: every limb 0xff (values next to 2^130 - 5) with keys of all-ones r and s
    for fill in (0xFF, 0xFE, 0x00):
        for n in (16, 32, 48, 15, 31):
            key = bytes([0xFF] * 32)
            msg = bytes([fill] * n)
            reqs.append(request(*req_poly(key, msg)))
            want.append(Poly1305.generate_tag(key, msg))
    answers = host_batch(host_tool, reqs)
    assert [a.body for a in answers] == want


def test_tag_comparison_is_exact_at_every_byte_and_bit(host_tool):
    rng = random.Random(7)
    a = rng.randbytes(16)
    reqs, want = [request("E", a + a)], [b"\x01"]
    for i in range(16):
        for bit in range(8):
            b = bytearray(a)
            b[i] ^= 1 << bit
            reqs.append(request("E", a + bytes(b)))
            want.append(b"\x00")
    reqs.append(request("E", bytes(16) + bytes(16)))
    want.append(b"\x01")
    assert [x.body for x in host_batch(host_tool, reqs)] == want


def test_tag_comparison_has_no_early_exit():
    """crypto_equal ORs every byte's difference and decides once, after the loop."""
    src = (REPO / "firmware" / "mirrorscan" / "src" / "aead.c").read_text()
    body = src.split("uint8_t crypto_equal", 1)[1].split("\n}", 1)[0]
    assert "diff |=" in body and "return" in body
    assert body.count("return") == 1 and " if " not in body and "break" not in body


# ----------------------------------------------------------------------------- on the AVR

def test_every_rfc8439_vector_on_the_atmega328p(avr):
    wrong = []
    for name, (op, body), want in vector_cases():
        got = avr.ask(op, body)
        if got.body != want:
            wrong.append(name)
    assert not wrong


def test_aead_on_the_atmega328p_agrees_with_cryptography_on_random_cases(avr):
    rng = random.Random(328)
    for key, nonce, aad, pt in _random_cases(rng, 40):
        sealed = ChaCha20Poly1305(key).encrypt(nonce, pt, aad)
        assert avr.ask(*req_seal(key, nonce, aad, pt)).body == sealed
        assert avr.ask(*req_open(key, nonce, aad, sealed)).body == b"\x01" + pt
        bad = bytearray(sealed)
        bad[rng.randrange(len(bad))] ^= 0x80
        assert avr.ask(*req_open(key, nonce, aad, bytes(bad))).body[:1] == b"\x00"


# the link's frames: AAD = bytes 2..9 of a secure frame (docs/protocol.md §1)
FRAME_AAD = 8
DRIVE_LEN, CONFIG_SET_LEN = 5, 15
COMMAND_BUDGET_CYCLES = 2 * F_CPU // 1000            # the goal: 2 ms a command at 16 MHz


def test_opening_a_command_frame_takes_under_2_ms_on_the_atmega328p(avr):
    rng = random.Random(2)
    key, nonce = rng.randbytes(32), rng.randbytes(12)
    cycles = {}
    for name, n in (("DRIVE", DRIVE_LEN), ("CONFIG_SET", CONFIG_SET_LEN)):
        aad, pt = rng.randbytes(FRAME_AAD), rng.randbytes(n)
        sealed = ChaCha20Poly1305(key).encrypt(nonce, pt, aad)
        got = avr.ask(*req_open(key, nonce, aad, sealed))
        assert got.body == b"\x01" + pt
        cycles[name] = got.cycles
        forged = avr.ask(*req_open(key, nonce, aad, sealed[:-1] + bytes([sealed[-1] ^ 1])))
        assert forged.body[:1] == b"\x00"
        # a forgery costs one ChaCha20 block less (nothing is decrypted), never more
        assert forged.cycles < got.cycles
    assert max(cycles.values()) <= COMMAND_BUDGET_CYCLES, cycles


def test_constant_time_compare_takes_the_same_cycles_whatever_differs(avr):
    a = bytes(range(16))
    times = set()
    for i in (None, 0, 7, 15):
        b = bytearray(a)
        if i is not None:
            b[i] ^= 0xFF
        times.add(avr.ask("E", a + bytes(b)).cycles)
    assert len(times) == 1, times


def test_poly1305_cycles_do_not_depend_on_the_data(avr):
    rng = random.Random(5)
    key = rng.randbytes(32)
    times = {avr.ask(*req_poly(key, msg)).cycles
             for msg in (bytes(48), b"\xff" * 48, rng.randbytes(48), rng.randbytes(48))}
    assert len(times) == 1, times
