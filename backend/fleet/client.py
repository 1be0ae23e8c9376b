"""The terminal side of a fleet: `zenoh://` robots as sessions the window uses like local ones.

    zenoh://127.0.0.1:7447,127.0.0.1:7448/warehouse            the fleet (every robot found)
    zenoh://127.0.0.1:7447/warehouse/rover-1                   one robot
    zenoh://…/warehouse?config=terminal.json5                  a Zenoh config (auth, TLS)
    zenoh+tls://host:7447/warehouse?config=terminal.json5      TLS endpoints (tls/host:7447)

`FleetClient` has the `Gateway` interface (connect, disconnect, sessions, close), as
`backend.process.BackendProcess` has, and returns `FleetSession`s with the `RobotSession`
parts a terminal uses: the `backend.session.Session` protocol (name, mount, profile, events,
start/stop, snapshot, set_config, set_mount, set_profile, link_state,
link.clock()/running/state, the arbiter's commands), and perception.params and points. A URI
that is not zenoh:// is opened by a local `Gateway`, so one terminal mixes both.

Liveliness (keys.py): a robot whose token vanishes — its gateway died or let it go — is LOST
at once with the reason, its last picture kept; when the token is back its snapshot is
fetched again and it goes on. Commands are puts on `<robot>/cmd/<command>`; whether they are
accepted is the gateway's Zenoh access control's call (docs/fleet.md), and a command sent
while the robot is not alive is an error event, not silently lost.
"""

from __future__ import annotations

import functools
import math
import threading
import time
import zlib
from dataclasses import dataclass
from types import SimpleNamespace
from urllib.parse import parse_qsl, unquote, urlsplit

import numpy as np

from backend.control import DriveCommand, Mode
from backend.fleet import codec, keys
from backend.gateway import Gateway
from backend.geometry import Mount
from backend.links import LinkError, LinkState
from backend.perception import Corridor, Obstacle, Occupancy, PerceptionResult
from backend.planar import Scan
from backend.points import PointBuffer
from backend.profile import ProfileError, RobotProfile
from backend.protocol import ConfigField, ScanConfig, Telemetry
from backend.session import (
    DEFAULT_CAPACITY,
    ConfigState,
    Event,
    EventBus,
    SessionSnapshot,
    SessionStats,
)
from backend.sim.scene import SceneError, rig_from_dict

QUERY_TIMEOUT_S = 3.0
DISCOVERY_WAIT_S = 2.0  # how long `robot_uris` waits for the fleet's robots to show up


@dataclass(frozen=True)
class FleetUri:
    endpoints: tuple[str, ...]
    fleet: str
    robot: str | None
    config: str | None
    text: str


def parse_uri(uri: str) -> FleetUri:
    """The parts of a zenoh:// URI; LinkError (one line) if it is not one."""
    parts = urlsplit(uri.strip())
    protocol = {"zenoh": "tcp", "zenoh+tcp": "tcp", "zenoh+tls": "tls"}.get(parts.scheme)
    if protocol is None:
        raise LinkError(
            f"not a fleet URI: {uri!r} (expected zenoh://HOST:PORT[,HOST:PORT…]/FLEET[/ROBOT])"
        )
    hosts = [h for h in parts.netloc.split(",") if h]
    if not hosts or any(":" not in h for h in hosts):
        raise LinkError(
            f"{uri}: name the endpoints as HOST:PORT[,HOST:PORT…] (e.g. zenoh://127.0.0.1:7447/fleet)"
        )
    path = [unquote(p) for p in parts.path.split("/") if p]
    if not 1 <= len(path) <= 2:
        raise LinkError(f"{uri}: expected /FLEET or /FLEET/ROBOT after the endpoints")
    try:
        fleet = keys.check_name(path[0], "fleet")
        robot = keys.check_name(path[1]) if len(path) == 2 else None
    except keys.KeyNameError as exc:
        raise LinkError(f"{uri}: {exc}") from None
    query = dict(parse_qsl(parts.query))
    unknown = sorted(set(query) - {"config"})
    if unknown:
        raise LinkError(f"{uri}: unknown option {unknown[0]!r} (known: config)")
    return FleetUri(
        tuple(f"{protocol}/{h}" for h in hosts), fleet, robot, query.get("config"), uri.strip()
    )


def robot_uri(base: FleetUri, robot: str) -> str:
    scheme = "zenoh+tls" if base.endpoints[0].startswith("tls/") else "zenoh"
    hosts = ",".join(e.split("/", 1)[1] for e in base.endpoints)
    query = f"?config={base.config}" if base.config else ""
    return f"{scheme}://{hosts}/{base.fleet}/{robot}{query}"


class FleetClient:
    """One Zenoh session to a fleet; see the module docstring. `terminal`: this terminal's
    name in the commands it sends (for the gateways' logs; who may command is Zenoh's ACL)."""

    def __init__(self, uri: str, terminal: str = "terminal"):
        import zenoh

        from backend.fleet.config import zenoh_config

        self.base = parse_uri(uri)
        self.fleet = self.base.fleet
        self.terminal = terminal
        try:
            self.zenoh = zenoh.open(zenoh_config(self.base.config, (), self.base.endpoints))
        except Exception as exc:  # zenoh.ZError: a bad config file …
            raise LinkError(
                f"cannot open the fleet {self.fleet}: {' '.join(str(exc).split())}"
            ) from None
        self._lock = threading.Lock()
        self.alive: dict[str, bool] = {}  # robot → its token is there
        self.gateways: dict[str, bool] = {}  # gateway → its token is there
        self.changed = threading.Condition(self._lock)
        self._sessions: dict[str, FleetSession] = {}
        self._put = zenoh.SampleKind.PUT
        self._local: Gateway | None = (
            None  # a backend.gateway.Gateway for non-zenoh URIs, made when needed
        )
        self._liveliness = self.zenoh.liveliness().declare_subscriber(
            keys.liveliness_of_fleet(self.fleet), self._on_liveliness, history=True
        )

    # -- discovery -----------------------------------------------------------------------------
    def _on_liveliness(self, sample) -> None:
        parsed = keys.parse_liveliness(self.fleet, str(sample.key_expr))
        if parsed is None:
            return
        what, name = parsed
        up = sample.kind == self._put
        with self._lock:
            (self.alive if what == "robot" else self.gateways)[name] = up
            session = self._sessions.get(name) if what == "robot" else None
            self.changed.notify_all()
        if session is not None:
            session._set_alive(up)

    def robots(self) -> list[str]:
        with self._lock:
            return sorted(name for name, up in self.alive.items() if up)

    def wait_for(self, predicate, timeout: float) -> bool:
        """Wait until `predicate(client)` holds (checked on every liveliness change)."""
        deadline = time.monotonic() + timeout
        with self._lock:
            while True:
                self._lock.release()
                try:
                    if predicate(self):
                        return True
                finally:
                    self._lock.acquire()
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.changed.wait(min(left, 0.1))

    def robot_uris(self, wait: float = DISCOVERY_WAIT_S) -> list[str]:
        """The URI of every robot found (the one the URI names, if it names one); waits up to
        `wait` for the first, then a little for the others (tokens arrive together)."""
        if self.base.robot is not None:
            return [robot_uri(self.base, self.base.robot)]
        self.wait_for(lambda c: c.robots(), wait)
        time.sleep(0.2)
        return [robot_uri(self.base, name) for name in self.robots()]

    def discovered_uris(self) -> list[str]:
        """The URI of every robot alive now (no waiting: the connection bar's list)."""
        return [robot_uri(self.base, name) for name in self.robots()]

    def estop_all(self, reason: str = "operator: e-stop all") -> None:
        """E-stop every robot on every gateway of the fleet (one put on `*/cmd/estop`)."""
        self.zenoh.put(
            keys.estop_all_key(self.fleet),
            codec.dumps({"reason": reason, "terminal": self.terminal}),
        )

    def command(self, robot: str, command: str, **arguments) -> None:
        self.zenoh.put(
            keys.command_key(self.fleet, robot, command),
            codec.dumps({**arguments, "terminal": self.terminal}),
        )

    # -- the Gateway interface -----------------------------------------------------------------
    def connect(
        self,
        uri: str,
        *,
        name: str | None = None,
        mount=None,
        profile=None,
        default_profile=None,
        capacity: int = DEFAULT_CAPACITY,
        start: bool = True,
        **options,
    ):
        if not uri.strip().startswith("zenoh"):
            if self._local is None:
                self._local = Gateway()
            return self._local.connect(
                uri,
                name=name,
                mount=mount,
                profile=profile,
                default_profile=default_profile,
                capacity=capacity,
                start=start,
                **options,
            )
        target = parse_uri(uri)
        if target.fleet != self.fleet or target.robot is None:
            raise LinkError(
                f"{uri}: this terminal is on fleet {self.fleet!r}; name one of its robots "
                f"({', '.join(self.robots()) or 'none found yet'})"
            )
        with self._lock:
            if target.robot in self._sessions:
                raise LinkError(f"{target.robot} is open already")
        session = FleetSession(self, target.robot, uri, capacity)
        with self._lock:
            self._sessions[target.robot] = session
        if start:
            session.start()
        return session

    def disconnect(self, session) -> None:
        if not isinstance(session, FleetSession):
            if self._local is not None:
                self._local.disconnect(session)
            return
        with self._lock:
            if self._sessions.get(session.robot) is not session:
                return
            del self._sessions[session.robot]
        session.stop()

    @property
    def sessions(self) -> list:
        with self._lock:
            remote = list(self._sessions.values())
        return remote + (self._local.sessions if self._local is not None else [])

    def close(self) -> None:
        for session in self.sessions:
            self.disconnect(session)
        if self._local is not None:
            self._local.close()
        try:
            self._liveliness.undeclare()
        except Exception:
            pass
        self.zenoh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class FleetLink:
    """The robot's link as the terminal sees it: uri, clock(), running, state."""

    def __init__(self, session: FleetSession, uri: str):
        self._session = session
        self.uri = uri
        self.last_clock = 0.0

    def clock(self) -> float:
        """The robot's link clock: the newest state's, run on by the wall clock since."""
        s = self._session
        if s._state_at is None:
            return self.last_clock
        if s._alive and s._state.get("link_state") == "CONNECTED":
            return s._state.get("t", 0.0) + (time.monotonic() - s._state_at)
        return s._state.get("t", 0.0)

    @property
    def running(self) -> bool:
        return self._session._running

    @property
    def state(self) -> LinkState:
        return self._session.link_state


class FleetArbiter:
    """The arbiter's commands, as puts on the robot's command keys; stamped by the gateway."""

    def __init__(self, session: FleetSession):
        self._s = session

    def _send(self, command: str, **arguments) -> bool:
        s = self._s
        if not s._alive:
            s.events.publish(
                Event(s.link.clock(), "error", f"{command.replace('_', ' ')} not sent: {s._gone}")
            )
            return False
        s.client.command(s.robot, command, **arguments)
        return True

    def take_manual(self, now: float, reason: str | None = None) -> bool:
        return self._send("take_manual", **({"reason": reason} if reason else {}))

    def manual_setpoint(self, speed_mm_s: float, turn_mrad_s: float, now: float) -> bool:
        return self._send("manual_setpoint", speed_mm_s=speed_mm_s, turn_mrad_s=turn_mrad_s)

    def engage_auto(self, now: float, reason: str = "operator engaged AUTO") -> bool:
        return self._send("engage_auto", reason=reason)

    def stop(self, now: float, reason: str = "operator stop") -> bool:
        return self._send("stop", reason=reason)

    def estop(self, now: float, reason: str = "operator") -> None:
        self._send("estop", reason=reason)

    def reset_estop(self, now: float, reason: str = "operator reset the e-stop") -> bool:
        return self._send("reset_estop", reason=reason)

    def set_speed_cap(self, max_speed_mm_s: float) -> None:
        self._send("set_speed_cap", max_speed_mm_s=max_speed_mm_s)

    @property
    def mode(self) -> Mode:
        return Mode[self._s._state.get("mode", "IDLE")]


class FleetSession:
    """One robot of the fleet, fed by its Zenoh keys; see the module docstring. It implements
    `backend.session.Session`."""

    name: str
    mount: Mount
    profile: RobotProfile
    events: EventBus
    link: FleetLink
    arbiter: FleetArbiter

    def __init__(self, client: FleetClient, robot: str, uri: str, capacity: int):
        self.client, self.robot, self.name = client, robot, robot
        answer = self._query("profile")
        if answer is None:
            raise LinkError(
                f"robot {robot!r} of fleet {client.fleet!r} does not answer "
                f"(found: {', '.join(client.robots()) or 'none'})"
            )
        try:
            self.profile = RobotProfile.from_dict(
                codec.loads(answer[0], "profile")["profile"], f"{robot}'s profile"
            )
        except (codec.CodecError, ProfileError, KeyError) as exc:
            raise LinkError(f"{robot}: bad profile from the gateway: {exc}") from None
        self.mount = self.profile.mount
        self.perception = SimpleNamespace(params=self.profile.perception_params())
        self.events = EventBus()
        self.points = PointBuffer(capacity)
        self.link = FleetLink(self, uri)
        self.arbiter = FleetArbiter(self)
        self.received = {topic: 0 for topic in keys.DATA_TOPICS}  # publications taken, per topic
        self.state_gaps = 0  # state documents that never arrived (their seq skipped)
        self._lock = threading.Lock()
        self._state: dict = {}
        self._state_at: float | None = None
        self._planar: Scan | None = None
        self._perception: PerceptionResult | None = None
        self._occupancy: Occupancy | None = None
        self._alive = True
        self._running = False
        self._subscribers: list = []
        self.perception_received_at: float | None = None  # perf_counter of the newest (benches)
        self.perception_verdict_at: float | None = None

    def _key(self, topic: str) -> str:
        return keys.robot_key(self.client.fleet, self.robot, topic)

    def _query(self, what: str, parameters: str = ""):
        """(payload, attachment) of the first good reply, or None."""
        selector = self._key(f"q/{what}") + (f"?{parameters}" if parameters else "")
        for reply in self.client.zenoh.get(selector, timeout=QUERY_TIMEOUT_S):
            if reply.ok is not None:
                attachment = reply.ok.attachment
                return (
                    reply.ok.payload.to_bytes(),
                    attachment.to_bytes() if attachment is not None else None,
                )
        return None

    # -- life ----------------------------------------------------------------------------------
    def start(self) -> None:
        z = self.client.zenoh
        handlers = {
            "points": self._on_points,
            "planar": self._on_planar,
            "perception": self._on_perception,
            "state": self._on_state,
            "events": self._on_event,
        }
        self._subscribers = [
            z.declare_subscriber(self._key(topic), functools.partial(self._guard, topic, fn))
            for topic, fn in handlers.items()
        ]
        self._running = True
        self._catch_up()
        self.events.publish(
            Event(
                self.link.clock(),
                "link",
                f"{self.robot}: on fleet {self.client.fleet} "
                f"via gateway {self._state.get('gateway', '?')}",
            )
        )

    def stop(self) -> None:
        self._running = False
        for subscriber in self._subscribers:
            try:
                subscriber.undeclare()
            except Exception:
                pass
        self._subscribers = []

    def _catch_up(self) -> None:
        """The recent points and the state, so a late viewer sees something at once."""
        answer = self._query("snapshot")
        if answer is None:
            return
        payload, attachment = answer
        try:
            points, _ = codec.decode_points(payload)
        except codec.CodecError as exc:
            self.events.publish(Event(0.0, "error", f"{self.robot}: snapshot: {exc}"))
            return
        with self._lock:
            self.points.clear()
            self.points.append(points.xyz, points.t, points.sweep, points.kind)
        if attachment:
            self._on_state(attachment)

    def _set_alive(self, up: bool) -> None:
        if up == self._alive:
            return
        with self._lock:
            self._alive = up
        if up:
            self.events.publish(Event(self.link.clock(), "link", f"{self.robot}: served again"))
            if self._running:
                threading.Thread(
                    target=self._catch_up, name=f"catch up {self.robot}", daemon=True
                ).start()
        else:
            self.events.publish(
                Event(self.link.clock(), "link", f"{self.robot} lost: {self._gone}")
            )

    @property
    def _gone(self) -> str:
        """Why the robot is not alive. Asked when shown, not when its token went: a dead
        gateway's robot tokens and its own token vanish in no particular order."""
        gateway = self._state.get("gateway", "?")
        if not self.client.gateways.get(gateway, False):
            return f"gateway {gateway} is gone"
        return f"no longer served by gateway {gateway}"

    def _guard(self, topic: str, fn, sample) -> None:
        try:
            fn(sample.payload.to_bytes())
            self.received[topic] += 1
        except (codec.CodecError, KeyError, TypeError, ValueError, ProfileError, SceneError) as exc:
            self.events.publish(
                Event(self.link.clock(), "error", f"{self.robot}: bad {topic} publication: {exc}")
            )

    # -- what arrives --------------------------------------------------------------------------
    def _on_points(self, data: bytes) -> None:
        points, _ = codec.decode_points(data)
        self.points.append(points.xyz, points.t, points.sweep, points.kind)

    def _on_planar(self, data: bytes) -> None:
        points, rotation = codec.decode_points(data)
        xyz = points.xyz
        xyz.flags.writeable = False
        self._planar = Scan(xyz, float(points.t[0]) if len(points) else 0.0, rotation)

    def _on_state(self, data: bytes) -> None:
        state = codec.loads(data, "state")
        mount = rig_from_dict(state["mount"], f"{self.robot}'s rig")
        seq, last = state.get("seq"), self._state.get("seq")
        if isinstance(seq, int) and isinstance(last, int) and seq > last + 1:
            self.state_gaps += seq - last - 1
        with self._lock:  # a light state document keeps the stats of the last full one
            self._state, self._state_at = {**self._state, **state}, time.monotonic()
            self.mount = mount
        self.link.last_clock = state["t"]

    def _on_perception(self, data: bytes) -> None:
        self.perception_received_at = time.perf_counter()
        try:
            data = zlib.decompress(data)
        except zlib.error as exc:
            raise codec.CodecError(f"perception: not zlib data ({exc})") from None
        d = codec.loads(data, "perception")
        c, o = d["corridor"], d.get("occupancy")
        if o is not None:  # the image comes at most twice a second: else the last one
            grid = np.frombuffer(zlib.decompress(_b85decode(o["z85"])), np.uint8).reshape(
                o["shape"]
            )
            self._occupancy = Occupancy(grid, tuple(o["origin_xy"]), o["resolution_m"])
        elif self._occupancy is None:
            self._occupancy = Occupancy(np.zeros((1, 1), np.uint8), (0.0, 0.0), 0.05)
        result = PerceptionResult(
            obstacles=tuple(
                Obstacle(
                    x["id"],
                    tuple(x["lo"]),
                    tuple(x["hi"]),
                    tuple(x["centroid"]),
                    x["count"],
                    x["first_seen"],
                    x["last_seen"],
                    x["in_corridor"],
                )
                for x in d["obstacles"]
            ),
            corridor=Corridor(
                np.asarray(c["polygon"], np.float32).reshape(-1, 2),
                c["z_min"],
                c["z_max"],
                c["length_m"],
                c["turn_rad_per_m"],
                c["in_place"],
                c["reverse"],
            ),
            clearance_m=_inf(d["clearance_m"]),
            occupancy=self._occupancy,
            t=d["t"],
            pose=tuple(d["pose"]),
            params=self.perception.params,
            newest_t=-math.inf if d["newest_t"] is None else d["newest_t"],
            n_points=d["n_points"],
            n_voxels=d["n_voxels"],
        )
        self._perception = result
        self.perception_verdict_at = d.get("verdict_at")

    def _on_event(self, data: bytes) -> None:
        d = codec.loads(data, "event")
        self.events.publish(
            Event(float(d["t"]), str(d["kind"]), str(d["text"]), dict(d.get("data") or {}))
        )

    # -- what the terminal asks ----------------------------------------------------------------
    @property
    def link_state(self) -> LinkState:
        if not self._running:
            return LinkState.CLOSED
        if not self._alive:
            return LinkState.LOST
        name = str(self._state.get("link_state"))
        return LinkState[name] if name in LinkState.__members__ else LinkState.CONNECTING

    def snapshot(
        self, points: bool = True, max_age: float | None = None, max_points: int | None = None
    ) -> SessionSnapshot:
        with self._lock:
            state, alive = self._state, self._alive
        gone = "" if alive else self._gone
        t = state.get("t", 0.0)
        config = state.get("config") or {}
        stats = SessionStats(
            **{  # type: ignore[arg-type]
                k: (math.inf if v is None else v)
                for k, v in (state.get("stats") or {}).items()
                if k in SessionStats.__dataclass_fields__
            }
        )
        drive = state.get("drive") or {}
        telemetry = state.get("telemetry")
        detail = (
            state.get("link_detail", "waiting for the gateway's state")
            if alive
            else f"lost: {gone}"
        )
        return SessionSnapshot(
            name=self.name,
            uri=self.link.uri,
            t=t,
            link_state=self.link_state,
            link_detail=detail,
            since_last_frame_s=_inf(state.get("since_last_frame_s")),
            points=self.points.snapshot(max_age=max_age, now=t, max_points=max_points)
            if points
            else None,
            planar=self._planar,
            pose=tuple(state.get("pose", (0.0, 0.0, 0.0))),
            config=ConfigState(
                codec.config_from_dict(config["applied"]) if config.get("applied") else None,
                config.get("applied_id"),
                ConfigField.of(config.get("clamped", ())),
                {
                    int(k): codec.config_from_dict(v)
                    for k, v in (config.get("pending") or {}).items()
                },
                codec.config_from_dict(config["requested"]) if config.get("requested") else None,
            ),
            telemetry=Telemetry(**telemetry) if telemetry else None,
            robot_state=int(state.get("robot_state", 0)),
            estop_engaged=bool(state.get("estop_engaged", False)),
            drive=DriveCommand(
                int(drive.get("speed_mm_s", 0)),
                int(drive.get("turn_mrad_s", 0)),
                Mode[drive.get("mode", "IDLE")],
                str(drive.get("note", "")),
            ),
            stats=stats,
            mode=Mode[state.get("mode", "IDLE")],
            perception=self._perception,
        )

    def set_config(self, config: ScanConfig) -> int:
        self.arbiter._send("set_config", config=codec.config_to_dict(config))
        return 0

    def set_mount(self, mount: Mount) -> None:
        self._not_remote("changing the rig")

    def set_profile(self, profile: RobotProfile) -> None:
        self._not_remote("changing the robot profile")

    def _not_remote(self, what: str) -> None:
        self.events.publish(
            Event(
                self.link.clock(),
                "error",
                f"{what} is done in the fleet file of gateway {self._state.get('gateway', '?')}, "
                f"not from a terminal",
            )
        )


def _inf(value) -> float:
    return math.inf if value is None else float(value)


def _b85decode(text: str) -> bytes:
    import base64

    return base64.b85decode(text)
