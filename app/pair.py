"""``mirrorscan pair`` — give a robot its link key over USB, rotate it, forget it.

    mirrorscan pair NAME --port /dev/ttyACM0     pair (or rotate: a new key replaces the old)
    mirrorscan pair NAME --port /dev/ttyACM0 --forget   the robot forgets its key, and so do we
    mirrorscan pair NAME --forget                 only the terminal forgets (robot lost)
    mirrorscan pair --list                        the paired robots

NAME is the robot's name in the terminal (its link URI unless named otherwise). The key goes
over the Uno's USB port only (the A1 unplugged from D0, as for flashing; docs/security.md),
never over the Bluetooth link, and is stored in the key store (backend/keystore.py).
"""
from __future__ import annotations

import argparse
import sys

from backend.keystore import KeyStore, KeyStoreError, generate_key, pair_robot


def main(argv) -> int:
    ap = argparse.ArgumentParser(prog="mirrorscan pair", description=__doc__.split("\n\n")[0])
    ap.add_argument("name", nargs="?", help="the robot's name in the terminal")
    ap.add_argument("--port", help="the robot's USB serial port (e.g. /dev/ttyACM0)")
    ap.add_argument(
        "--forget", action="store_true", help="forget the key (on the robot too with --port)"
    )
    ap.add_argument("--list", action="store_true", help="list the paired robots")
    args = ap.parse_args(argv)
    store = KeyStore()
    try:
        if args.list:
            for name in store.names():
                print(name)
            return 0
        if not args.name:
            ap.error("a robot NAME is needed (or --list)")
        if args.port:
            key = bytes(32) if args.forget else generate_key()
            epoch = _pair_over_usb(args.port, key)
            if not args.forget:
                store.store(args.name, key)
                store.note_epoch(args.name, epoch)
                print(f"mirrorscan: {args.name} paired (robot epoch {epoch}); key in {store.path}")
                return 0
        elif not args.forget:
            ap.error("--port is needed to pair (the key goes over USB only)")
        found = store.forget(args.name)
        print(f"mirrorscan: {args.name} {'forgotten' if found else 'was not paired'}")
        return 0
    except (KeyStoreError, TimeoutError, OSError) as exc:
        print(f"mirrorscan pair: {exc}", file=sys.stderr)
        return 1


def _pair_over_usb(port: str, key: bytes) -> int:
    import serial  # pyserial, a dependency already

    with serial.Serial(port, 115200, timeout=0) as s:  # opening resets the Uno (DTR)
        def read(seconds: float) -> bytes:
            s.timeout = seconds
            return s.read(4096)
        return pair_robot(s.write, read, key, timeout_s=8.0)
