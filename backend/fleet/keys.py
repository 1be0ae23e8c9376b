"""The key-expression layout of a fleet on Zenoh (docs/fleet.md, "Keys").

Everything lives under ``mirrorscan/<fleet>/``:

=====================================  ======================  ================================
key                                    what                    how
=====================================  ======================  ================================
``<robot>/points``                     new 3D points           put, binary (codec.encode_points)
``<robot>/planar``                     latest planar rotation  put, binary (codec.encode_points)
``<robot>/perception``                 obstacles and corridor  put, JSON
``<robot>/state``                      link, mode, telemetry,  put, JSON, 5 Hz and on change
                                       applied config, pose
``<robot>/events``                     the session's events    put, JSON, one per event
``<robot>/q/profile``                  the robot profile       queryable, JSON
``<robot>/q/config``                   current scan config     queryable, JSON
``<robot>/q/snapshot``                 recent points + state   queryable, binary + JSON
``<robot>/cmd/<command>``              commands (drive, mode,  put by a terminal, JSON
                                       config, e-stop)
``<robot>/alive``                      the robot is served     liveliness token
``_gateway/<name>/alive``              a gateway is up         liveliness token
=====================================  ======================  ================================

"e-stop all" is one put on ``mirrorscan/<fleet>/*/cmd/estop``: Zenoh routes it to every
gateway subscribed to a matching key. Fleet and robot names are single key chunks (no ``/``,
no wildcard or special characters) and robot names may not begin with ``_``.
"""

from __future__ import annotations

import re

ROOT = "mirrorscan"
GATEWAY_CHUNK = "_gateway"
#: A fleet, robot or gateway name: one Zenoh key chunk, kept to a safe alphabet.
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}")

DATA_TOPICS = ("points", "planar", "perception", "state", "events")
QUERIES = ("profile", "config", "snapshot")
#: The commands a gateway takes (cmd/<name>); codec.parse_command checks their arguments.
COMMANDS = (
    "estop",
    "reset_estop",
    "take_manual",
    "manual_setpoint",
    "engage_auto",
    "stop",
    "set_speed_cap",
    "set_config",
)


class KeyNameError(ValueError):
    """A fleet, robot or gateway name that is not one safe key chunk."""


def check_name(name: str, what: str = "robot") -> str:
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise KeyNameError(
            f"bad {what} name {name!r}: use 1-64 letters, digits, '-', '_' or '.', "
            f"starting with a letter or digit"
        )
    return name


def fleet_prefix(fleet: str) -> str:
    return f"{ROOT}/{check_name(fleet, 'fleet')}"


def robot_key(fleet: str, robot: str, topic: str) -> str:
    """``mirrorscan/<fleet>/<robot>/<topic>`` (topic may have several chunks: ``cmd/estop``)."""
    return f"{fleet_prefix(fleet)}/{check_name(robot)}/{topic}"


def robot_alive(fleet: str, robot: str) -> str:
    return robot_key(fleet, robot, "alive")


def gateway_alive(fleet: str, gateway: str) -> str:
    return f"{fleet_prefix(fleet)}/{GATEWAY_CHUNK}/{check_name(gateway, 'gateway')}/alive"


def command_key(fleet: str, robot: str, command: str) -> str:
    if command not in COMMANDS:
        raise ValueError(f"unknown command {command!r} (known: {', '.join(COMMANDS)})")
    return robot_key(fleet, robot, f"cmd/{command}")


def estop_all_key(fleet: str) -> str:
    return f"{fleet_prefix(fleet)}/*/cmd/estop"


def commands_of_fleet(fleet: str) -> str:
    """What a gateway subscribes to: every robot's commands (its own are picked out by name)."""
    return f"{fleet_prefix(fleet)}/*/cmd/*"


def liveliness_of_fleet(fleet: str) -> str:
    return f"{fleet_prefix(fleet)}/**"


def parse_liveliness(fleet: str, key: str) -> tuple[str, str] | None:
    """("robot", name) or ("gateway", name) for a liveliness key of this fleet, else None."""
    prefix = fleet_prefix(fleet) + "/"
    if not key.startswith(prefix):
        return None
    parts = key[len(prefix) :].split("/")
    if len(parts) == 2 and parts[1] == "alive" and not parts[0].startswith("_"):
        return "robot", parts[0]
    if len(parts) == 3 and parts[0] == GATEWAY_CHUNK and parts[2] == "alive":
        return "gateway", parts[1]
    return None


def parse_command(fleet: str, key: str) -> tuple[str, str] | None:
    """(robot, command) of a concrete command key of this fleet, else None."""
    prefix = fleet_prefix(fleet) + "/"
    if not key.startswith(prefix):
        return None
    parts = key[len(prefix) :].split("/")
    if len(parts) == 3 and parts[1] == "cmd":
        return parts[0], parts[2]
    return None
