"""The fleet file (TOML) a gateway serves, and the Zenoh configuration built from it.

    fleet = "warehouse"                 # the fleet's name: keys are mirrorscan/<fleet>/…
    gateway = "gw-a"                    # this gateway's name (default: the host name)
    listen = ["tcp/127.0.0.1:7447"]     # Zenoh endpoints to listen on (default: this one)
    connect = []                        # endpoints to connect to (a router, other peers)
    zenoh_config = "zenoh-gw.json5"     # optional: a Zenoh config (auth, ACL, TLS), relative
                                        # to this file; listen/connect above still win
    publish_hz = 10                     # points / state publications per robot per second
    perception_idle_period_s = 1.0      # optional: perception on demand (full rate in AUTO or
                                        # MANUAL, else this floor; docs/links.md)

    [[robot]]
    name = "rover-1"                    # one key chunk (backend.fleet.keys)
    link = "sim://demo?seed=1"          # any link URI (docs/links.md)
    profile = "rover.toml"              # optional robot profile (docs/perception-control.md)
    key = "link-keys.json"              # optional: a key store with its link key (secure link)

Zenoh's multicast scouting is off unless the Zenoh config turns it on: a fleet's endpoints
are explicit. A problem is one line (FleetConfigError) naming the file and the field.
"""

from __future__ import annotations

import json
import socket
import tomllib
from dataclasses import dataclass
from pathlib import Path

from backend.fleet.keys import KeyNameError, check_name
from backend.profile import ProfileError, RobotProfile

DEFAULT_LISTEN = ("tcp/127.0.0.1:7447",)
MAX_PUBLISH_HZ = 50.0
_TOP = {
    "fleet",
    "gateway",
    "listen",
    "connect",
    "zenoh_config",
    "publish_hz",
    "perception_idle_period_s",
    "robot",
}
_ROBOT = {"name", "link", "profile", "key"}


class FleetConfigError(ValueError):
    """A fleet file that cannot be served; one line."""


@dataclass(frozen=True)
class RobotEntry:
    name: str
    link: str
    profile: RobotProfile | None = None
    key: Path | None = None


@dataclass(frozen=True)
class FleetConfig:
    fleet: str
    gateway: str
    robots: tuple[RobotEntry, ...]
    listen: tuple[str, ...] = DEFAULT_LISTEN
    connect: tuple[str, ...] = ()
    zenoh_config: Path | None = None
    publish_hz: float = 10.0
    source: str = "fleet file"
    perception_idle_period_s: float | None = None

    @classmethod
    def load(cls, path: str | Path) -> FleetConfig:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise FleetConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise FleetConfigError(f"{path}: not TOML: {exc}") from None
        return cls.from_dict(data, path.parent, str(path))

    @classmethod
    def from_dict(
        cls, data: dict, base: Path = Path("."), where: str = "fleet file"
    ) -> FleetConfig:
        unknown = sorted(set(data) - _TOP)
        if unknown:
            raise FleetConfigError(
                f"{where}: unknown field {unknown[0]!r} (known: {', '.join(sorted(_TOP))})"
            )
        try:
            fleet = check_name(data.get("fleet", ""), "fleet")
            gateway = check_name(data.get("gateway") or _host_name(), "gateway")
        except KeyNameError as exc:
            raise FleetConfigError(f"{where}: {exc}") from None
        listen = _endpoints(data, "listen", DEFAULT_LISTEN, where)
        connect = _endpoints(data, "connect", (), where)
        zenoh_config = None
        if data.get("zenoh_config") is not None:
            zenoh_config = (base / str(data["zenoh_config"])).resolve()
            if not zenoh_config.is_file():
                raise FleetConfigError(f"{where}: zenoh_config: no such file {str(zenoh_config)!r}")
        hz = data.get("publish_hz", 10.0)
        if isinstance(hz, bool) or not isinstance(hz, (int, float)) or not 0 < hz <= MAX_PUBLISH_HZ:
            raise FleetConfigError(
                f"{where}: publish_hz: expected a number in (0, {MAX_PUBLISH_HZ:g}], got {hz!r}"
            )
        idle = data.get("perception_idle_period_s")
        if idle is not None and (
            isinstance(idle, bool) or not isinstance(idle, (int, float)) or not 0 < idle <= 60
        ):
            raise FleetConfigError(
                f"{where}: perception_idle_period_s: expected seconds in (0, 60], got {idle!r}"
            )
        entries = data.get("robot", [])
        if not isinstance(entries, list) or not entries:
            raise FleetConfigError(f"{where}: no [[robot]] entries")
        robots = tuple(
            _robot(entry, base, f"{where}: robot {i + 1}") for i, entry in enumerate(entries)
        )
        names = [r.name for r in robots]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise FleetConfigError(f"{where}: robot name {twice[0]!r} appears twice")
        return cls(
            fleet,
            gateway,
            robots,
            listen,
            connect,
            zenoh_config,
            float(hz),
            where,
            None if idle is None else float(idle),
        )

    def zenoh(self):
        """The `zenoh.Config` of this gateway (zenoh imported here, not at module import)."""
        return zenoh_config(self.zenoh_config, self.listen, self.connect)


def zenoh_config(path: Path | str | None, listen=(), connect=()):
    """A `zenoh.Config`: the file's (json5) or the defaults, as a peer with multicast scouting
    off unless the file says otherwise; `listen`/`connect` endpoints override the file's."""
    import zenoh

    config = zenoh.Config.from_file(str(path)) if path is not None else zenoh.Config()
    raw = (
        json.loads(config.get_json("scouting/multicast/enabled") or "null")
        if path is not None
        else None
    )
    if path is None or raw is None:
        config.insert_json5("scouting/multicast/enabled", "false")
    if path is None:
        config.insert_json5("mode", '"peer"')
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return config


def _host_name() -> str:
    name = (
        "".join(c if c.isalnum() or c in "-_." else "-" for c in socket.gethostname()) or "gateway"
    )
    return name[:64] if name[0].isalnum() else "gw-" + name[:60]


def _endpoints(data: dict, key: str, default, where: str) -> tuple[str, ...]:
    value = data.get(key, list(default))
    if not isinstance(value, list) or not all(isinstance(v, str) and "/" in v for v in value):
        raise FleetConfigError(
            f'{where}: {key}: expected a list of Zenoh endpoints like "tcp/127.0.0.1:7447"'
        )
    return tuple(value)


def _robot(entry, base: Path, where: str) -> RobotEntry:
    if not isinstance(entry, dict):
        raise FleetConfigError(f"{where}: expected a table")
    unknown = sorted(set(entry) - _ROBOT)
    if unknown:
        raise FleetConfigError(
            f"{where}: unknown field {unknown[0]!r} (known: {', '.join(sorted(_ROBOT))})"
        )
    try:
        name = check_name(entry.get("name", ""))
    except KeyNameError as exc:
        raise FleetConfigError(f"{where}: {exc}") from None
    link = entry.get("link")
    if not isinstance(link, str) or "://" not in link:
        raise FleetConfigError(f"{where} ({name}): link: expected a link URI such as sim://demo")
    profile = None
    if entry.get("profile") is not None:
        try:
            profile = RobotProfile.load(base / str(entry["profile"]))
        except ProfileError as exc:
            raise FleetConfigError(f"{where} ({name}): {exc}") from None
    key = None
    if entry.get("key") is not None:
        # a key store file (backend.keystore, as `mirrorscan pair` writes it) holding this
        # robot's key under its name; the gateway then refuses to serve it unsecured
        key = (base / str(entry["key"])).resolve()
        if not key.is_file():
            raise FleetConfigError(f"{where} ({name}): key: no such file {str(key)!r}")
    return RobotEntry(name, link, profile, key)
