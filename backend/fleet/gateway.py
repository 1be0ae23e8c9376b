"""`mirrorscan-gateway FLEET.toml` — a headless gateway serving a fleet file's robots on Zenoh.

Each robot is a `RobotSession` in a `backend.gateway.Gateway` (serial:// and tcp:// robots on
one `LinkHub` thread), exactly as in the terminal's process. What this module adds is the
Zenoh side (key layout: backend/fleet/keys.py; docs/fleet.md):

* one publisher thread puts every robot's new points, planar rotation, perception and state
  `publish_hz` times a second; events are put as they happen (from the session's event bus);
* queryables answer a robot's profile, current config and a recent point snapshot;
* one subscriber takes the commands of the whole fleet and carries out those for its robots,
  stamped with the robot's own link clock (a terminal's clock is never trusted), each checked
  first (codec.parse_command): a bad one is a one-line error event, never a half-done command;
* liveliness tokens: one for the gateway, one per robot while it is served. A gateway that
  dies takes its tokens with it, so terminals see its robots lost.

Who may command is Zenoh's business, configured in the Zenoh config file the fleet file names
(user/password authentication, access control, TLS): docs/fleet.md, "Who may command".
Logs go to stderr; SIGTERM / SIGINT stop the robots (controlled stop), close the links and
exit 0. A robot whose link cannot be opened is retried every `RETRY_S`.
"""

from __future__ import annotations

import argparse
import functools
import logging
import signal
import sys
import threading
import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from backend.fleet import codec, keys
from backend.fleet.config import FleetConfig, FleetConfigError, RobotEntry
from backend.gateway import Gateway
from backend.links import LinkError
from backend.links.hub import LinkHub
from backend.perception import PerceptionResult
from backend.planar import Scan
from backend.profile import RobotProfile
from backend.session import Event, RobotSession

log = logging.getLogger("mirrorscan-gateway")
RETRY_S = 5.0  # a robot whose link failed to open is tried again this often
SNAPSHOT_MAX_AGE_S = 10.0  # what the snapshot query answers by default …
SNAPSHOT_MAX_POINTS = 100_000
STATE_EVERY = 2  # state documents every this many publish rounds (5 Hz at 10 Hz)
#: New verdicts are looked for this often and published at once (a verdict waiting for the
#: next 10 Hz round would reach the terminal 50 ms later on average).
VERDICT_POLL_S = 0.01
#: The occupancy image (the top view's) goes with a verdict at most this often.
OCCUPANCY_PERIOD_S = 0.5
STATS_EVERY = 5  # … of which every this many carries the stats (1 Hz)


def mount_dict(mount) -> dict:
    return RobotProfile(mount=mount).as_dict()["rig"]


def state_document(session: RobotSession, gateway: str, full: bool = True) -> dict:
    """The robot's state for the terminal. `full`: from a session snapshot, with the stats
    (counters, rates, latency percentiles: ≈ 2–10 ms, so once a second); otherwise the parts
    that change fast (mode, drive, pose, link, config), from the session's cheap accessors."""
    if full:
        snap = session.snapshot(points=False)
        t, link_state, detail, pose, telemetry = (
            snap.t,
            snap.link_state,
            snap.link_detail,
            snap.pose,
            snap.telemetry,
        )
        mode, robot_state, estop, drive = (
            snap.mode,
            snap.robot_state,
            snap.estop_engaged,
            snap.drive,
        )
        c = snap.config
    else:
        mode, robot_state, estop, drive, _ = session.status()
        link_state, c = session.link_state, session.config_state()
        # read-only attributes the session replaces whole (tuples, a frozen message)
        t, pose, telemetry, detail = (
            session._now,
            session.reports.pose,
            session.reports.telemetry,
            session._link_detail,
        )
    document = {
        "gateway": gateway,
        "t": t,
        "link_state": link_state.name,
        "link_detail": detail,
        "pose": list(pose),
        "config": {
            "applied": codec.config_to_dict(c.applied),
            "applied_id": c.applied_id,
            "clamped": list(c.clamped.names()),
            "requested": codec.config_to_dict(c.requested) if c.requested is not None else None,
            "pending": {str(k): codec.config_to_dict(v) for k, v in c.pending.items()},
        },
        "telemetry": None
        if telemetry is None
        else {n: getattr(telemetry, n) for n in telemetry._NAMES},
        "robot_state": robot_state,
        "estop_engaged": estop,
        "drive": {
            "speed_mm_s": drive.speed_mm_s,
            "turn_mrad_s": drive.turn_mrad_s,
            "mode": drive.mode.name,
            "note": drive.note,
        },
        "mode": mode.name,
        "mount": mount_dict(session.mount),
    }
    if full:
        document["since_last_frame_s"] = codec.finite(snap.since_last_frame_s)
        document["stats"] = {
            k: (codec.finite(v) if isinstance(v, float) else v)
            for k, v in snap.stats.as_dict().items()
        }
    return document


def perception_document(
    result: PerceptionResult, verdict_at: float | None = None, occupancy: bool = True
) -> dict:
    """The terminal's part of a perception update: obstacles, corridor and (`occupancy`) the
    occupancy image, not the planner's columns. Lengths to 0.1 mm, times to 1 µs.
    `verdict_at`: the gateway's perf_counter when the verdict was published (benches)."""
    c = result.corridor
    document = {
        "t": round(result.t, 6),
        "pose": _r4(result.pose),
        "clearance_m": codec.finite(result.clearance_m),
        "newest_t": codec.finite(result.newest_t),
        "n_points": result.n_points,
        "n_voxels": result.n_voxels,
        "verdict_at": verdict_at,
        "corridor": {
            "polygon": np.round(np.asarray(c.polygon, dtype=float), 4).tolist(),
            "z_min": c.z_min,
            "z_max": c.z_max,
            "length_m": c.length_m,
            "turn_rad_per_m": c.turn_rad_per_m,
            "in_place": c.in_place,
            "reverse": c.reverse,
        },
        "obstacles": [
            {
                "id": o.id,
                "lo": _r4(o.lo),
                "hi": _r4(o.hi),
                "centroid": _r4(o.centroid),
                "count": o.count,
                "first_seen": round(o.first_seen, 6),
                "last_seen": round(o.last_seen, 6),
                "in_corridor": o.in_corridor,
            }
            for o in result.obstacles
        ],
    }
    if occupancy:  # the image (mostly zeros): zlib'd, as base-85 text (JSON has no bytes)
        grid = result.occupancy
        document["occupancy"] = {
            "shape": list(grid.grid.shape),
            "origin_xy": _r4(grid.origin_xy),
            "resolution_m": grid.resolution_m,
            "z85": _b85(zlib.compress(grid.grid.astype("uint8").tobytes(), 1)),
        }
    return document


def _r4(values) -> list[float]:
    """A few metres rounded to 0.1 mm (JSON text stays short)."""
    return [round(float(v), 4) for v in values]


def _b85(data: bytes) -> str:
    import base64

    return base64.b85encode(data).decode("ascii")


def event_document(event: Event) -> dict:
    return {"t": event.t, "kind": event.kind, "text": event.text, "data": event.data}


class _Served:
    """One robot on Zenoh: its session, publishers, queryables, token and publish cursors."""

    def __init__(self, owner: FleetGateway, entry: RobotEntry, session: RobotSession):
        z, fleet, name = owner.zenoh, owner.config.fleet, entry.name
        self.entry, self.session = entry, session
        self.pub = {
            topic: z.declare_publisher(keys.robot_key(fleet, name, topic))
            for topic in keys.DATA_TOPICS
        }
        self.queryables = [
            z.declare_queryable(
                keys.robot_key(fleet, name, f"q/{what}"),
                functools.partial(owner.answer, self, what),
            )
            for what in keys.QUERIES
        ]
        self.appended = session.points.appended
        self.planar: Scan | None = None
        self.perception: PerceptionResult | None = None
        self.rounds = 0
        self.state_seq = 0
        self.occupancy_due = 0.0
        self._unsubscribe = session.events.subscribe(self._on_event)
        self.token = z.liveliness().declare_token(keys.robot_alive(fleet, name))

    def _on_event(self, event: Event) -> None:
        try:
            self.pub["events"].put(codec.dumps(event_document(event)))
        except Exception as exc:  # a closed publisher (shutting down) must not fail the link thread
            log.debug("event not published: %s", exc)

    def close(self) -> None:
        self._unsubscribe()
        entities: list[Any] = [self.token, *self.queryables, *self.pub.values()]
        for entity in entities:
            try:
                entity.undeclare()
            except Exception:
                pass


class FleetGateway:
    """Serves `config`'s robots on a Zenoh session opened from `config.zenoh()`."""

    def __init__(self, config: FleetConfig, gateway: Gateway | None = None):
        import zenoh

        self.config = config
        self.gateway = gateway or Gateway(
            hub=LinkHub(tick_period_s=0.02),
            perception_idle_period_s=config.perception_idle_period_s,
        )
        self.zenoh = zenoh.open(config.zenoh())
        self._lock = threading.Lock()
        self.served: dict[str, _Served] = {}
        self._waiting: dict[str, float] = {}  # robots whose link failed → next try (monotonic)
        self._stop = threading.Event()
        self.commands_taken = 0
        self.commands_refused = 0
        self._token = self.zenoh.liveliness().declare_token(
            keys.gateway_alive(config.fleet, config.gateway)
        )
        self._commands = self.zenoh.declare_subscriber(
            keys.commands_of_fleet(config.fleet), self._on_command
        )
        for entry in config.robots:
            self._open(entry)
        self._thread = threading.Thread(target=self._run, name="fleet publisher", daemon=True)
        self._thread.start()
        log.info(
            "serving fleet %r as gateway %r: %d robots, listening on %s",
            config.fleet,
            config.gateway,
            len(config.robots),
            ", ".join(config.listen) or "(nothing)",
        )

    # -- robots ------------------------------------------------------------------------------
    def _open(self, entry: RobotEntry) -> None:
        options: dict[str, Any] = {}
        if entry.key is not None:   # a keyed robot: sealed commands, never served unsecured
            from backend.keystore import KeyStore

            options = {"keys": KeyStore(entry.key), "refuse_unsecured": True}
        try:
            session = self.gateway.connect(
                entry.link, name=entry.name, profile=entry.profile, **options
            )
        except LinkError as exc:
            log.error(
                "%s: cannot open %s: %s; trying again in %.0f s",
                entry.name,
                entry.link,
                exc,
                RETRY_S,
            )
            self._waiting[entry.name] = time.monotonic() + RETRY_S
            return
        with self._lock:
            self.served[entry.name] = _Served(self, entry, session)
        self._waiting.pop(entry.name, None)
        log.info("%s: serving %s", entry.name, entry.link)

    def _retry(self) -> None:
        now = time.monotonic()
        for entry in self.config.robots:
            due = self._waiting.get(entry.name)
            if due is not None and due <= now:
                self._open(entry)

    # -- publishing ----------------------------------------------------------------------------
    def _run(self) -> None:
        """Every VERDICT_POLL_S: new verdicts (perception) go out; every 1/publish_hz: points,
        planar rotation and (every STATE_EVERY rounds) the state."""
        period = 1.0 / self.config.publish_hz
        next_round = next_poll = time.monotonic()
        while not self._stop.is_set():
            with self._lock:
                robots = list(self.served.values())
            full = time.monotonic() >= next_round
            for robot in robots:
                try:
                    self._publish_verdict(robot)
                    if full:
                        self._publish(robot)
                except Exception as exc:  # one robot's bad round must not stop the others'
                    if self._stop.is_set():
                        return
                    log.exception("%s: publishing failed: %s", robot.entry.name, exc)
            if full:
                next_round = max(next_round + period, time.monotonic())
                if self._waiting:
                    self._retry()
            next_poll = max(next_poll + VERDICT_POLL_S, time.monotonic())
            self._stop.wait(max(0.0, min(next_poll, next_round) - time.monotonic()))

    def _publish_verdict(self, robot: _Served) -> None:
        session = robot.session
        result = session.status()[4]
        if result is not None and result is not robot.perception:
            robot.perception = result
            now = time.monotonic()
            image = now >= robot.occupancy_due
            if image:
                robot.occupancy_due = now + OCCUPANCY_PERIOD_S
            published = session.perception_cadence.verdict_published
            document = perception_document(result, published, image)
            robot.pub["perception"].put(zlib.compress(codec.dumps(document), 1))

    def _publish(self, robot: _Served) -> None:
        session = robot.session
        store = session.points
        appended = store.appended
        new = appended - robot.appended
        if new > 0:
            robot.appended = appended
            robot.pub["points"].put(codec.encode_points(store.newest(min(new, store.capacity))))
        scan = session.planar.get()
        if scan is not None and scan is not robot.planar:
            robot.planar = scan
            robot.pub["planar"].put(codec.encode_points(_scan_points(scan), rotation=scan.rotation))
        robot.rounds += 1
        if robot.rounds % STATE_EVERY == 1 or STATE_EVERY == 1:
            full = robot.rounds % (STATE_EVERY * STATS_EVERY) == 1
            document = state_document(session, self.config.gateway, full)
            document["seq"] = robot.state_seq = robot.state_seq + 1  # a terminal counts gaps
            robot.pub["state"].put(codec.dumps(document))

    # -- queries -------------------------------------------------------------------------------
    def answer(self, robot: _Served, what: str, query) -> None:
        key = keys.robot_key(self.config.fleet, robot.entry.name, f"q/{what}")
        try:
            if what == "profile":
                payload = codec.dumps(
                    {
                        "profile": robot.session.profile.as_dict(),
                        "uri": robot.entry.link,
                        "gateway": self.config.gateway,
                    }
                )
            elif what == "config":
                payload = codec.dumps(
                    {"applied": codec.config_to_dict(robot.session.config_state().applied)}
                )
            else:
                params = query.parameters
                max_age = _parameter(params, "max_age", SNAPSHOT_MAX_AGE_S, 0.0, 3600.0)
                max_points = int(
                    _parameter(params, "max_points", SNAPSHOT_MAX_POINTS, 1, 1_000_000)
                )
                session = robot.session
                points = session.points.snapshot(max_age=max_age, max_points=max_points)
                payload = codec.encode_points(points)
                query.reply(
                    key,
                    payload,
                    attachment=codec.dumps(state_document(session, self.config.gateway)),
                )
                return
            query.reply(key, payload)
        except Exception as exc:
            query.reply_err(f"{what}: {type(exc).__name__}: {exc}")

    # -- commands ------------------------------------------------------------------------------
    def _on_command(self, sample) -> None:
        parsed = keys.parse_command(self.config.fleet, str(sample.key_expr))
        if parsed is None:
            return
        name, command = parsed
        with self._lock:
            targets = (
                list(self.served.values())
                if name == "*"
                else [r for r in (self.served.get(name),) if r]
            )
        if not targets:
            return  # another gateway's robot
        if name == "*" and command != "estop":
            return  # only the e-stop goes to a whole fleet at once
        try:
            if command not in keys.COMMANDS:
                raise codec.CodecError(f"unknown command {command!r}")
            args = codec.parse_command(command, sample.payload.to_bytes())
        except codec.CodecError as exc:
            self.commands_refused += 1
            log.warning("%s: command refused: %s", name, exc)
            for robot in targets:
                robot.session.events.publish(
                    Event(
                        robot.session.link.clock(),
                        "error",
                        f"fleet command {command} refused: {exc}",
                    )
                )
            return
        for robot in targets:
            try:
                self._carry_out(robot, command, args)
            except (ValueError, LinkError) as exc:  # e.g. a config the link cannot send now
                self.commands_refused += 1
                log.warning("%s: %s failed: %s", robot.entry.name, command, exc)
                robot.session.events.publish(
                    Event(
                        robot.session.link.clock(),
                        "error",
                        f"fleet command {command} failed: {exc}",
                    )
                )
        self.commands_taken += 1

    def _carry_out(self, robot: _Served, command: str, args: dict) -> None:
        session = robot.session
        arbiter, now = session.arbiter, session.link.clock()
        by = args["terminal"]
        reason = args.get("reason")
        if command == "manual_setpoint":
            arbiter.manual_setpoint(args["speed_mm_s"], args["turn_mrad_s"], now)
            return
        if command == "set_speed_cap":
            arbiter.set_speed_cap(args["max_speed_mm_s"])
        elif command == "set_config":
            session.set_config(args["config"])
        elif command == "estop":
            arbiter.estop(now, reason=f"{reason or 'operator'} ({by}, over the fleet)")
        elif command in ("take_manual",):
            arbiter.take_manual(now, reason=reason or f"operator ({by})")
        else:  # engage_auto, stop, reset_estop: (now, reason)
            getattr(arbiter, command)(now, reason or f"operator ({by})")
        log.info("%s: %s from %s", robot.entry.name, command.replace("_", " "), by)

    # -- life ----------------------------------------------------------------------------------
    def close(self) -> None:
        """Stop publishing, stop the robots that move (controlled stop), close everything."""
        self._stop.set()
        self._thread.join(5.0)
        with self._lock:
            robots, self.served = list(self.served.values()), {}
        for robot in robots:
            session = robot.session
            if session.arbiter.mode.name in ("AUTO", "MANUAL"):
                session.arbiter.stop(session.link.clock(), "the gateway is closing")
            robot.close()
        for entity in (self._commands, self._token):
            try:
                entity.undeclare()
            except Exception:
                pass
        self.gateway.close()
        self.zenoh.close()
        log.info("closed: %d robots stopped and disconnected", len(robots))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _scan_points(scan):
    import numpy as np

    from backend.points import KIND_PLANAR, PointSet

    n = len(scan.xyz)
    return PointSet(
        np.asarray(scan.xyz, np.float32),
        np.full(n, scan.t),
        np.full(n, scan.rotation, np.uint32),
        np.full(n, KIND_PLANAR, np.uint8),
    )


def _parameter(params, name: str, default: float, lo: float, hi: float) -> float:
    text = params.get(name) if params is not None else None
    if text is None:
        return default
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{name}={text!r} is not a number") from None
    if not lo <= value <= hi:
        raise ValueError(f"{name}={value:g} is outside {lo:g}…{hi:g}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mirrorscan-gateway",
        description="Serve a fleet file's robots on Eclipse Zenoh (docs/fleet.md).",
    )
    parser.add_argument(
        "fleet_file", metavar="FLEET.toml", help="the fleet: name, robots, endpoints"
    )
    parser.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help="listen on this Zenoh endpoint instead of the file's (tcp/127.0.0.1:7447); repeatable",
    )
    parser.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="connect to this Zenoh endpoint (a router, another peer); repeatable",
    )
    parser.add_argument(
        "--zenoh-config", metavar="FILE", help="a Zenoh config (json5: auth, access control, TLS)"
    )
    parser.add_argument(
        "--verbose", action="store_true", help="log every command (default: not drive setpoints)"
    )
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        stream=sys.stderr,
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(name)s: %(levelname)s: %(message)s",
    )
    try:
        config = FleetConfig.load(args.fleet_file)
        changes: dict[str, Any] = {}
        if args.listen:
            changes["listen"] = tuple(args.listen)
        if args.connect:
            changes["connect"] = tuple(args.connect)
        if args.zenoh_config:
            path = Path(args.zenoh_config).resolve()
            if not path.is_file():
                raise FleetConfigError(f"--zenoh-config: no such file {str(path)!r}")
            changes["zenoh_config"] = path
        if changes:
            from dataclasses import replace

            config = replace(config, **changes)
    except FleetConfigError as exc:
        print(f"mirrorscan-gateway: {exc}", file=sys.stderr)
        return 2
    try:
        import zenoh  # noqa: F401
    except ImportError:
        print(
            "mirrorscan-gateway: Eclipse Zenoh is not installed: pip install 'mirrorscan[fleet]'",
            file=sys.stderr,
        )
        return 2
    stop = threading.Event()

    def on_signal(signum, _frame) -> None:
        log.info("%s: closing", signal.Signals(signum).name)
        stop.set()

    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, on_signal)
    try:
        served = FleetGateway(config)
    except Exception as exc:  # zenoh.ZError: an endpoint in use, a bad config …
        print(f"mirrorscan-gateway: cannot start: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    try:
        while not stop.wait(0.5):
            pass
    finally:
        served.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
