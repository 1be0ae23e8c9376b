"""The keyed link's cost in the real firmware (docs/security.md "In the firmware"): the ELF on
simavr with the full A1 stream and DRIVE at 25 Hz for 5 s, without and with a key — samples/s
delivered, the longest main-loop pass, A1 bytes lost, the deepest stack and the RAM left.

    python bench/firmware_security.py [firmware/build/mirrorscan.elf]
"""
from __future__ import annotations

import random
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from backend import protocol as wire  # noqa: E402
from backend.links.avr import FirmwareRig, UartTx  # noqa: E402
from backend.links.avr_probe import GatewayEnd, heap_start  # noqa: E402
from backend.security import robot_eeprom  # noqa: E402
from backend.sim import load_scene  # noqa: E402


def run(elf: str, keyed: bool) -> dict:
    key = random.Random(7).randbytes(32)
    rig = FirmwareRig(
        elf, load_scene("demo"), seed=3, eeprom=robot_eeprom(key, 41) if keyed else None
    )
    gw = GatewayEnd(key, epoch=41)
    try:
        gw.feed([UartTx(0, rig.step(1.0))])
        count = lambda: sum(m.n_samples for m in gw.of(wire.ScanSlice) + gw.of(wire.PlanarScan))  # noqa: E731
        n0 = count()
        for _ in range(125):
            d = wire.Drive(100, 0, wire.DriveMode.MANUAL)
            rig.downlink(gw.sealed(d) if keyed else gw.encoder.encode(d))
            gw.feed([UartTx(0, rig.step(0.04))])
        lowest_sp, _ = rig.harness.memory()
    finally:
        rig.close()
    tel = gw.of(wire.Telemetry)
    return {
        "samples_per_s": (count() - n0) / 5.0,
        "loop_us_max": max(t.loop_us_max for t in tel[2:]),
        "lidar_bytes_lost": tel[-1].lidar_bytes_lost,
        "deepest_stack": 0x8FF - lowest_sp,
        "ram_free": lowest_sp + 1 - heap_start(elf),
    }


def main() -> None:
    elf = sys.argv[1] if len(sys.argv) > 1 else str(REPO / "firmware/build/mirrorscan.elf")
    subprocess.run(["make", "-s", "-C", str(REPO / "firmware")], check=True)
    plain, keyed = run(elf, False), run(elf, True)
    for name in plain:
        print(f"{name:18s} no key {plain[name]:8.0f}   keyed {keyed[name]:8.0f}")
    print(f"samples/s keyed / no key = {keyed['samples_per_s'] / plain['samples_per_s']:.3f}")


if __name__ == "__main__":
    main()
