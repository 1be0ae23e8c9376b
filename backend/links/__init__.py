"""Links by URI: `open_link("sim://demo")`, `open_link("serial:///dev/rfcomm0?baud=115200")` …

Each scheme maps to a class, imported lazily so that, e.g., the simulator's dependencies are
not loaded for a serial robot. A class provides `from_uri(uri, parts, options) -> Link`.
"""
from __future__ import annotations

import importlib
from typing import NamedTuple
from urllib.parse import parse_qsl, urlsplit

from .base import Backoff, Link, LinkError, LinkSink, LinkState


class LinkType(NamedTuple):
    target: str    # "module:Class", imported when a link of this type is opened
    example: str   # a URI of this type, for --help and error messages
    what: str      # one line


# The one list of link types: open_link, `mirrorscan --help` and the docs' table follow it.
SCHEMES: dict[str, LinkType] = {
    "sim": LinkType(
        "backend.links.sim:SimLink",
        "sim://demo",
        "the built-in virtual robot (or sim://scene.json)",
    ),
    "serial": LinkType(
        "backend.links.serial_link:SerialLink",
        "serial:///dev/rfcomm0",
        "a robot over USB serial, an HC-05 (rfcomm) or serial://COM5",
    ),
    "tcp": LinkType(
        "backend.links.tcp:TcpLink", "tcp://HOST:PORT", "a robot or a serial-to-TCP bridge"
    ),
    "rplidar": LinkType(
        "backend.links.rplidar_link:RplidarLink",
        "rplidar:///dev/ttyUSB0",
        "a bare RPLIDAR A1 on USB (Slamtec protocol)",
    ),
    "replay": LinkType(
        "backend.links.replay:ReplayLink", "replay://capture.bin", "a raw capture played back"
    ),
    "avr": LinkType(
        "backend.links.avr:AvrLink",
        "avr://firmware/build/mirrorscan.elf",
        "the real firmware on simavr",
    ),
}

DEFAULT_URI = "sim://demo"

__all__ = [
    "open_link",
    "scheme_of",
    "Link",
    "LinkError",
    "LinkSink",
    "LinkState",
    "Backoff",
    "SCHEMES",
    "LinkType",
    "DEFAULT_URI",
]


def scheme_of(uri: str) -> str:
    """The link type of `uri` ("sim", "serial" …; bare device names are serial), or ""."""
    uri = uri.strip()
    if "://" in uri:
        return uri.split("://", 1)[0]
    return "serial" if uri.upper().startswith("COM") or uri.startswith("/dev/") else ""


def open_link(uri: str, **options) -> Link:
    """Create (not start) the link for `uri`. Query parameters and `options` are merged
    (keyword options win). Raises LinkError with a one-line message on a bad URI."""
    uri = uri.strip()
    # Bare device names are accepted as serial ports: "COM5", "/dev/ttyUSB0".
    if "://" not in uri:
        if scheme_of(uri) == "serial":
            uri = "serial://" + uri
        else:
            raise LinkError(
                f"not a link URI: {uri!r} (expected e.g. sim://demo, serial:///dev/ttyUSB0, tcp://host:port)"
            )
    parts = urlsplit(uri)
    target = SCHEMES.get(parts.scheme)
    if target is None:
        known = ", ".join(f"{s}://" for s in SCHEMES)
        raise LinkError(f"unknown link type {parts.scheme!r} in {uri!r} (known: {known})")
    module_name, class_name = target.target.split(":")
    try:
        cls = getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError) as exc:
        raise LinkError(f"{parts.scheme}:// links are not available: {exc}") from None
    merged = dict(parse_qsl(parts.query))
    merged.update({k: v for k, v in options.items() if v is not None})
    return cls.from_uri(uri, parts, merged)
