"""One robot's session: bytes from its link → messages → points and state; commands back.

`RobotSession` is the link's sink. Everything it does for incoming data runs on the link's
I/O thread (`on_bytes`, `on_tick`, `on_link_state`); commands (`drive`, `estop`,
`set_config`, `request`) may be called from any thread; `snapshot()` hands copies to the GUI.

    bytes ─► protocol.Decoder ─► ScanSlice   ─► Mount.odom_points_from_samples (pose folded in) ─► PointBuffer
                                 PlanarScan  ─► (per rotation, on first read) planar_from_samples ─► to_odom ─► PlanarRotations
                                 ConfigApplied / Heartbeat / Telemetry / Odometry / Error ─► state, events

Periodic output comes from `on_tick`, on the link's clock (so a simulation at 20× real time
gets its heartbeats at the right simulated times): HEARTBEAT every 200 ms; perception
(`backend.perception`) over the rolling store and the latest planar scan at 10 Hz; DRIVE at
20 Hz from the session's `arbiter` (`backend.control`, the one place of takeover arbitration)
in every mode but IDLE, zero speed included, and for 0.5 s after an IDLE stop — so the robot's
own 500 ms watchdog stops it when the gateway or the link dies. Between two of those ticks, a
verdict that makes the command react — slower, a stop, a new block — sends its DRIVE at once,
on the verdict's thread, before the clustering behind the obstacle boxes runs (`_react`).
Rate limits: a reaction comes at least one DRIVE frame's time on the wire (at the link's baud)
after the previous DRIVE and DRIVE_REACT_GAP_S after the previous reaction; a keep-alive due
less than DRIVE_REACT_GAP_S after a reaction is left out (the reaction said it). The 20 Hz
stream stays the keep-alive, on its own cadence.

On a `LinkHub` (one I/O thread for a fleet) the session is ticked only when `on_tick` said
something is due, and its perception updates wait for `hub.when_idle` (no port with bytes
waiting). `perception_idle_period_s` makes perception on demand: the full rate in AUTO or
while a viewer holds `want_perception()`, a floor otherwise.

Nothing here is global: several sessions (one per robot) run side by side independently.
"""
from __future__ import annotations

import collections
import math
import random
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

from backend import protocol as p
from backend.control import WIRE_MODE, Arbiter, DriveCommand, Mode
from backend.geometry import Mount, MoveDirection
from backend.keystore import KeyStoreError
from backend.links import Link, LinkError, LinkState
from backend.links.base import StreamLink
from backend.loss_bursts import LossBurstDetector
from backend.observers import Caller
from backend.perception import Perception, PerceptionResult, with_planar
from backend.planar import PlanarRotations, Scan
from backend.points import KIND_MIRRORED, PointBuffer, PointSet
from backend.profile import RobotProfile
from backend.recording import RX, TX, CaptureWriter

HEARTBEAT_PERIOD_S = 0.200
DRIVE_PERIOD_S = 0.050          # 20 Hz, inside the protocol's 10–25 Hz
DRIVE_ZERO_TAIL_S = 0.5         # keep sending the stop this long after the setpoint returns to zero
DRIVE_REACT_GAP_S = 0.010       # reacting DRIVEs (_react) this far apart, and from the next keep-alive
DRIVE_REACT_TURN_MRAD_S = 50    # a turn this far off the last DRIVE's is a new arc (steering round)
PERCEPTION_PERIOD_S = 0.100     # perception runs at least this often (link clock) …
PERCEPTION_MIN_GAP_S = 0.050    # … and on every slice batch, but not closer together than this
ESTOP_REPEAT_S = 0.5            # ESTOP is repeated this often until the robot reports it latched
SILENCE_LOST_S = 1.5            # no good frame for this long (link clock) → the robot is lost
SILENT_PERCEPTION_PERIOD_S = 1.0  # the floor while the robot is lost: only ageing changes the store
CONFIG_RETRY_S = 0.5            # resend an unacknowledged CONFIG_SET after this long …
CONFIG_TRIES = 4                # … this many times in all, then report it unacknowledged
DEFAULT_CAPACITY = 300_000      # points kept (about 20 min of the default sweep)
LATENCY_WINDOW = 1000           # batches kept for latency percentiles
RATE_WINDOW_S = 2.0             # slices/s and samples/s over this much link clock
EVENTS_KEPT = 500

_CDEG = math.pi / 18000.0       # centidegrees → radians
_Q6 = math.pi / (180.0 * 64.0)  # 1/64 degree → radians
_Q6_F32 = np.float32(_Q6)
_MM_F32 = np.float32(0.001)
WRONG_KEY_AFTER = 10           # bad tags, none opened: the session says the key looks wrong
KEY_LOOK_S = 1.0               # SECURE frames it cannot open: the session reads the key store again
SECURE_SPACING_S = 0.010        # SECURE frames this far apart: the MCU opens one at a time (docs/security.md)
_TIMER_SLACK_S = 1e-6           # link clocks advance in float steps of 0.01: 0.6 may be 0.59999…
# Bytes a plain SCAN_SLICE frame costs besides its samples: framing (8) + slice header (10).
_SLICE_FRAME_OVERHEAD = p.PLAIN_OVERHEAD + p.ScanSlice._HEADER.size
# Flag bits as plain ints: `int & IntFlag` goes through enum's Python-level __and__.
_FIRST_OF_SWEEP = int(p.SliceFlag.FIRST_OF_SWEEP)
_LAST_CHUNK = int(p.PlanarFlag.LAST_CHUNK)

EVENT_KINDS = ("link", "config", "mode", "control", "error", "info")


# ---------------------------------------------------------------------------------------------
# Events
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Event:
    t: float         # link clock, seconds
    kind: str        # one of EVENT_KINDS
    text: str        # one line for a log panel
    data: dict = field(default_factory=dict)


class EventBus:
    """A tiny thread-safe publish/subscribe bus, one per session (no Qt here).

    Subscribers are called synchronously on the publishing thread — usually the link's I/O
    thread — so they must be quick (a Qt bridge just emits a signal). A subscriber that raises
    is reported once as an "error" event's data and otherwise ignored: it must not kill a link.
    The last EVENTS_KEPT events are kept for `recent()` (a late GUI, the headless report).
    """

    def __init__(self, keep: int = EVENTS_KEPT):
        self._lock = threading.Lock()
        self.subscribers: Caller[[Event]] = Caller()
        self._recent: collections.deque[Event] = collections.deque(maxlen=keep)
        self.counts: collections.Counter[str] = collections.Counter()

    @property
    def subscriber_failures(self) -> int:
        return self.subscribers.failures

    def subscribe(self, fn: Callable[[Event], None]) -> Callable[[], None]:
        """Call `fn(event)` for every event from now on; returns an unsubscribe function."""
        return self.subscribers.add(fn)

    def publish(self, event: Event) -> None:
        with self._lock:
            self._recent.append(event)
            self.counts[event.kind] += 1
        self.subscribers.call(event)

    def recent(self, kind: str | None = None) -> list[Event]:
        with self._lock:
            return [e for e in self._recent if kind is None or e.kind == kind]


# ---------------------------------------------------------------------------------------------
# State the GUI sees
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SessionStats:
    frames: int = 0                  # good frames decoded
    frames_lost: int = 0             # sequence gaps
    frames_corrupt: int = 0          # bad header / CRC / length
    frames_unknown: int = 0          # good CRC, unknown type
    discarded_bytes: int = 0         # bytes skipped hunting for a frame start
    bytes_received: int = 0
    slices: int = 0
    samples: int = 0                 # slice samples, no-returns included
    points: int = 0                  # 3D points stored (no-returns dropped)
    sweeps: int = 0                  # first-of-sweep flags seen
    planar_scans: int = 0            # complete planar rotations
    planar_points: int = 0           # points in the latest planar rotation
    perception_updates: int = 0      # perception updates run (verdicts produced)
    bytes_per_sample_wire: float = 0.0   # slice frame bytes / slice samples
    latency_ms_p50: float = 0.0      # on_bytes entry → points stored, per batch with slices
    latency_ms_p99: float = 0.0
    verdict_ms_p50: float = 0.0      # on_bytes entry → obstacle verdict published, per batch that ran perception
    verdict_ms_p99: float = 0.0
    sweep_time_s: float = 0.0        # between the last two sweep starts, link clock
    slices_per_s: float = 0.0
    samples_per_s: float = 0.0
    robot_errors: int = 0            # ERROR messages from the robot
    loss_bursts: int = 0             # seq gaps of >= 2 frames at once (a second reader on the port)
    since_last_frame_s: float = math.inf
    lidar_mode: str = ""             # the scan mode of a link that reads a LIDAR itself (rplidar://)
    lidar_samples_per_s: float = 0.0  # the samples per second that link decodes
    link_secured: bool = False       # the robot is paired: "link not secured" otherwise
    link_accepted: int = 0           # authenticated frames from the robot
    link_refused: dict = field(default_factory=dict)  # frames refused, by reason (security.REASONS)
    robot_refused: dict = field(default_factory=dict)  # the robot's own count of our frames it refused (LINK_SECURITY)

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class ConfigState:
    applied: p.ScanConfig | None             # what the robot last said it runs
    applied_id: int | None
    clamped: p.ConfigField                   # fields the robot changed in that answer
    pending: dict[int, p.ScanConfig]         # sent, not yet echoed (config_id → requested)
    requested: p.ScanConfig | None = None    # what that answer answers (None: the robot's own)


@dataclass(frozen=True)
class SessionSnapshot:
    """Copies of everything the GUI draws; safe to keep and read from any thread."""

    name: str
    uri: str
    t: float                                  # link clock
    link_state: LinkState                     # LOST also when the robot is silent > 1.5 s
    link_detail: str
    since_last_frame_s: float
    points: PointSet | None                   # odometry frame; None if not asked for
    planar: Scan | None                       # latest 360° planar rotation, odometry frame
    pose: tuple[float, float, float]          # x m, y m, heading rad (odometry)
    config: ConfigState
    telemetry: p.Telemetry | None
    robot_state: int                          # protocol.State bits of the last HEARTBEAT
    estop_engaged: bool                       # as commanded by this gateway
    drive: DriveCommand                       # the arbiter's last command (what DRIVE carries)
    stats: SessionStats
    mode: Mode = Mode.IDLE                    # the arbiter's mode
    perception: PerceptionResult | None = None  # the latest perception update


def _reacts(sent: DriveCommand, new: DriveCommand) -> bool:
    """Does `new` answer a verdict in a way that should not wait for the next tick: slower than
    what the robot was last told, a stop, a new block, or a new arc (steering round something)?
    Speeding up waits for the tick."""
    if new.is_stop:
        return not sent.is_stop
    if abs(new.speed_mm_s) < abs(sent.speed_mm_s):
        return True
    if abs(new.turn_mrad_s - sent.turn_mrad_s) >= DRIVE_REACT_TURN_MRAD_S:
        return True
    return new.note.startswith("blocked") and new.note != sent.note


def _drive_airtime_s(link) -> float:
    """Seconds a DRIVE frame takes on the link's wire at its baud (10 bits a byte); 0 for a
    link without one (simulator, TCP): a reaction never queues behind the previous DRIVE."""
    baud = getattr(link, "baud", None)
    if not isinstance(baud, (int, float)) or baud <= 0:
        return 0.0
    return (p.PLAIN_OVERHEAD + 5) * 10.0 / baud


# ---------------------------------------------------------------------------------------------
# The session
# ---------------------------------------------------------------------------------------------

class RobotSession:
    """One robot: its link, decoder, points, state, counters, events and commands."""

    def __init__(self, link: Link, mount: Mount | None = None, name: str | None = None,
                 capacity: int = DEFAULT_CAPACITY, *, hub=None,
                 perception_period_s: float = PERCEPTION_PERIOD_S,
                 perception_idle_period_s: float | None = None, profile: RobotProfile | None = None,
                 default_profile: RobotProfile | None = None, keys=None, refuse_unsecured: bool = False):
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
        if not perception_period_s > 0:
            raise ValueError("perception_period_s must be positive")
        if perception_idle_period_s is not None and not perception_idle_period_s > 0:
            raise ValueError("perception_idle_period_s must be positive (or None)")
        self.perception_idle_period_s = None if perception_idle_period_s is None else float(perception_idle_period_s)
        self._perception_viewers = 0
        self._perception_deferred: float | None = None   # perf_counter of the batch waiting for a deferred update
        self.link = link
        self.hub = hub
        self.perception_period_s = float(perception_period_s)
        self._perception_gap_s = self.perception_period_s * (PERCEPTION_MIN_GAP_S / PERCEPTION_PERIOD_S)
        # getattr: a link object need not derive from Link (test doubles, tools)
        profile = profile or getattr(link, "profile", None) or default_profile or RobotProfile()
        self.mount = mount or link.mount or profile.mount
        self.profile = replace(profile, mount=self.mount)
        self.name = name or link.uri
        self.events = EventBus()
        self.points = PointBuffer(capacity)
        self.planar = PlanarRotations()

        self._new_mount: Mount | None = None   # set_mount() → switched on the link thread
        self._new_profile: RobotProfile | None = None   # set_profile() → likewise
        self._keys = keys
        self._key = keys.key(self.name) if keys is not None else None
        self.link_security = keys.endpoint(self.name) if keys is not None else None
        self.refuse_unsecured = refuse_unsecured
        self._rekey_wanted = False           # rekey() → the key store read on the link thread
        self._key_failures_seen = 0          # SECURE frames not opened, when last looked
        self._next_key_look_t = -math.inf
        self._wrong_key_said = False
        self._secure_queue: collections.deque = collections.deque()  # commands waiting for SECURE_SPACING_S
        self._secure_next_t = -math.inf
        self._decoder = p.Decoder(open_secure=self.link_security.open if self.link_security else None)
        # a port another program also reads loses frames in bursts (serial, tcp bridges)
        self._loss_bursts = LossBurstDetector() if isinstance(link, StreamLink) else None
        self._encoder = p.Encoder()
        self._send_lock = threading.Lock()      # seq order == write order, from any thread
        self._lock = threading.Lock()           # the state below, between link and GUI threads
        self._capture: CaptureWriter | None = None

        # link
        self._link_state = LinkState.CLOSED
        self._link_detail = ""
        self._silent = False
        self._last_frame_t: float | None = None
        self._now = 0.0
        # robot state
        self._pose = (0.0, 0.0, 0.0)
        self._alpha_move = MoveDirection()  # the servo's last move, for a calibrated dead-band
        self._telemetry: p.Telemetry | None = None
        self._robot_link: p.LinkSecurity | None = None   # the robot's counts of the downlink
        self._robot_state = 0
        self._config_applied: p.ScanConfig | None = None
        self._config_applied_id: int | None = None
        self._config_clamped = p.ConfigField(0)
        self._config_requested: p.ScanConfig | None = None
        self._config_pending: dict[int, p.ScanConfig] = {}
        self._next_config_id = 1
        # The newest CONFIG_SET and its retransmissions: a frame lost on a noisy Bluetooth link
        # must not leave the window "pending" forever. Older ones are superseded, not retried.
        self._config_retry: tuple[int, p.ScanConfig, float, int] | None = None  # id, config, sent at, tries
        # perception and commands: one Perception and one Arbiter per robot
        self.perception = Perception(self.profile.perception_params())
        self.arbiter = Arbiter(limits=self.profile.limits, auto=self.profile.auto_params(),
                               listener=self._on_control_event)
        self._odometry: p.Odometry | None = None   # the previous report: motion between two
        self._perception_result: PerceptionResult | None = None
        self._planar_set: tuple | None = None   # (Scan, sweeps, PointSet): perception's planar part
        self._drive = DriveCommand(0, 0, Mode.IDLE)
        self._last_active_drive_t: float | None = None    # last DRIVE sent outside IDLE-at-rest
        #: False: DRIVE only on the 20 Hz tick (a verdict's reaction waits for it) — for comparisons
        self.drive_reactions = True
        self._wire_drive: DriveCommand | None = None      # what the last DRIVE on the wire said
        self._last_drive_sent_t = -math.inf
        self._last_reaction_t = -math.inf
        self._reaction_due: float | None = None           # a rate-limited reaction, link time
        self._drive_airtime_s = _drive_airtime_s(link)   # one DRIVE frame on the wire (0: no baud)
        self._estop = False
        self._estop_sent_t = -math.inf
        self._next_heartbeat_t = 0.0
        self._next_drive_t = 0.0
        self._next_perception_t = 0.0
        # On demand, the first floor period is a fraction of one (by name, reproducibly), so a
        # fleet's floor updates spread over the period instead of coming all in one instant.
        self._perception_phase = (random.Random(self.name).random()
                                  if self.perception_idle_period_s is not None else 1.0)
        # counters
        self._slices = 0
        self._samples = 0
        self._points_stored = 0
        self._slice_wire_bytes = 0
        self._sweeps = 0
        self._last_sweep_t: float | None = None
        self._sweep_time = 0.0
        self._planar_scans = 0
        self._perception_updates = 0
        self._robot_errors = 0
        self._latency_ms: collections.deque[float] = collections.deque(maxlen=LATENCY_WINDOW)
        self._verdict_ms: collections.deque[float] = collections.deque(maxlen=LATENCY_WINDOW)
        self._verdict_published = 0.0   # perf_counter when the last verdict was published
        self._last_perception_t = -math.inf
        self._last_batch_perception_t = -math.inf   # the last update a slice batch ran
        self._rate: collections.deque[tuple[float, int]] = collections.deque(maxlen=4096)
        self._handlers = {
            p.ScanSlice: self._on_slice,
            p.PlanarScan: self._on_planar,
            p.ConfigApplied: self._on_config_applied,
            p.Heartbeat: self._on_heartbeat,
            p.Telemetry: self._on_telemetry,
            p.LinkSecurity: self._on_link_security,
            p.Odometry: self._on_odometry,
            p.Error: self._on_error,
        }

    # -- lifecycle ----------------------------------------------------------------------
    def start(self) -> None:
        """Open the link and start its thread, or put it on the hub (LinkError if it cannot be opened)."""
        if self.refuse_unsecured and self.link_security is None:
            raise LinkError(f"refused: {self.name} is not paired (link not secured); pair it "
                            f"(Robot → Link keys…, or mirrorscan pair) or allow unsecured robots")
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
        with `on_messages(messages, t)` also gets each batch of decoded messages, after the
        session's own handlers (so it needs no decoder of its own)."""
        # The rig goes into the header so a replay reconstructs with the geometry used live.
        rig = {f.name: getattr(self.mount, f.name) for f in fields(self.mount) if f.init}
        meta = {"uri": self.link.uri, "name": self.name, "mount": rig,
                "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), **(meta or {})}
        if hasattr(path, "write"):
            writer = path
        elif str(path).lower().endswith(".mcap"):
            from backend.mcap_recorder import record_session
            return record_session(self, path, meta)
        else:
            writer = CaptureWriter(path, meta)
        old, self._capture = self._capture, writer
        if old is not None:
            old.close()

    def stop_capture(self) -> None:
        writer, self._capture = self._capture, None
        if writer is not None:
            writer.close()

    def _capture_failed(self, writer: CaptureWriter) -> None:
        """The capture could not be written (disk full …): report once, carry on without it."""
        if self._capture is writer:
            self._capture = None
            self._event("error", writer.error or f"capture {writer.path} stopped")

    # -- commands (any thread) ----------------------------------------------------------------
    def drive(self, speed_mm_s: int, turn_mrad_s: int) -> bool:
        """Drive by hand from a script: an explicit operator act, so it takes over (MANUAL)
        and sets the setpoint (refused during e-stop; stale after 500 ms without a new one)."""
        now = self.link.clock()
        if self.arbiter.mode is not Mode.MANUAL and not self.arbiter.take_manual(now, "script drives by hand"):
            return False
        return self.arbiter.manual_setpoint(speed_mm_s, turn_mrad_s, now)

    def estop(self, engage: bool = True) -> None:
        """Latch (True) or release (False) the e-stop through the arbiter; ESTOP goes out at once."""
        if engage:
            self.arbiter.estop(self.link.clock(), reason="session")
        else:
            self.arbiter.reset_estop(self.link.clock())

    def set_config(self, config: p.ScanConfig) -> int:
        """Send CONFIG_SET; returns its config_id. It stays pending until the robot echoes it."""
        with self._lock:
            config_id = self._next_config_id
            self._next_config_id = config_id % 255 + 1  # 1 … 255; 0 is the robot's boot config
            self._config_pending[config_id] = config
            while len(self._config_pending) > 16:     # a robot that never answers: stay bounded
                self._config_pending.pop(next(iter(self._config_pending)))
            self._config_retry = (config_id, config, self.link.clock(), 1)
        self._send(p.ConfigSet(config_id, config))
        self._event("config", f"config {config_id} sent", config_id=config_id)
        return config_id

    def request(self, what: int) -> None:
        """Ask the robot to send a message now (protocol.MsgType.CONFIG_APPLIED / TELEMETRY)."""
        self._send(p.Request(int(what)))

    # -- perception and the drive hook (link thread) ------------------------------------------
    def update_perception(self, t: float) -> PerceptionResult:
        """One perception update at link time t: the rolling store plus the latest planar
        rotation, in the robot frame of the latest pose, the corridor along the last command."""
        max_age = self.perception.params.max_age_s
        planar = self.planar.get()
        extra = None
        if planar is not None and t - planar.t <= max_age:
            # with_planar(store, …) in the snapshot's own copy; the planar columns are built
            # once per rotation and sweep count, not on every update
            cached = self._planar_set
            if cached is None or cached[0] is not planar or cached[1] != self._sweeps:
                cached = self._planar_set = (planar, self._sweeps,
                                             with_planar(PointSet.empty(), planar.xyz, planar.t, sweep=self._sweeps))
            extra = cached[2]
        store = self.points.snapshot(max_age=max_age, now=t, then=extra)
        last = self.arbiter.last_command
        result = self.perception.update(store, self._pose, t,
                                        motion=(last.speed_mm_s / 1000.0, last.turn_mrad_s / 1000.0),
                                        verdict=self._publish_verdict)
        self._perception_updates += 1
        self._last_perception_t = t
        idle = self.perception_idle_period_s
        if self._silent:
            # nothing arrives and AUTO holds on stale data anyway: refresh only for points
            # ageing out, not 10×/s on an unchanged store (a slice or frame ends this at once)
            self._next_perception_t = t + max(self.perception_period_s, SILENT_PERCEPTION_PERIOD_S)
        elif idle is None or self.perception_needed:
            self._next_perception_t = t + self.perception_period_s
        else:
            self._next_perception_t = t + idle * self._perception_phase
            self._perception_phase = 1.0
        return result

    def _publish_verdict(self, result: PerceptionResult) -> None:
        """The arbiter's input is ready (the corridor part of the update); the clustering
        behind `result.obstacles` follows on this thread (Perception.update)."""
        self._perception_result = result
        self._verdict_published = time.perf_counter()
        if self.drive_reactions:
            self._react(result.t)

    def _react(self, t: float) -> None:
        """A new verdict: if it makes the command react (slower, a stop, a new block), the
        DRIVE goes out now rather than on the next 20 Hz tick — rate-limited, never on data the
        arbiter finds stale (its gap rule and perception timeout apply to this command too)."""
        if (self.arbiter.mode is not Mode.AUTO or self._wire_drive is None
                or self._link_state is not LinkState.CONNECTED or self._silent):
            return
        due = max(self._last_drive_sent_t + self._drive_airtime_s,
                  self._last_reaction_t + DRIVE_REACT_GAP_S)
        if t + _TIMER_SLACK_S < due:
            self._reaction_due = due    # on_tick sends it then, unless a keep-alive came first
            self._tick_soon()
            return
        self._reaction_due = None
        command = self.drive_setpoint(t)
        with self._lock:
            new = self._drive
        if command is not None and _reacts(self._wire_drive, new):
            self._send_drive(command, new, t)
            self._last_reaction_t = t
            flush = getattr(self.link, "flush_now", None)
            if flush is not None:   # on the link's own thread: out now, not after this update
                flush()

    def _send_drive(self, command: tuple[int, int, int], drive: DriveCommand, t: float) -> None:
        self._send(p.Drive(*command))
        self._wire_drive = drive
        self._last_drive_sent_t = t

    def drive_setpoint(self, t: float) -> tuple[int, int, int] | None:
        """The (speed_mm_s, turn_mrad_s, mode) to send at link time t, or None to send nothing.

        The single source of DRIVE commands: the arbiter's command (limits applied).  Sent in
        every mode but IDLE, zero included; in IDLE until at rest plus DRIVE_ZERO_TAIL_S.
        """
        command = self.arbiter.command(t, self._perception_result)
        with self._lock:
            self._drive = command
        if command.mode is not Mode.IDLE or not command.is_stop:
            self._last_active_drive_t = t
        elif self._last_active_drive_t is None or t - self._last_active_drive_t > DRIVE_ZERO_TAIL_S:
            self._last_active_drive_t = None
            return None
        return (command.speed_mm_s, command.turn_mrad_s, WIRE_MODE[command.mode])

    def _repeat_estop(self, t: float) -> None:
        """An ESTOP frame may be lost on the wire: repeat it until the robot reports it latched."""
        if (self.arbiter.mode is Mode.ESTOP and not self._robot_state & p.State.ESTOP_LATCHED
                and t - self._estop_sent_t >= ESTOP_REPEAT_S):
            self._estop_sent_t = t
            self._send(p.EStop(1))

    def _on_control_event(self, t: float, kind: str, text: str, data: dict) -> None:
        """Arbiter events onto the bus; e-stop transitions send ESTOP at once."""
        if kind == "mode":
            if data.get("to") == Mode.ESTOP.value:
                with self._lock:
                    self._estop = True
                    self._drive = DriveCommand(0, 0, Mode.ESTOP, "e-stop latched")
                self._estop_sent_t = t
                self._send(p.EStop(1))
            elif data.get("from") == Mode.ESTOP.value:
                with self._lock:
                    self._estop = False
                self._send(p.EStop(0))
            self._next_drive_t = 0.0  # a new mode goes out on the next tick
            if data.get("to") == Mode.AUTO.value and self.perception_idle_period_s is not None:
                self._next_perception_t = 0.0  # AUTO needs a fresh verdict now, not at the floor
            self._tick_soon()
        self.events.publish(Event(t, kind, text, dict(data)))

    # -- LinkSink (link thread) ------------------------------------------------------------
    def on_bytes(self, data: bytes, t: float) -> None:
        entered = time.perf_counter()
        capture = self._capture
        if capture is not None and not capture.write(RX, t, data):
            self._capture_failed(capture)
        self._now = t
        self._switch_mount()
        messages = self._decoder.feed(data)
        self._look_for_key(t)
        if self.link_security is not None:  # a keyed robot: its plain frames are not its own
            kept = [m for m, s in zip(messages, self._decoder.secured) if s or isinstance(m, (p.ScanSlice, p.PlanarScan))]
            for _ in range(len(messages) - len(kept)):
                self.link_security.reject_unsecured()
            messages = kept
        if self._decoder.gaps and self._loss_bursts is not None:
            self._on_gaps(self._decoder.gaps, t)
        if not messages:
            return
        self._last_frame_t = t
        if self._silent:
            self._silent = False
            self._event("link", "robot frames again", t=t)
            if self._next_perception_t != math.inf:   # not while a deferred update waits
                self._next_perception_t = min(self._next_perception_t, t + self.perception_period_s)
        slices_before = self._slices
        for message in messages:
            handler = self._handlers.get(type(message))
            if handler is not None:
                handler(message, t)
        shared = getattr(capture, "on_messages", None)   # a recorder deriving channels from them
        if shared is not None:
            shared(messages, t)
        if self._slices != slices_before:
            latency_ms = (time.perf_counter() - entered) * 1000.0
            with self._lock:
                self._latency_ms.append(latency_ms)
            # New 3D data: the obstacle verdict follows at once, not at the next 10 Hz tick.
            # The gap counts only slice-driven updates: a floor update just before a slice
            # must not make the slice wait for the next floor (at 7.5 Hz it lands 33 ms ahead).
            if (t - self._last_batch_perception_t >= self._perception_gap_s - _TIMER_SLACK_S
                    and (self.perception_idle_period_s is None or self.perception_needed)):
                self._last_batch_perception_t = t
                if self.hub is not None:
                    self._defer_perception(entered)
                    return
                self.update_perception(t)
                verdict_ms = (self._verdict_published - entered) * 1000.0
                with self._lock:
                    self._verdict_ms.append(verdict_ms)

    def _on_gaps(self, gaps: list[int], t: float) -> None:
        warning = self._loss_bursts.feed(gaps, t)
        if warning is not None:
            port = getattr(self.link, "port", None) or self.link.uri
            self._event("error", warning.text(port), t=t, missing=warning.missing, bursts=warning.bursts)

    @property
    def perception_needed(self) -> bool:
        """True while perception runs at its full rate: always unless on demand
        (`perception_idle_period_s`), then in AUTO mode or while a viewer wants it."""
        return (self.perception_idle_period_s is None or self._perception_viewers > 0
                or self.arbiter.mode is Mode.AUTO)

    def want_perception(self) -> Callable[[], None]:
        """A viewer (a panel showing obstacles, a monitor) wants verdicts at the full rate from
        now on; returns the function that says it no longer does. Any thread."""
        with self._lock:
            self._perception_viewers += 1
        self._next_perception_t = 0.0   # the first verdict comes on the next tick
        self._tick_soon()
        released = []

        def release():
            with self._lock:
                if not released:
                    released.append(True)
                    self._perception_viewers -= 1
        return release

    def _defer_perception(self, entered: float) -> None:
        """On a hub: run the update when the hub's I/O is caught up (at most one waiting)."""
        if self._perception_deferred is None:
            self._perception_deferred = entered
            self.hub.when_idle(self.link, self._run_deferred_perception)

    def _run_deferred_perception(self) -> None:
        entered, self._perception_deferred = self._perception_deferred, None
        self.update_perception(self.link.clock())
        if entered is not None:
            verdict_ms = (self._verdict_published - entered) * 1000.0
            with self._lock:
                self._verdict_ms.append(verdict_ms)

    def on_tick(self, t: float) -> float:
        """Periodic work at link time t; returns the link time at which something is next due
        (a `LinkHub` ticks the session then instead of every period; a link thread ignores it)."""
        self._now = t
        self._switch_mount()
        self._look_for_key(t)
        self._send_spaced(t)
        if t + _TIMER_SLACK_S >= self._next_perception_t:  # the floor, when no slices come
            if self.hub is not None:
                self._next_perception_t = math.inf  # until the deferred update has run
                self._defer_perception(None)
            else:
                self.update_perception(t)
        if t + _TIMER_SLACK_S >= self._next_heartbeat_t:
            self._send(p.Heartbeat(round(t * 1000) & 0xFFFFFFFF, 0))
            self._next_heartbeat_t = max(self._next_heartbeat_t + HEARTBEAT_PERIOD_S, t)
            self._repeat_estop(t)
        if t + _TIMER_SLACK_S >= self._next_drive_t:
            self._reaction_due = None   # this DRIVE carries the newest verdict anyway
            if t - self._last_reaction_t < DRIVE_REACT_GAP_S - _TIMER_SLACK_S:
                pass                    # a reaction went out just now: it stands in for this one
            elif (command := self.drive_setpoint(t)) is not None:
                with self._lock:
                    drive = self._drive
                self._send_drive(command, drive, t)
            else:
                self._wire_drive = None
            # asked once a period even when there is nothing to send (IDLE at rest); a mode
            # change resets the timer, so a takeover still goes out on the next tick
            self._next_drive_t = max(self._next_drive_t + DRIVE_PERIOD_S, t)
        elif self._reaction_due is not None and t + _TIMER_SLACK_S >= self._reaction_due:
            self._react(t)
        self._retry_config(t)
        last = self._last_frame_t
        if (not self._silent and self._link_state is LinkState.CONNECTED and last is not None
                and t - last > SILENCE_LOST_S):
            self._silent = True
            self._event("link", f"no frame from the robot for {SILENCE_LOST_S:.1f} s", t=t)
            self.arbiter.link_lost(t, "robot silent")
        due = min(self._next_heartbeat_t, self._next_drive_t, self._next_perception_t)
        if self._reaction_due is not None:
            due = min(due, self._reaction_due)
        if self._secure_queue:
            due = min(due, self._secure_next_t)
        retry = self._config_retry
        if retry is not None:
            due = min(due, retry[2] + CONFIG_RETRY_S)
        if not self._silent and last is not None:
            due = min(due, last + SILENCE_LOST_S + 2 * _TIMER_SLACK_S)
        return due

    def _tick_soon(self) -> None:
        """Something due changed from another thread (a mode change): on a hub, which ticks
        the session only when it said something is due, ask for a tick now."""
        hub = self.hub
        if hub is not None:
            hub.request_tick(self.link)
        else:
            request = getattr(self.link, "request_tick", None)  # test doubles may lack it
            if request is not None:
                request()

    def _retry_config(self, t: float) -> None:
        with self._lock:
            retry = self._config_retry
            if retry is None:
                return
            config_id, config, sent_t, tries = retry
            if config_id not in self._config_pending:   # echoed (or superseded): done
                self._config_retry = None
                return
            if t - sent_t < CONFIG_RETRY_S - _TIMER_SLACK_S:
                return
            if tries >= CONFIG_TRIES:
                self._config_retry = None
                self._config_pending.pop(config_id, None)
                give_up = True
            else:
                self._config_retry = (config_id, config, t, tries + 1)
                give_up = False
        if give_up:
            self._event("error", f"robot did not acknowledge config {config_id} "
                                 f"({CONFIG_TRIES} tries, {CONFIG_RETRY_S:.1f} s apart)", t=t,
                        config_id=config_id)
        else:
            self._send(p.ConfigSet(config_id, config))
            self._event("config", f"config {config_id} resent (no answer yet)", t=t, config_id=config_id)

    def on_link_state(self, state: LinkState, detail: str) -> None:
        with self._lock:
            self._link_state = state
            self._link_detail = detail
        t = self.link.clock()
        if state is LinkState.CONNECTED:
            self._last_frame_t = t  # silence is counted from the (re)connection
            self._silent = False
        self._event("link", f"{state.value}: {detail}" if detail else state.value, state=state.value)
        if state is LinkState.CONNECTED:
            self.request(p.MsgType.CONFIG_APPLIED)
        elif state in (LinkState.LOST, LinkState.RECONNECTING):
            self.arbiter.link_lost(t, f"link {state.value}")

    # -- message handlers (link thread) -------------------------------------------------------
    def _on_slice(self, m: p.ScanSlice, t: float) -> None:
        samples = m.samples
        n = len(samples) // p.SAMPLE_LEN
        self._slices += 1
        direction = self._alpha_move.update(m.alpha_cmd_cdeg)
        self._samples += n
        self._slice_wire_bytes += _SLICE_FRAME_OVERHEAD + len(samples)
        with self._lock:
            self._rate.append((t, n))
        if m.flags & _FIRST_OF_SWEEP:
            self._sweeps += 1
            if self._last_sweep_t is not None:
                self._sweep_time = t - self._last_sweep_t
            self._last_sweep_t = t
        if n == 0:
            return
        beta_q6, distance_mm = p.unpack_returns(samples, m.beta_start_q6)
        kept = distance_mm.size
        if not kept:
            return
        # the int → float32 cast then the float32 product, as .astype(float32) * float32(…)
        beta = np.multiply(beta_q6, _Q6_F32, dtype=np.float32, casting="unsafe")
        distance = np.multiply(distance_mm, _MM_F32, dtype=np.float32, casting="unsafe")
        # straight to the odometry frame: the pose folded into the mount's map (one kernel)
        xyz = self.mount.odom_points_from_samples(m.alpha_meas_cdeg * _CDEG, beta, distance, self._pose, direction)
        self.points.append(xyz, t, sweep=self._sweeps, kind=KIND_MIRRORED)
        self._points_stored += kept

    def _on_planar(self, m: p.PlanarScan, t: float) -> None:
        # A rotation comes in chunks (four at the default config) but only the whole rotation
        # is ever published: keep each chunk's samples and the pose it arrived with, and turn
        # them into points once, when the rotation is complete — one unpack and one
        # reconstruction per rotation instead of per chunk, the same points (each chunk still
        # goes to the odometry frame with its own pose).
        last = bool(m.flags & _LAST_CHUNK)
        published = self.planar.add(m.samples, m.beta_start_q6, self._pose, m.rotation, t, last,
                                    self.mount)
        if last:
            self._planar_scans += 1
        if published and self.hub is None and self.perception_idle_period_s is None:
            # the terminal's set-up: perception reads every rotation anyway, so build it now,
            # between frames, rather than inside the next slice's perception update (verdict)
            self.planar.get()

    def _on_config_applied(self, m: p.ConfigApplied, t: float) -> None:
        clamped = m.clamped.names()
        with self._lock:
            unchanged = (m.config_id, m.config) == (self._config_applied_id, self._config_applied)
            requested = self._config_pending.pop(m.config_id, None)
            if requested is not None:
                self._config_requested = requested
            elif m.config_id != self._config_applied_id:  # the robot's own (boot) config
                self._config_requested = None
            self._config_applied = m.config
            self._config_applied_id = m.config_id
            self._config_clamped = m.clamped
        data = {"config_id": m.config_id, "clamped": list(clamped), "config": asdict(m.config)}
        if clamped:
            self._event("config", f"config {m.config_id} applied; robot clamped {', '.join(clamped)}", **data)
        elif requested is not None:
            self._event("config", f"config {m.config_id} applied as sent", **data)
        elif not unchanged:  # a REQUEST answered with what we knew already is no news
            self._event("config", f"robot runs config {m.config_id}", **data)

    def _on_heartbeat(self, m: p.Heartbeat, t: float) -> None:
        self._set_robot_state(m.state, t)

    def _on_telemetry(self, m: p.Telemetry, t: float) -> None:
        with self._lock:
            self._telemetry = m
        self._set_robot_state(m.state, t)

    def _on_link_security(self, m: p.LinkSecurity, t: float) -> None:
        with self._lock:
            self._robot_link = m

    def _on_odometry(self, m: p.Odometry, t: float) -> None:
        self._pose = (m.x_mm / 1000.0, m.y_mm / 1000.0, m.heading_mrad / 1000.0)
        last, self._odometry = self._odometry, m
        dt_ms = (m.time_ms - last.time_ms) & 0xFFFFFFFF if last is not None else 0
        if 0 < dt_ms <= 1000:  # the robot's own motion: where the arbiter restarts after a gap
            heading = last.heading_mrad / 1000.0
            forward = (m.x_mm - last.x_mm) * math.cos(heading) + (m.y_mm - last.y_mm) * math.sin(heading)
            turn = math.remainder((m.heading_mrad - last.heading_mrad) / 1000.0, math.tau) * 1000.0
            self.arbiter.robot_motion(t, forward * 1000.0 / dt_ms, turn * 1000.0 / dt_ms)

    def _on_error(self, m: p.Error, t: float) -> None:
        try:
            code = p.ErrorCode(m.code).name
        except ValueError:
            code = f"code {m.code}"
        kind, text = "error", f"robot error {code} (detail {m.detail})"
        if m.code == p.ErrorCode.RESET:   # a boot is news, not an error
            self._on_robot_boot(t)
            kind, text = "info", f"robot booted (MCUSR 0x{m.detail:02x})"
        elif m.code == p.ErrorCode.DRIVE_TIMEOUT:
            # After a stop the terminal stops sending DRIVE and the robot's watchdog releases
            # the motors: normal.  While AUTO or MANUAL was driving, it is a fault.
            driving = self.arbiter.mode in (Mode.AUTO, Mode.MANUAL)
            if driving:
                text = "robot stopped its motors: no DRIVE for 500 ms while driving"
            else:
                kind, text = "info", "robot released its motors (no DRIVE while stopped)"
            self.arbiter.robot_stopped(t, "robot's DRIVE watchdog stopped it")
        if kind == "error":
            self._robot_errors += 1
        self._event(kind, text, code=m.code, detail=m.detail)

    def _on_robot_boot(self, t: float) -> None:
        """The robot (re)booted: its odometry restarts at zero, so points and tracks kept in the
        old odometry frame would land in the wrong place. Start the map afresh."""
        had_points = len(self.points) > 0
        self._pose = (0.0, 0.0, 0.0)
        self.points.clear()
        self.planar.clear()
        self.perception.reset()
        self._perception_result = None
        if had_points:
            self._event("info", "robot rebooted: odometry restarted, points cleared", t=t)

    def set_mount(self, mount: Mount) -> None:
        """Use another rig geometry from now on (the user corrected the mounting). Points
        reconstructed with the old one are dropped rather than mixed with the new. Any thread:
        the link thread makes the switch between two batches, so no slice is half old, half new."""
        self._new_mount = mount

    def set_profile(self, profile: RobotProfile) -> None:
        """Use another robot profile from now on (size, limits, clearance; its rig if it differs:
        see set_mount).  Any thread: the link thread makes the switch between two batches."""
        self._new_profile = profile

    def _switch_profile(self) -> None:
        profile, self._new_profile = self._new_profile, None
        if profile is None:
            return
        self.profile = profile
        self.perception.params = profile.perception_params(self.perception.params)
        self.arbiter.limits = profile.limits
        self.arbiter.set_auto(**profile.auto_params(self.arbiter.policy.params).__dict__)
        self._event("info", f"robot profile {profile.name!r}: {profile.length_m:.2f} × {profile.width_m:.2f} × "
                            f"{profile.height_m:.2f} m, clearance {profile.min_clearance_m:.2f} m, "
                            f"≤ {profile.limits.max_speed_mm_s:.0f} mm/s")
        if profile.mount != self.mount:
            self._new_mount = profile.mount

    def rekey(self) -> None:
        """Read this robot's key from the key store again (paired, rotated or forgotten while
        connected; docs/security.md "Keys"): the link is secured, re-keyed or unsecured without
        a reconnect, on the link thread. The session also looks by itself when SECURE frames
        arrive that it cannot open (at most every KEY_LOOK_S): `mirrorscan pair` in a shell."""
        self._rekey_wanted = True
        self._tick_soon()

    def _look_for_key(self, t: float) -> None:  # link thread
        if self._keys is None:
            return
        stats = self._decoder.stats
        failures = stats.secure_frames_unverified + stats.secure_frames_rejected
        if failures != self._key_failures_seen and t >= self._next_key_look_t:
            self._key_failures_seen, self._next_key_look_t = failures, t + KEY_LOOK_S
            self._rekey_wanted = True
            security = self.link_security
            if (security is not None and not self._wrong_key_said and security.stats.accepted == 0
                    and security.stats.rejected["bad_tag"] >= WRONG_KEY_AFTER):
                self._wrong_key_said = True  # once: the window's lock and stats keep saying it
                self._event("error", f"{self.name}: none of the robot's frames opens under its "
                            "stored link key (another key?): it refuses our commands; "
                            "pair it again")
        if not self._rekey_wanted:
            return
        self._rekey_wanted = False
        try:
            key = self._keys.key(self.name)
            if key == self._key:
                return
            endpoint = self._keys.endpoint(self.name) if key is not None else None
        except KeyStoreError as exc:
            self._event("error", f"link key of {self.name}: {exc}")
            return
        with self._send_lock:
            self._key, self.link_security, self._wrong_key_said = key, endpoint, False
            self._decoder.open_secure = endpoint.open if endpoint is not None else None
            self._secure_queue.clear()
            self._secure_next_t = -math.inf
        self._event("link", f"{self.name}: new link key from the key store, link secured"
                    if endpoint is not None
                    else f"{self.name}: no link key any more, link not secured")

    def _switch_mount(self) -> None:
        if self._new_profile is not None:
            self._switch_profile()
        mount, self._new_mount = self._new_mount, None
        if mount is None:
            return
        self.mount = mount
        self.profile = replace(self.profile, mount=mount)
        self.points.clear()
        self.planar.clear()
        self.perception.reset()
        self._perception_result = None
        self._event("info", "mounting changed to " + ("upside down" if mount.upside_down else "upright")
                    + ": points cleared")

    def _set_robot_state(self, state: int, t: float) -> None:
        with self._lock:
            old, self._robot_state = self._robot_state, state
        changed = old ^ state
        if not changed:   # the usual case: no IntFlag arithmetic per heartbeat / telemetry
            return
        if changed & p.State.ESTOP_LATCHED:
            self._event("mode", "robot e-stop latched" if state & p.State.ESTOP_LATCHED else "robot e-stop released")
            if state & p.State.ESTOP_LATCHED and self.arbiter.mode is not Mode.ESTOP:
                self.arbiter.estop(t, reason="the robot reports its e-stop latched")
        if changed & p.State.LINK_LOST:
            self._event("link", "robot reports: gateway link lost" if state & p.State.LINK_LOST
                        else "robot reports: gateway link back")
            if state & p.State.LINK_LOST:
                self.arbiter.robot_stopped(t, "robot reports the gateway link lost")

    # -- output -----------------------------------------------------------------------------
    def _send(self, message) -> None:
        with self._send_lock:
            queued = False
            if self.link_security is not None:  # SECURE frames spaced (docs/security.md "Spacing")
                now = self.link.clock()
                if (self._secure_queue or now < self._secure_next_t) and not isinstance(message, p.EStop):
                    if isinstance(message, (p.Drive, p.Heartbeat)):  # the newest one only: never a stale DRIVE
                        kept = [m for m in self._secure_queue if type(m) is not type(message)]
                        self._secure_queue = collections.deque(kept)
                    self._secure_queue.append(message)  # a tick at _secure_next_t sends it
                    queued = True
                else:
                    self._secure_next_t = now + SECURE_SPACING_S
            if not queued:
                self._write(message)
                return
        self._tick_soon()  # a sleeping link learns the new due time

    def _send_spaced(self, t: float) -> None:
        with self._send_lock:
            if self._secure_queue and t + _TIMER_SLACK_S >= self._secure_next_t:
                self._secure_next_t = t + SECURE_SPACING_S
                self._write(self._secure_queue.popleft())

    def _write(self, message) -> None:  # under _send_lock
        if self.link_security is not None:
            message = self.link_security.seal(message, self._encoder.seq)
        frame = self._encoder.encode(message)
        self.link.write(frame)
        capture = self._capture
        if capture is not None and not capture.write(TX, self.link.clock(), frame):
            self._capture_failed(capture)

    def _event(self, kind: str, text: str, t: float | None = None, **data) -> None:
        self.events.publish(Event(self.link.clock() if t is None else t, kind, text, data))

    # -- reading (any thread) -------------------------------------------------------------------
    def stats(self) -> SessionStats:
        d = self._decoder.stats
        with self._lock:  # the link thread appends to these deques
            latency = np.array(self._latency_ms, dtype=float)
            verdict = np.array(self._verdict_ms, dtype=float)
            rate = list(self._rate)
            robot_link = self._robot_link
        p50, p99 = np.percentile(latency, [50, 99]) if len(latency) else (0.0, 0.0)
        v50, v99 = np.percentile(verdict, [50, 99]) if len(verdict) else (0.0, 0.0)
        now = self._now
        recent = [(t, n) for t, n in rate if t > now - RATE_WINDOW_S]
        span = min(RATE_WINDOW_S, max(now - recent[0][0], 1e-9)) if recent else 0.0
        latest = self.planar.get()
        last = self._last_frame_t
        lidar = getattr(self.link, "lidar_stats", lambda: None)()
        return SessionStats(
            frames=d.frames, frames_lost=d.lost_frames, frames_corrupt=d.bad_frames,
            frames_unknown=d.unknown_frames, discarded_bytes=d.discarded_bytes, bytes_received=d.bytes,
            slices=self._slices, samples=self._samples, points=self._points_stored,
            sweeps=self._sweeps, planar_scans=self._planar_scans,
            planar_points=0 if latest is None else len(latest.xyz),
            perception_updates=self._perception_updates,
            bytes_per_sample_wire=self._slice_wire_bytes / self._samples if self._samples else 0.0,
            latency_ms_p50=float(p50), latency_ms_p99=float(p99),
            verdict_ms_p50=float(v50), verdict_ms_p99=float(v99), sweep_time_s=self._sweep_time,
            slices_per_s=len(recent) / span if span else 0.0,
            samples_per_s=sum(n for _, n in recent) / span if span else 0.0,
            robot_errors=self._robot_errors,
            loss_bursts=0 if self._loss_bursts is None else self._loss_bursts.bursts,
            since_last_frame_s=math.inf if last is None else max(0.0, now - last),
            lidar_mode=lidar.mode if lidar else "", lidar_samples_per_s=lidar.samples_per_s if lidar else 0.0,
            link_secured=self.link_security is not None,
            link_accepted=self.link_security.stats.accepted if self.link_security else 0,
            link_refused={k: v for k, v in self.link_security.stats.as_dict().items() if k != "accepted"}
            if self.link_security else {},
            robot_refused={} if robot_link is None else {
                k: getattr(robot_link, k) for k in ("bad_tag", "replayed", "too_old", "unsecured")},
        )

    @property
    def link_state(self) -> LinkState:
        """The transport's state, but LOST while a connected robot has been silent > 1.5 s."""
        if self._link_state is LinkState.CONNECTED and self._silent:
            return LinkState.LOST
        return self._link_state

    def status(self) -> tuple:
        """(mode, robot_state, estop_engaged, drive, perception result): what a recorder samples,
        without the copies and percentiles of snapshot(). Any thread."""
        with self._lock:
            return self.arbiter.mode, self._robot_state, self._estop, self._drive, self._perception_result

    def config_state(self) -> ConfigState:
        with self._lock:
            return ConfigState(self._config_applied, self._config_applied_id, self._config_clamped,
                               dict(self._config_pending), self._config_requested)

    def snapshot(self, points: bool = True, max_age: float | None = None,
                 max_points: int | None = None) -> SessionSnapshot:
        """Copies for the GUI. `points=False` skips the point copy; `max_age` keeps only
        points newer than that many seconds of link clock; `max_points` strides them down to
        about that many (a view's level of detail, taken without copying the whole store)."""
        stats = self.stats()
        state = self.link_state
        with self._lock:
            detail = self._link_detail
            if state is LinkState.LOST and self._link_state is LinkState.CONNECTED:
                detail = f"no frame for {stats.since_last_frame_s:.1f} s"
            telemetry, robot_state, estop, drive = self._telemetry, self._robot_state, self._estop, self._drive
        return SessionSnapshot(
            name=self.name, uri=self.link.uri, t=self._now, link_state=state, link_detail=detail,
            since_last_frame_s=stats.since_last_frame_s,
            points=self.points.snapshot(max_age=max_age, now=self._now, max_points=max_points) if points else None,
            planar=self.planar.get(), pose=self._pose, config=self.config_state(),
            telemetry=telemetry, robot_state=robot_state, estop_engaged=estop, drive=drive,
            stats=stats, mode=self.arbiter.mode, perception=self._perception_result,
        )
