"""One robot's session: bytes from its link → messages → points and state; commands back.

`RobotSession` (robot.py) is the link's sink and a thin facade: it composes one part per
concern and wires them, as cflib's `Crazyflie` composes its subsystems.

    events.py              Event, EventBus: what happened, for logs and the GUI
    stats.py               Counters (link thread) and SessionStats (what the GUI reads of them)
    wire.py                Wire: frames out (sealed, SECURE ones spaced, in seq order), capture
    dispatch.py            Dispatch: bytes → protocol.Decoder → messages → their handlers;
                           slices → PointBuffer, planar chunks → PlanarRotations
    reports.py             RobotReports: pose, state bits, telemetry, robot errors and boots
    config.py              ConfigRoundTrip, ConfigState: CONFIG_SET / CONFIG_APPLIED, retries
    perception_cadence.py  PerceptionCadence: 10 Hz and per slice batch, deferred on a hub,
                           on demand (`want_perception`); the latest verdict
    drive_cadence.py       DriveCadence: HEARTBEAT, the 20 Hz DRIVE keep-alive, reacting DRIVEs
                           and their rate limits, ESTOP and its repeat
    rig.py                 RigSwitch: set_mount / set_profile, applied between two batches
    link_key.py            LinkKey: the robot's link key, read again on rekey() or on frames
                           that do not open
    api.py                 Session: the typed Protocol the terminal uses, which RobotSession,
                           process.RemoteSession and fleet.client.FleetSession implement

Nothing here is global: several sessions (one per robot) run side by side independently.
"""
from backend.session.api import ArbiterCommands, Session, SessionLink, SessionSnapshot
from backend.session.config import CONFIG_RETRY_S, CONFIG_TRIES, ConfigState
from backend.session.drive_cadence import (
    DRIVE_PERIOD_S,
    DRIVE_REACT_GAP_S,
    DRIVE_REACT_TURN_MRAD_S,
    DRIVE_ZERO_TAIL_S,
    ESTOP_REPEAT_S,
    HEARTBEAT_PERIOD_S,
)
from backend.session.events import EVENT_KINDS, EVENTS_KEPT, Event, EventBus
from backend.session.link_key import KEY_LOOK_S, WRONG_KEY_AFTER
from backend.session.perception_cadence import (
    PERCEPTION_MIN_GAP_S,
    PERCEPTION_PERIOD_S,
    SILENT_PERCEPTION_PERIOD_S,
)
from backend.session.robot import DEFAULT_CAPACITY, SILENCE_LOST_S, RobotSession
from backend.session.stats import LATENCY_WINDOW, RATE_WINDOW_S, SessionStats
from backend.session.wire import SECURE_SPACING_S

__all__ = [
    "CONFIG_RETRY_S",
    "CONFIG_TRIES",
    "DEFAULT_CAPACITY",
    "DRIVE_PERIOD_S",
    "DRIVE_REACT_GAP_S",
    "DRIVE_REACT_TURN_MRAD_S",
    "DRIVE_ZERO_TAIL_S",
    "ESTOP_REPEAT_S",
    "EVENTS_KEPT",
    "EVENT_KINDS",
    "HEARTBEAT_PERIOD_S",
    "KEY_LOOK_S",
    "LATENCY_WINDOW",
    "PERCEPTION_MIN_GAP_S",
    "PERCEPTION_PERIOD_S",
    "RATE_WINDOW_S",
    "SECURE_SPACING_S",
    "SILENCE_LOST_S",
    "SILENT_PERCEPTION_PERIOD_S",
    "WRONG_KEY_AFTER",
    "ArbiterCommands",
    "ConfigState",
    "Event",
    "EventBus",
    "RobotSession",
    "Session",
    "SessionLink",
    "SessionSnapshot",
    "SessionStats",
]
