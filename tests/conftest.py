"""Fixtures shared by the test modules."""
import subprocess
import sys

import pytest
from avrsupport import (  # noqa: F401  (fixtures for every module)
    firmware_elf,
    secure_scans_elf,
    sketch_elf,
)


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels():
    """Load (or fail to load) the reconstruction kernels before any test runs: otherwise the
    background loader thread starts inside whichever test reconstructs first, and the tests
    that check a run leaves no thread behind would see it (backend/reconstruct_kernel.py)."""
    from backend import reconstruct_kernel

    reconstruct_kernel.load(timeout=120)


@pytest.fixture
def emulator():
    """Start `python -m backend.sim.rplidar_emu`; yield (process, pty path); stop it."""
    procs = []

    def start(*args):
        p = subprocess.Popen([sys.executable, "-m", "backend.sim.rplidar_emu", *args],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(p)
        line = p.stdout.readline().strip()
        assert line.startswith("/dev/"), (line, p.stderr.read() if p.poll() is not None else "")
        return p, line

    yield start
    for p in procs:
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
