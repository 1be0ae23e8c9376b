"""What can the user connect to? Serial ports (USB adapters, Bluetooth rfcomm, COM ports) and
the built-in simulator, each with a ready-to-use link URI and a human description."""
from __future__ import annotations

import glob
import os
from dataclasses import dataclass

from . import DEFAULT_URI


@dataclass(frozen=True)
class PortInfo:
    uri: str          # what to pass to open_link / the connect box
    device: str       # /dev/ttyUSB0, COM5, "" for the simulator
    description: str  # one line for a menu: "USB serial (CH340) — /dev/ttyUSB0"
    kind: str         # "sim", "usb", "bluetooth", "serial"


def _serial_uri(device: str) -> str:
    # serial:///dev/ttyUSB0 (absolute path → three slashes) or serial://COM5
    return f"serial://{device}"


def _kind(device: str, hwid: str) -> str:
    name = os.path.basename(device)
    if name.startswith("rfcomm") or "bluetooth" in hwid.lower() or "BTHENUM" in hwid.upper():
        return "bluetooth"
    if "USB" in hwid.upper():
        return "usb"
    return "serial"


def _describe(kind: str, device: str, text: str) -> str:
    text = "" if not text or text == "n/a" or text == os.path.basename(device) else text
    label = {"bluetooth": "Bluetooth serial", "usb": "USB serial", "serial": "serial port"}[kind]
    return f"{label} ({text}) — {device}" if text else f"{label} — {device}"


def list_ports(include_sim: bool = True) -> list[PortInfo]:
    """The simulator entry first (if wanted), then every serial port pyserial sees, plus any
    /dev/rfcomm* it missed (an HC-05 bound with `rfcomm bind`), sorted by device."""
    found: dict[str, PortInfo] = {}
    try:
        from serial.tools import list_ports as pyserial_ports

        comports = pyserial_ports.comports()
    except Exception:  # discovery is best effort; a broken sysfs must not break the menu
        comports = []
    for port in comports:
        hwid = port.hwid or ""
        kind = _kind(port.device, hwid)
        text = (
            port.description
            if port.description and port.description != "n/a"
            else (port.product or "")
        )
        if kind == "bluetooth" and not text:
            text = "HC-05 / rfcomm"
        found[port.device] = PortInfo(
            _serial_uri(port.device), port.device, _describe(kind, port.device, text), kind
        )
    for device in glob.glob("/dev/rfcomm*"):
        if device not in found:
            found[device] = PortInfo(_serial_uri(device), device,
                                     _describe("bluetooth", device, "HC-05 / rfcomm"), "bluetooth")
    ports = [found[d] for d in sorted(found)]
    if include_sim:
        ports.insert(
            0, PortInfo(DEFAULT_URI, "", "Virtual robot in the demo room (simulator)", "sim")
        )
    return ports
