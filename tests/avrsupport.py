"""Fixtures for the tests that run the real firmware on simavr (test_firmware_loop.py,
test_conformance.py): build the ELF and the harness once per session, skip only where the AVR
toolchain or simavr is missing (CI installs both: bash .ci/setup --test)."""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ELF = REPO / "firmware" / "build" / "mirrorscan.elf"
SKETCH = REPO / "firmware" / "sim" / "build" / "testsketch.elf"


def have_avr_toolchain() -> bool:
    return (
        all(shutil.which(t) for t in ("avr-gcc", "make", "gcc"))
        and Path("/usr/include/simavr/sim_avr.h").exists()
    )


def _make(*args: str) -> None:
    r = subprocess.run(["make", *args], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, (
        f"make {' '.join(args)} failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    )


def _private_copy(src: Path, tmp_path_factory) -> Path:
    """A copy the tests own, so a rebuild running next to them cannot pull the file away."""
    dst = tmp_path_factory.mktemp("elf") / src.name
    shutil.copyfile(src, dst)
    return dst


@pytest.fixture(scope="session")
def firmware_elf(tmp_path_factory) -> Path:
    """The real firmware (make -C firmware) and the harness, built once.

    MIRRORSCAN_FIRMWARE_ELF=path runs the tests on that ELF instead of building one (a
    candidate build, or the committed firmware while the working tree is being edited)."""
    if not have_avr_toolchain():
        pytest.skip("avr-gcc / simavr not installed (CI installs them: bash .ci/setup --test)")
    _make("-C", str(REPO / "firmware" / "sim"), "harness")
    given = os.environ.get("MIRRORSCAN_FIRMWARE_ELF")
    if given:
        assert Path(given).is_file(), f"MIRRORSCAN_FIRMWARE_ELF={given}: no such file"
        return _private_copy(Path(given), tmp_path_factory)
    _make("-C", str(REPO / "firmware"))
    return _private_copy(ELF, tmp_path_factory)


@pytest.fixture(scope="session")
def secure_scans_elf(tmp_path_factory) -> Path:
    """The firmware built with SECURE_SCANS=1 (scan slices and planar chunks authenticated
    too; docs/security.md), in a build directory of its own."""
    if not have_avr_toolchain():
        pytest.skip("avr-gcc / simavr not installed (CI installs them: bash .ci/setup --test)")
    _make("-C", str(REPO / "firmware" / "sim"), "harness")
    build = tmp_path_factory.mktemp("secure-scans-build")
    _make("-C", str(REPO / "firmware"), f"BUILD={build}", "SECURE_SCANS=1")
    return build / "mirrorscan.elf"


@pytest.fixture(scope="session")
def sketch_elf(tmp_path_factory) -> Path:
    """The harness's own test sketch (firmware/sim/testsketch) and the harness."""
    if not have_avr_toolchain():
        pytest.skip("avr-gcc / simavr not installed (CI installs them: bash .ci/setup --test)")
    _make("-C", str(REPO / "firmware" / "sim"))
    return _private_copy(SKETCH, tmp_path_factory)
