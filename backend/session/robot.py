"""`RobotSession`: one robot's session, a thin facade over one part per concern.

As cflib's `Crazyflie` composes its subsystems, the session composes its parts and wires
them; each part keeps its own state and the session holds no logic of theirs:

    events              EventBus (events.py)            what happened, for logs and the GUI
    counters            Counters (stats.py)             what arrived, behind `stats()`
    wire                Wire (wire.py)                  frames out (sealed, spaced) and capture
    reports             RobotReports (reports.py)       pose, state bits, telemetry, errors
    scan_config         ConfigRoundTrip (config.py)     CONFIG_SET / CONFIG_APPLIED, retries
    dispatch            Dispatch (dispatch.py)          bytes → messages → their handlers
    perception_cadence  PerceptionCadence (...)         when perception runs, the latest verdict
    drive_cadence       DriveCadence (...)              HEARTBEAT, DRIVE (keep-alive, react), ESTOP
    rig                 RigSwitch (rig.py)              set_mount / set_profile between batches
    link_key            LinkKey (link_key.py)           the key store read again: rekey()

What stays here: the link's state and the robot's silence, the public commands and reads,
and the order in which the link's calls visit the parts.

Threads: everything for incoming data runs on the link's I/O thread (`on_bytes`, `on_tick`,
`on_link_state`); commands (`drive`, `estop`, `set_config`, `request`) may be called from any
thread; `snapshot()` hands copies to the GUI. The parts share one state lock (`_lock`) for
what another thread reads. Periodic output comes from `on_tick`, on the link's clock (so a
simulation at 20× real time gets its heartbeats at the right simulated times). On a `LinkHub`
(one I/O thread for a fleet) the session is ticked only when `on_tick` said something is due.

Nothing here is global: several sessions (one per robot) run side by side independently.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import fields, replace

from backend import protocol as p
from backend.control import Arbiter, DriveCommand, Mode
from backend.geometry import Mount
from backend.links import Link, LinkError, LinkState
from backend.perception import Perception, PerceptionResult
from backend.planar import PlanarRotations
from backend.points import PointBuffer
from backend.profile import RobotProfile
from backend.recording import CaptureWriter
from backend.session.api import SessionSnapshot
from backend.session.config import ConfigRoundTrip, ConfigState
from backend.session.dispatch import Dispatch
from backend.session.drive_cadence import DriveCadence
from backend.session.events import Event, EventBus
from backend.session.link_key import LinkKey
from backend.session.perception_cadence import PERCEPTION_PERIOD_S, PerceptionCadence
from backend.session.reports import RobotReports
from backend.session.rig import RigSwitch
from backend.session.stats import Counters, SessionStats, session_stats
from backend.session.timing import TIMER_SLACK_S
from backend.session.wire import Wire

SILENCE_LOST_S = 1.5            # no good frame for this long (link clock) → the robot is lost
DEFAULT_CAPACITY = 300_000      # points kept (about 20 min of the default sweep)


class RobotSession:
    """One robot: its link, decoder, points, state, counters, events and commands (it
    implements `backend.session.Session`, what the terminal uses)."""

    name: str
    mount: Mount
    profile: RobotProfile
    events: EventBus
    link: Link
    arbiter: Arbiter

    def __init__(self, link: Link, mount: Mount | None = None, name: str | None = None,
                 capacity: int = DEFAULT_CAPACITY, *, hub=None,
                 perception_period_s: float = PERCEPTION_PERIOD_S,
                 perception_idle_period_s: float | None = None,
                 profile: RobotProfile | None = None,
                 default_profile: RobotProfile | None = None, keys=None,
                 refuse_unsecured: bool = False):
        """`hub`: a `backend.links.hub.LinkHub` to start the link on instead of its own thread.
        `perception_period_s`: perception runs at least this often, and on new slices at most
        twice per period (default 0.1 s: 10–20 Hz); a fleet gateway may take e.g. 1 s.
        `perception_idle_period_s`: None (default) = perception always at that rate; a number
        = perception on demand: at `perception_period_s` (and after slice batches) only while
        a verdict is needed — the arbiter in AUTO, or a viewer holding `want_perception()` —
        otherwise only a floor update every `perception_idle_period_s` (e.g. 1 s for a fleet).
        On a hub, perception updates wait until the hub's I/O is caught up (`LinkHub.when_idle`),
        so they never sit in front of another robot's bytes.
        `profile`: the robot's size, rig, limits and clearance; else the link's own (the
        simulator's scene), else `default_profile` (the terminal's settings), else the demo
        robot's. `mount` overrides its rig.
        `keys`: a `backend.keystore.KeyStore`; if it holds a key for this robot (by name) the
        link is secured (docs/security.md): commands sealed, uplink opened, plain frames of a
        keyed robot refused (scans excepted: the firmware sends them plain).
        `refuse_unsecured`: `start()` refuses a robot without a key (LinkError, one line)."""
        self.link = link
        self.hub = hub
        # getattr: a link object need not derive from Link (test doubles, tools)
        profile = profile or getattr(link, "profile", None) or default_profile or RobotProfile()
        self.mount = mount or link.mount or profile.mount
        self.profile = replace(profile, mount=self.mount)
        self.name = name or link.uri
        self._lock = threading.Lock()           # the parts' state another thread reads
        self.link_key = LinkKey(self, keys)
        self.link_security = self.link_key.endpoint()
        self.refuse_unsecured = refuse_unsecured
        # the link and the robot's silence
        self._link_state = LinkState.CLOSED
        self._link_detail = ""
        self._silent = False
        self._last_frame_t: float | None = None
        self._now = 0.0
        #: False: DRIVE only on the 20 Hz tick (a verdict's reaction waits for it): comparisons
        self.drive_reactions = True
        # what is kept, one Perception and one Arbiter per robot
        self.events = EventBus()
        self.points = PointBuffer(capacity)
        self.planar = PlanarRotations()
        self.perception = Perception(self.profile.perception_params())
        self.arbiter = Arbiter(limits=self.profile.limits, auto=self.profile.auto_params(),
                               listener=self._on_control_event)
        # the parts
        self.perception_cadence = PerceptionCadence(self, perception_period_s,
                                                    perception_idle_period_s)
        self.counters = Counters(self._lock)
        self.wire = Wire(self)
        self.reports = RobotReports(self)
        self.scan_config = ConfigRoundTrip(self)
        self.drive_cadence = DriveCadence(self)
        self.dispatch = Dispatch(self)
        self.rig = RigSwitch(self)

    # -- lifecycle ----------------------------------------------------------------------
    def start(self) -> None:
        """Open the link and start its thread, or put it on the hub (LinkError if it cannot
        be opened)."""
        if self.refuse_unsecured and self.link_security is None:
            raise LinkError(f"refused: {self.name} is not paired (link not secured); pair it "
                            f"(Robot → Link keys…, or mirrorscan pair) or allow unsecured "
                            f"robots")
        if self.hub is not None:
            self.link.start(self, hub=self.hub)
        else:
            self.link.start(self)

    def stop(self) -> None:
        self.link.close()
        self.stop_capture()

    def start_capture(self, path, meta: dict | None = None) -> None:
        """Record every byte received and sent from now on (backend.recording format; a path
        ending in .mcap, or a writer such as backend.mcap_recorder's, records to MCAP). A writer
        with `on_messages(messages, t)` also gets each batch of decoded messages
        (`Wire.share_messages`)."""
        # The rig goes into the header so a replay reconstructs with the geometry used live.
        rig = {f.name: getattr(self.mount, f.name) for f in fields(self.mount) if f.init}
        meta = {"uri": self.link.uri, "name": self.name, "mount": rig,
                "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), **(meta or {})}
        if hasattr(path, "write"):
            self.wire.start_capture(path)
        elif str(path).lower().endswith(".mcap"):
            from backend.mcap_recorder import record_session
            record_session(self, path, meta)   # it starts this session's capture with its writer
        else:
            self.wire.start_capture(CaptureWriter(path, meta))

    def stop_capture(self) -> None:
        self.wire.stop_capture()

    # -- commands (any thread) ----------------------------------------------------------------
    def drive(self, speed_mm_s: int, turn_mrad_s: int) -> bool:
        """Drive by hand from a script: an explicit operator act, so it takes over (MANUAL)
        and sets the setpoint (refused during e-stop; stale after 500 ms without a new one)."""
        now = self.link.clock()
        if (self.arbiter.mode is not Mode.MANUAL
                and not self.arbiter.take_manual(now, "script drives by hand")):
            return False
        return self.arbiter.manual_setpoint(speed_mm_s, turn_mrad_s, now)

    def estop(self, engage: bool = True) -> None:
        """Latch (True) or release (False) the e-stop through the arbiter; ESTOP goes out at
        once."""
        if engage:
            self.arbiter.estop(self.link.clock(), reason="session")
        else:
            self.arbiter.reset_estop(self.link.clock())

    def set_config(self, config: p.ScanConfig) -> int:
        """Send CONFIG_SET; returns its config_id. It stays pending until the robot echoes it."""
        return self.scan_config.send(config)

    def request(self, what: int) -> None:
        """Ask the robot to send a message now (protocol.MsgType.CONFIG_APPLIED / TELEMETRY)."""
        self.wire.send(p.Request(int(what)))

    def set_mount(self, mount: Mount) -> None:
        """Use another rig geometry from now on (the user corrected the mounting). Points
        reconstructed with the old one are dropped rather than mixed with the new. Any thread:
        the link thread makes the switch between two batches, so no slice is half old, half new."""
        self.rig.new_mount = mount

    def set_profile(self, profile: RobotProfile) -> None:
        """Use another robot profile from now on (size, limits, clearance; its rig if it differs:
        see set_mount).  Any thread: the link thread makes the switch between two batches."""
        self.rig.new_profile = profile

    def rekey(self) -> None:
        """Read this robot's key from the key store again (paired, rotated or forgotten while
        connected; docs/security.md "Keys"): the link is secured, re-keyed or unsecured without
        a reconnect, on the link thread. The session also looks by itself when SECURE frames
        arrive that it cannot open (at most every KEY_LOOK_S): `mirrorscan pair` in a shell."""
        self.link_key.rekey()

    # -- perception and the drive hook (link thread; subclasses may stamp them: bench/timed.py)
    def update_perception(self, t: float) -> PerceptionResult:
        """One perception update at link time t: the rolling store plus the latest planar
        rotation, in the robot frame of the latest pose, the corridor along the last command."""
        return self.perception_cadence.update(t)

    def _publish_verdict(self, result: PerceptionResult) -> None:
        """The arbiter's input is ready (the corridor part of the update); the clustering
        behind `result.obstacles` follows on this thread (Perception.update)."""
        self.perception_cadence.publish(result)
        if self.drive_reactions:
            self.drive_cadence.react(result.t)

    def _send_drive(self, command: tuple[int, int, int], drive: DriveCommand, t: float) -> None:
        self.drive_cadence.send(command, drive, t)

    def drive_setpoint(self, t: float) -> tuple[int, int, int] | None:
        """The (speed_mm_s, turn_mrad_s, mode) to send at link time t, or None to send nothing.

        The single source of DRIVE commands: the arbiter's command (limits applied).  Sent in
        every mode but IDLE, zero included; in IDLE until at rest plus DRIVE_ZERO_TAIL_S.
        """
        return self.drive_cadence.setpoint(t)

    @property
    def perception_needed(self) -> bool:
        """True while perception runs at its full rate: always unless on demand
        (`perception_idle_period_s`), then in AUTO mode or while a viewer wants it."""
        return self.perception_cadence.needed

    def want_perception(self) -> Callable[[], None]:
        """A viewer (a panel showing obstacles, a monitor) wants verdicts at the full rate from
        now on; returns the function that says it no longer does. Any thread."""
        return self.perception_cadence.want()

    @property
    def perception_period_s(self) -> float:
        return self.perception_cadence.period_s

    @property
    def perception_idle_period_s(self) -> float | None:
        return self.perception_cadence.idle_period_s

    def _on_control_event(self, t: float, kind: str, text: str, data: dict) -> None:
        """Arbiter events onto the bus; e-stop transitions send ESTOP at once."""
        if kind == "mode":
            self.drive_cadence.on_mode(t, data)
            self.perception_cadence.on_mode(data)
            self._tick_soon()
        self.events.publish(Event(t, kind, text, dict(data)))

    # -- LinkSink (link thread) ------------------------------------------------------------
    def on_bytes(self, data: bytes, t: float) -> None:
        entered = time.perf_counter()
        self.wire.record_rx(data, t)
        self._now = t
        self.rig.apply()
        dispatch = self.dispatch
        messages = dispatch.decode(data, t)
        if not messages:
            return
        self._last_frame_t = t
        if self._silent:
            self._silent = False
            self._event("link", "robot frames again", t=t)
            self.perception_cadence.frames_again(t)
        slices = dispatch.route(messages, t)
        self.wire.share_messages(messages, t)
        if slices:
            self.counters.add_latency((time.perf_counter() - entered) * 1000.0)
            # New 3D data: the obstacle verdict follows at once, not at the next 10 Hz tick.
            self.perception_cadence.after_batch(entered, t)

    def on_tick(self, t: float) -> float:
        """Periodic work at link time t; returns the link time at which the session next has
        something due (the earliest of its parts' deadlines and the silence check), always a
        finite time — a `LinkHub` or a stream link ticks it then (see `LinkSink`)."""
        self._now = t
        self.rig.apply()
        self.link_key.look(t)
        self.wire.send_spaced(t)
        self.perception_cadence.tick(t)
        self.drive_cadence.tick(t)
        self.scan_config.retry(t)
        last = self._last_frame_t
        if (not self._silent and self._link_state is LinkState.CONNECTED and last is not None
                and t - last > SILENCE_LOST_S):
            self._silent = True
            self._event("link", f"no frame from the robot for {SILENCE_LOST_S:.1f} s", t=t)
            self.arbiter.link_lost(t, "robot silent")
        due = min(self.drive_cadence.due(), self.perception_cadence.next_t)
        for part_due in (self.wire.due(), self.scan_config.due()):
            if part_due is not None:
                due = min(due, part_due)
        if not self._silent and last is not None:
            due = min(due, last + SILENCE_LOST_S + 2 * TIMER_SLACK_S)
        return due

    def on_link_state(self, state: LinkState, detail: str) -> None:
        with self._lock:
            self._link_state = state
            self._link_detail = detail
        t = self.link.clock()
        if state is LinkState.CONNECTED:
            self._last_frame_t = t  # silence is counted from the (re)connection
            self._silent = False
        self._event("link", f"{state.value}: {detail}" if detail else state.value,
                    state=state.value)
        if state is LinkState.CONNECTED:
            self.request(p.MsgType.CONFIG_APPLIED)
        elif state in (LinkState.LOST, LinkState.RECONNECTING):
            self.arbiter.link_lost(t, f"link {state.value}")

    # -- wiring the parts use ---------------------------------------------------------------
    def _tick_soon(self) -> None:
        """Something due changed from another thread (a mode change): on a hub, which ticks
        the session only when it said something is due, ask for a tick now."""
        hub = self.hub
        if hub is not None:
            hub.request_tick(self.link)
        else:
            request = getattr(self.link, "request_tick", None)  # test doubles may lack it
            if callable(request):
                request()

    def _event(self, kind: str, text: str, t: float | None = None, **data) -> None:
        self.events.publish(Event(self.link.clock() if t is None else t, kind, text, data))

    def _forget_points(self) -> None:
        """Drop the points, the planar rotation, the tracks and the verdict (a new frame)."""
        self.points.clear()
        self.planar.clear()
        self.perception.reset()
        self.perception_cadence.result = None

    # -- reading (any thread) -------------------------------------------------------------------
    def stats(self) -> SessionStats:
        return session_stats(self)

    @property
    def link_state(self) -> LinkState:
        """The transport's state, but LOST while a connected robot has been silent > 1.5 s."""
        if self._link_state is LinkState.CONNECTED and self._silent:
            return LinkState.LOST
        return self._link_state

    def status(self) -> tuple:
        """(mode, robot_state, estop_engaged, drive, perception result): what a recorder samples,
        without the copies and percentiles of snapshot(). Any thread."""
        drive = self.drive_cadence
        with self._lock:
            return (self.arbiter.mode, self.reports.robot_state, drive.estop, drive.drive,
                    self.perception_cadence.result)

    def config_state(self) -> ConfigState:
        return self.scan_config.state()

    def snapshot(self, points: bool = True, max_age: float | None = None,
                 max_points: int | None = None) -> SessionSnapshot:
        """Copies for the GUI. `points=False` skips the point copy; `max_age` keeps only
        points newer than that many seconds of link clock; `max_points` strides them down to
        about that many (a view's level of detail, taken without copying the whole store)."""
        stats = self.stats()
        state = self.link_state
        reports, drive = self.reports, self.drive_cadence
        with self._lock:
            detail = self._link_detail
            if state is LinkState.LOST and self._link_state is LinkState.CONNECTED:
                detail = f"no frame for {stats.since_last_frame_s:.1f} s"
            telemetry, robot_state = reports.telemetry, reports.robot_state
            estop, command = drive.estop, drive.drive
        now = self._now
        return SessionSnapshot(
            name=self.name, uri=self.link.uri, t=now, link_state=state, link_detail=detail,
            since_last_frame_s=stats.since_last_frame_s,
            points=self.points.snapshot(max_age=max_age, now=now, max_points=max_points)
            if points else None,
            planar=self.planar.get(), pose=reports.pose, config=self.config_state(),
            telemetry=telemetry, robot_state=robot_state, estop_engaged=estop, drive=command,
            stats=stats, mode=self.arbiter.mode, perception=self.perception_cadence.result,
        )
