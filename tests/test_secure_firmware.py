"""The firmware's end of the keyed link (docs/security.md), run as the real ELF on simavr:
the boot counter in EEPROM (no nonce repeats across resets), SECURE downlink frames opened
under the full A1 stream without the 32-byte soft UART ring overflowing, the RAM left with the
deepest stack measured, and pairing over USB (the UART RX) only."""
from __future__ import annotations

import random
import subprocess

import pytest

from backend import protocol as wire
from backend.links.avr import AvrHarness, FirmwareRig, UartTx
from backend.links.avr_probe import GatewayEnd, heap_start
from backend.security import parse_robot_eeprom, robot_eeprom

RAM_START, RAM_END = 0x100, 0x8FF  # ATmega328P SRAM
RAM_BYTES = RAM_END - RAM_START + 1


def test_every_reset_is_a_new_epoch_and_no_uplink_nonce_repeats(firmware_elf):
    key = random.Random(14).randbytes(32)
    gw = GatewayEnd(key)
    h = AvrHarness(firmware_elf)
    try:
        h.eeprom_write(0, robot_eeprom(key, 0))
        boots = 25
        per_boot = []
        for _ in range(boots):
            h.reset()
            before = len(gw.nonces)
            gw.feed(h.run_for(0.25))
            per_boot.append(len(gw.nonces) - before)
        _, eeprom = h.memory()
    finally:
        h.close()
    assert min(per_boot) >= 3  # boot messages and heartbeats, all authenticated
    assert len(set(gw.nonces)) == len(gw.nonces)
    assert sorted({e for e, _ in gw.nonces}) == list(range(boots))  # one epoch per boot
    assert gw.end.stats.rejected.total() == 0 and gw.decoder.stats.bad_frames == 0
    assert parse_robot_eeprom(eeprom) == (key, boots)  # the stored next epoch


def _symbol(elf, name: str) -> int:
    """A RAM symbol's address (avr-nm)."""
    out = subprocess.run(["avr-nm", str(elf)], capture_output=True, text=True, check=True).stdout
    return next(
        int(line.split()[0], 16) & 0xFFFF for line in out.splitlines() if line.endswith(" " + name)
    )


@pytest.mark.parametrize("build", ["default", "secure_scans"])
def test_secure_commands_at_full_load_all_open_and_leave_a_fifth_of_the_ram(build, request):
    """DRIVE at 25 Hz and a HEARTBEAT or REQUEST 20 ms after every sixth (the gateway spaces
    SECURE frames by ≥ 10 ms: receiving one takes ~93 % of the CPU for 2.9 ms, opening it
    2 ms) while the A1 streams: the soft UART's 64-byte ring never overflows, no frame fails
    its tag, and with the deepest stack seen (the lowest SP after every instruction,
    interrupts included) ≥ 20 % of the RAM is free — in the default build and in the
    SECURE_SCANS one, where every scan frame is authenticated too and the commands are opened
    in the sent part of the block on the wire (app.c open_space()). Every frame opens: none
    is corrupted on the line (test_no_secure_frame_is_corrupted_on_the_line_at_full_load)."""
    from backend.sim import load_scene

    fixture = "firmware_elf" if build == "default" else "secure_scans_elf"
    firmware_elf = request.getfixturevalue(fixture)

    key = random.Random(7).randbytes(32)
    rig = FirmwareRig(firmware_elf, load_scene("demo"), seed=3, eeprom=robot_eeprom(key, 41))
    gw = GatewayEnd(key, epoch=41)
    sent = 0
    try:
        gw.feed([UartTx(0, rig.step(0.3))])
        for k in range(75):  # 3 s
            rig.downlink(gw.sealed(wire.Drive(150, 300 if k % 2 else -300, wire.DriveMode.MANUAL)))
            sent += 1
            gw.feed([UartTx(0, rig.step(0.02))])
            if k % 6 == 5:
                rig.downlink(gw.sealed(wire.Request(wire.MsgType.TELEMETRY) if k % 12 == 5 else
                                       wire.Heartbeat(int(rig.time * 1000), 0)))
                sent += 1
            gw.feed([UartTx(0, rig.step(0.02))])
        gw.feed([UartTx(0, rig.step(0.6))])
        lowest_sp, _ = rig.harness.memory()
        at = _symbol(firmware_elf, "softuart_lost") - RAM_START
        ring_overflows = int.from_bytes(rig.harness.sram[at:at + 2], "little")
    finally:
        rig.close()
    assert ring_overflows == 0
    security = gw.of(wire.LinkSecurity)[-1]
    assert security.keyed == 1 and security.epoch == 41
    assert (security.bad_tag, security.replayed, security.too_old, security.unsecured) == (
        0,
        0,
        0,
        0,
    )
    telemetry = gw.of(wire.Telemetry)
    assert security.accepted == sent and telemetry[-1].rx_ok == sent
    assert telemetry[-1].rx_bad == 0  # no frame corrupted on the line either
    assert any(t.motor_left != 0 for t in telemetry)
    assert len(gw.of(wire.ScanSlice)) > 10  # the scan went on meanwhile
    assert gw.end.stats.rejected.total() == 0 and gw.decoder.stats.bad_frames == 0
    scans = len(gw.of(wire.ScanSlice)) + len(gw.of(wire.PlanarScan))
    authenticated = len(gw.nonces)
    assert authenticated == (len(gw.log) if build == "secure_scans" else len(gw.log) - scans)
    assert RAM_END - lowest_sp > 60  # the crypto under the pass and an interrupt: measured
    free = lowest_sp + 1 - heap_start(firmware_elf)
    assert free >= 0.20 * RAM_BYTES, f"{free} B free with the deepest stack (< 20 %)"


def _pair_frame(key: bytes, seq: int = 0) -> bytes:
    return wire.encode(wire.Pair(key), seq)


def test_pairing_works_over_usb_in_the_boot_window_and_never_over_the_radio(firmware_elf):
    key = random.Random(99).randbytes(32)
    h = AvrHarness(firmware_elf)
    try:
        h.run_for(0.2)
        h.soft_rx(_pair_frame(key))  # the radio: an unknown type, no key
        plain = wire.Decoder()
        errors = [m for ev in h.run_for(0.2) if isinstance(ev, UartTx) for m in plain.feed(ev.data)
                  if isinstance(m, wire.Error)]
        assert (wire.ErrorCode.UNKNOWN_TYPE, wire.MsgType.PAIR) in [
            (e.code, e.detail) for e in errors
        ]
        assert parse_robot_eeprom(h.memory()[1])[0] is None
        h.uart_rx(b"\x00\x4d" + _pair_frame(key)[:-1] + b"\x00" + _pair_frame(key, 1),
                  start_cycle=h.cycle)  # a broken copy, then a good one
        h.run_for(0.1)
        assert parse_robot_eeprom(h.memory()[1]) == (key, 1)
        gw = GatewayEnd(key)
        gw.feed(h.run_for(0.5))
        assert len(gw.nonces) >= 3 and gw.end.stats.rejected.total() == 0
        assert (
            plain.feed(b"") == [] and not [m for m in gw.log if isinstance(m, wire.Heartbeat)] == []
        )
        # forgetting (an all-zero key) is pairing too; after the window nothing pairs
        h.run_for(4.5)
        h.uart_rx(_pair_frame(bytes(32), 2), start_cycle=h.cycle)
        h.run_for(0.1)
        assert parse_robot_eeprom(h.memory()[1])[0] == key
    finally:
        h.close()


def test_forgetting_over_usb_leaves_the_robot_unkeyed(firmware_elf):
    key = random.Random(5).randbytes(32)
    h = AvrHarness(firmware_elf)
    try:
        h.eeprom_write(0, robot_eeprom(key, 9))
        h.reset()
        h.run_for(0.1)
        h.uart_rx(_pair_frame(bytes(32)), start_cycle=h.cycle)
        h.run_for(0.1)
        stored, _ = parse_robot_eeprom(h.memory()[1])
        plain = wire.Decoder()
        msgs = [m for ev in h.run_for(0.4) if isinstance(ev, UartTx) for m in plain.feed(ev.data)]
    finally:
        h.close()
    assert stored == bytes(32) or stored is None
    assert any(isinstance(m, wire.Heartbeat) for m in msgs)  # plain again
    assert plain.stats.secure_frames_unverified == 0


def test_secure_frames_back_to_back_overflow_the_ring_and_spaced_ones_do_not(firmware_elf):
    """Why the session spaces SECURE frames (backend/session.py SECURE_SPACING_S, docs/security.md
    "Spacing"): while the firmware opens one (2 ms, most of the CPU taken by the soft UART's
    byte receiver), the bytes behind it wait in the 64-byte ring. Six DRIVEs back to back
    (198 B) overflow it; the same six 10 ms apart all open, with the A1 streaming both times."""
    from backend.sim import load_scene

    def run(gap_s: float) -> tuple[int, int]:
        key = random.Random(8).randbytes(32)
        rig = FirmwareRig(firmware_elf, load_scene("demo"), seed=4, eeprom=robot_eeprom(key, 3))
        gw = GatewayEnd(key, epoch=3)
        try:
            gw.feed([UartTx(0, rig.step(0.3))])
            frames = [gw.sealed(wire.Drive(100 + k, 0, wire.DriveMode.MANUAL)) for k in range(6)]
            if gap_s == 0:
                rig.downlink(b"".join(frames))
            else:
                for f in frames:
                    rig.downlink(f)
                    gw.feed([UartTx(0, rig.step(gap_s))])
            gw.feed([UartTx(0, rig.step(0.6))])
            rig.harness.memory()
            at = _symbol(firmware_elf, "softuart_lost") - RAM_START
            overflows = int.from_bytes(rig.harness.sram[at:at + 2], "little")
        finally:
            rig.close()
        return overflows, gw.of(wire.LinkSecurity)[-1].accepted

    overflows, accepted = run(0.0)
    print(f"back to back: {overflows} ring overflows, {accepted} of 6 opened")
    assert overflows > 0 and accepted < 6
    overflows, accepted = run(0.010)
    print(f"10 ms apart: {overflows} ring overflows, {accepted} of 6 opened")
    assert overflows == 0 and accepted == 6


@pytest.mark.parametrize("build", ["default", "secure_scans"])
def test_no_secure_frame_is_corrupted_on_the_line_at_full_load(build, request):
    """docs/security.md "Line errors": the soft UART misread a bit when an interrupt held it
    off for > ~95 cycles at a start bit (the timer's ISR nested in the A1's RX ISR, or just
    the timer's ISR): 6 of 1 500 SECURE DRIVEs at 100 Hz failed their CRC. Sampling 21
    cycles earlier and an RX ISR that no longer lets the timer's nest in it: the same
    traffic (the session's densest, SECURE_SPACING_S = 10 ms) with the A1 streaming, 4 seeds
    x 250 frames, every frame opens, no bad frame, no ring overflow."""
    from backend.sim import load_scene

    elf = request.getfixturevalue("firmware_elf" if build == "default" else "secure_scans_elf")
    sent = accepted = bad = overflows = 0
    for seed in range(4):
        key = random.Random(seed).randbytes(32)
        rig = FirmwareRig(elf, load_scene("demo"), seed=seed, eeprom=robot_eeprom(key, 5))
        gw = GatewayEnd(key, epoch=5)
        try:
            gw.feed([UartTx(0, rig.step(0.3))])
            for _ in range(250):
                rig.downlink(gw.sealed(wire.Drive(100, 0, wire.DriveMode.MANUAL)))
                gw.feed([UartTx(0, rig.step(0.01))])
            gw.feed([UartTx(0, rig.step(0.6))])
            rig.harness.memory()
            at = _symbol(elf, "softuart_lost") - RAM_START
            overflows += int.from_bytes(rig.harness.sram[at:at + 2], "little")
        finally:
            rig.close()
        sent += 250
        accepted += gw.of(wire.LinkSecurity)[-1].accepted
        bad += gw.of(wire.Telemetry)[-1].rx_bad
        assert len(gw.of(wire.ScanSlice)) > 10  # the A1 streamed meanwhile
    print(f"{build}: {sent - accepted} of {sent} SECURE frames lost, rx_bad {bad}, "
          f"{overflows} ring overflows")
    assert (accepted, bad, overflows) == (sent, 0, 0)
