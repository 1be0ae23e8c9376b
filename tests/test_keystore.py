"""The terminal's key store, pairing over USB (the real firmware on simavr) and the session on
a keyed link (docs/security.md "Keys")."""
from __future__ import annotations

import os
import stat

import pytest

from backend import keystore as ks
from backend import protocol as wire
from backend.keystore import KeyStore, pair_robot
from backend.links.avr import AvrHarness, UartTx
from backend.security import parse_robot_eeprom


@pytest.fixture
def store(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "cfg"))
    return KeyStore()


def test_store_lives_in_the_xdg_config_dir_private(store, tmp_path):
    key = ks.generate_key()
    store.store("r1", key)
    assert store.path == tmp_path / "cfg" / "mirrorscan" / "link-keys.json"
    assert stat.S_IMODE(os.stat(store.path).st_mode) == 0o600
    assert stat.S_IMODE(os.stat(store.path.parent).st_mode) == 0o700
    assert KeyStore().key("r1") == key and KeyStore().names() == ["r1"]
    rotated = ks.generate_key()
    store.store("r1", rotated)
    assert store.key("r1") == rotated != key
    assert store.forget("r1") and store.key("r1") is None and not store.forget("r1")


def test_a_restarted_terminal_never_reuses_a_downlink_counter(store, monkeypatch):
    monkeypatch.setattr(ks, "COUNTER_BLOCK", 8)
    store.store("r1", ks.generate_key())
    used = []
    for _ in range(3):  # three terminal runs, each sending 20 frames (and "crashing")
        end = KeyStore(store.path).endpoint("r1")
        for i in range(20):
            used.append(end.seal(wire.Heartbeat(i, 0), i).counter)
    assert len(set(used)) == len(used) and used == sorted(used)


def test_a_damaged_store_is_a_one_line_error(store):
    store.path.parent.mkdir(parents=True)
    store.path.write_text("{not json")
    with pytest.raises(ks.KeyStoreError, match="cannot read the key store"):
        store.key("r1")


def test_pairing_over_usb_then_forgetting(firmware_elf, store):
    h = AvrHarness(firmware_elf)
    try:
        def write(data):
            h.uart_rx(data, start_cycle=h.cycle)

        def read(seconds):
            return b"".join(ev.data for ev in h.run_for(seconds) if isinstance(ev, UartTx))

        clock = lambda: h.time  # noqa: E731  (simulated time)
        key = ks.generate_key()
        epoch = pair_robot(write, read, key, clock=clock)
        store.store("bench", key)
        assert parse_robot_eeprom(h.memory()[1]) == (key, epoch + 1)
        assert pair_robot(write, read, bytes(32), clock=clock) == 0
        assert not parse_robot_eeprom(h.memory()[1])[0] or not any(
            parse_robot_eeprom(h.memory()[1])[0]
        )
    finally:
        h.close()


def test_session_uses_the_robots_key_and_reports_it(store):
    from backend.links import open_link
    from backend.session import RobotSession

    key = ks.generate_key()
    store.store("keyed", key)
    secured = RobotSession(
        open_link(f"sim://demo?seed=2&key={key.hex()}", speed="max"), name="keyed", keys=store
    )
    plain = RobotSession(open_link("sim://demo?seed=2", speed="max"), name="plain", keys=store)
    for s in (secured, plain):
        s.link.stop_at = 1.5
        s.start()
        assert s.link.wait(timeout=60)
        s.stop()
    a, b = secured.stats(), plain.stats()
    assert a.link_secured and a.link_accepted > 10 and sum(a.link_refused.values()) == 0
    assert a.frames > 10 and secured.config_state().applied is not None
    assert not b.link_secured and b.link_accepted == 0


def test_pair_command_lists_and_forgets(store, capsys):
    from app.main import main

    store.store("r1", ks.generate_key())
    assert main(["pair", "--list"]) == 0 and capsys.readouterr().out.split() == ["r1"]
    assert main(["pair", "r1", "--forget"]) == 0 and store.key("r1") is None
    assert main(["pair", "r1", "--port", "/dev/nonexistent-mirrorscan"]) == 1
    assert "mirrorscan pair:" in capsys.readouterr().err


@pytest.mark.parametrize("how", ["window", "shell"])
def test_pairing_a_connected_robot_secures_its_link_without_a_reconnect(store, how):
    """Paired while connected (docs/security.md "Keys"): the window calls session.rekey();
    `mirrorscan pair` in a shell only writes the key store, and the session looks there by
    itself once SECURE frames arrive that it cannot open. Either way the same session, never
    reconnected, ends up secured: its frames authenticate and the robot obeys a sealed DRIVE."""
    import time

    from backend.links import open_link
    from backend.session import RobotSession

    session = RobotSession(open_link("sim://demo?seed=3", speed=1), name="bot", keys=store)
    firmware = session.link.robot.firmware
    session.start()
    try:
        time.sleep(0.5)
        assert not session.stats().link_secured
        key = ks.generate_key()          # what pairing over USB does on both ends
        firmware.set_key(key, epoch=7)
        store.store("bot", key)
        store.note_epoch("bot", 7)
        if how == "window":
            session.rekey()
        deadline = time.monotonic() + 10
        while not session.stats().link_secured and time.monotonic() < deadline:
            time.sleep(0.05)
        assert session.stats().link_secured
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and firmware.motor_left == 0:
            session.drive(200, 0)
            time.sleep(0.1)
        stats = session.stats()
    finally:
        session.stop()
    assert firmware.motor_left != 0      # a sealed DRIVE, opened by the robot
    assert firmware.security.stats.accepted > 0 and stats.link_accepted > 0
    assert sum(firmware.security.stats.rejected.values()) == 0
