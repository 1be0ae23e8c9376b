"""The Uno firmware's own tests: its C modules on the host, and its ELF.

`make -C firmware host-test` compiles the portable modules (framing, A1 parser and driver,
sweep, scanner, config, commands, motors, the whole app on a fake HAL) with the machine's
gcc and runs them against the shared vectors (tests/vectors/frames.json); `make -C firmware`
builds the ELF with avr-gcc. Both build into a private directory, so they cannot race the
simavr tests, which build firmware/build.
"""
from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FIRMWARE = REPO / "firmware"
VECTORS = REPO / "tests" / "vectors" / "frames.json"
SUMMARY = re.compile(
    r"host tests: (\d+) checks, (\d+) failures; vectors: (-?\d+) frames, (-?\d+) streams"
)
RAM_BYTES = 2048
FLASH_BYTES = 32768 - 512  # the Uno's optiboot takes 512 bytes


def make(*args: str, build: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["make", "-C", str(FIRMWARE), f"BUILD={build}", *args],
        capture_output=True, text=True, timeout=240,
    )


def test_host_unit_tests_pass_with_the_shared_vectors(tmp_path):
    r = make("host-test", build=tmp_path / "build")
    match = SUMMARY.search(r.stdout)
    assert match, f"no summary line:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    checks, failures, frames, streams = map(int, match.groups())
    failed = "\n".join(line for line in r.stdout.splitlines() if "FAIL" in line or "  in " in line)
    assert failures == 0 and r.returncode == 0, failed[:4000]
    assert checks > 100_000  # the suites ran (random garbage alone is > 100k checks)
    vectors = json.loads(VECTORS.read_text())
    assert frames == len(vectors["frames"]) > 0
    assert streams == len(vectors["streams"]) > 0


def test_host_tests_catch_a_wrong_vector(tmp_path):
    """The vector check is live: one flipped bit in a frame makes the C test fail."""
    build = tmp_path / "build"
    assert make(str(build / "host" / "test_firmware"), build=build).returncode == 0
    text = subprocess.run(
        ["python3", str(FIRMWARE / "test" / "vectors_to_text.py"), str(VECTORS)],
        capture_output=True, text=True, timeout=30, check=True,
    ).stdout
    first = json.loads(VECTORS.read_text())["frames"][0]["hex"]
    broken = first[:-1] + ("0" if first[-1] != "0" else "1")
    (tmp_path / "broken.txt").write_text(text.replace(first, broken, 1))
    r = subprocess.run(
        [str(build / "host" / "test_firmware"), "--vectors", str(tmp_path / "broken.txt")],
        capture_output=True, text=True, timeout=60,
    )
    assert r.returncode == 1
    assert "in vector frame" in r.stdout


@pytest.mark.skipif(shutil.which("avr-gcc") is None,
                    reason="avr-gcc not installed (CI installs it: bash .ci/setup --test)")
def test_elf_builds_warning_free_and_fits(tmp_path):
    build = tmp_path / "build"
    r = make(build=build)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "warning" not in r.stderr.lower(), r.stderr[-3000:]
    assert (build / "mirrorscan.elf").stat().st_size > 0
    assert (build / "mirrorscan.hex").read_text().startswith(":")
    size = subprocess.run(["avr-size", "-A", str(build / "mirrorscan.elf")],
                          capture_output=True, text=True, timeout=30, check=True).stdout
    sections = {m[0]: int(m[1]) for m in re.findall(r"^\.(\w+)\s+(\d+)", size, re.M)}
    flash = sections["text"] + sections.get("data", 0)
    ram = sections.get("data", 0) + sections.get("bss", 0) + sections.get("noinit", 0)
    assert flash < FLASH_BYTES
    assert ram <= RAM_BYTES * 3 // 4, f"{ram} B static RAM leaves < 25 % for the stack"
