"""Links by URI: `open_link("sim://demo")`, `open_link("serial:///dev/rfcomm0?baud=115200")` …

Each scheme maps to a class, imported lazily so that, e.g., the simulator's dependencies are
not loaded for a serial robot. A class provides `from_uri(uri, parts, options) -> Link`.
"""
from __future__ import annotations

import importlib
from urllib.parse import parse_qsl, urlsplit

from .base import Backoff, Link, LinkError, LinkSink, LinkState

SCHEMES: dict[str, str] = {
    "sim": "backend.links.sim:SimLink",            # built-in virtual robot
    "serial": "backend.links.serial_link:SerialLink",  # robot over USB serial / HC-05 rfcomm / COM
    "tcp": "backend.links.tcp:TcpLink",            # robot (or bridge) over TCP
    "rplidar": "backend.links.rplidar:RplidarLink",  # bare RPLIDAR A1 on USB, Slamtec protocol
    "replay": "backend.links.replay:ReplayLink",   # a raw capture played back as a robot
    "avr": "backend.links.avr:AvrLink",            # the real firmware on simavr
}

DEFAULT_URI = "sim://demo"

__all__ = ["open_link", "Link", "LinkError", "LinkSink", "LinkState", "Backoff", "SCHEMES", "DEFAULT_URI"]


def open_link(uri: str, **options) -> Link:
    """Create (not start) the link for `uri`. Query parameters and `options` are merged
    (keyword options win). Raises LinkError with a one-line message on a bad URI."""
    uri = uri.strip()
    # Bare device names are accepted as serial ports: "COM5", "/dev/ttyUSB0".
    if "://" not in uri:
        if uri.upper().startswith("COM") or uri.startswith("/dev/"):
            uri = "serial://" + uri
        else:
            raise LinkError(f"not a link URI: {uri!r} (expected e.g. sim://demo, serial:///dev/ttyUSB0, tcp://host:port)")
    parts = urlsplit(uri)
    target = SCHEMES.get(parts.scheme)
    if target is None:
        known = ", ".join(f"{s}://" for s in SCHEMES)
        raise LinkError(f"unknown link type {parts.scheme!r} in {uri!r} (known: {known})")
    module_name, class_name = target.split(":")
    try:
        cls = getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError) as exc:
        raise LinkError(f"{parts.scheme}:// links are not available: {exc}") from None
    merged = dict(parse_qsl(parts.query))
    merged.update({k: v for k, v in options.items() if v is not None})
    return cls.from_uri(uri, parts, merged)
