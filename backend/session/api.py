"""What the terminal sees of a session: `SessionSnapshot` and the `Session` protocol.

The terminal (app/, widgets/) is typed against `Session`, not against `RobotSession`: a robot
may be a local `RobotSession`, a `backend.process.RemoteSession` (the backend in its own
process) or a `backend.fleet.client.FleetSession` (a robot of a Zenoh fleet); all three
implement it (tests/test_session_api.py checks that, statically and by member).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from backend.control import DriveCommand, Mode
from backend.links import LinkState

if TYPE_CHECKING:
    from backend import protocol as p
    from backend.geometry import Mount
    from backend.perception import PerceptionResult
    from backend.planar import Scan
    from backend.points import PointSet
    from backend.profile import RobotProfile
    from backend.session.config import ConfigState
    from backend.session.events import EventBus
    from backend.session.stats import SessionStats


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


class SessionLink(Protocol):
    """The session's link as the terminal sees it."""

    @property
    def uri(self) -> str: ...
    @property
    def running(self) -> bool: ...
    @property
    def state(self) -> LinkState: ...
    def clock(self) -> float: ...


class ArbiterCommands(Protocol):
    """The operator's commands to the arbiter (backend.control.Arbiter), stamped `now` with
    the session's link clock; the one way the terminal drives or stops a robot."""

    def take_manual(self, now: float, reason: str | None = None) -> bool: ...
    def manual_setpoint(self, speed_mm_s: float, turn_mrad_s: float, now: float) -> bool: ...
    def engage_auto(self, now: float, reason: str = ...) -> bool: ...
    def stop(self, now: float, reason: str = ...) -> bool: ...
    def estop(self, now: float, reason: str = ...) -> None: ...
    def reset_estop(self, now: float, reason: str = ...) -> bool: ...
    def set_speed_cap(self, max_speed_mm_s: float) -> None: ...


class Session(Protocol):
    """One robot as the terminal uses it: names, rig and profile, events, the link, the
    arbiter's commands, start/stop, snapshots and the config, rig and profile changes."""

    @property
    def name(self) -> str: ...
    @property
    def mount(self) -> Mount: ...
    @property
    def profile(self) -> RobotProfile: ...
    @property
    def events(self) -> EventBus: ...
    @property
    def link(self) -> SessionLink: ...
    @property
    def arbiter(self) -> ArbiterCommands: ...
    @property
    def link_state(self) -> LinkState: ...

    def start(self) -> None: ...
    def stop(self) -> None: ...
    def snapshot(self, points: bool = True, max_age: float | None = None,
                 max_points: int | None = None) -> SessionSnapshot: ...
    def set_config(self, config: p.ScanConfig) -> int: ...
    def set_mount(self, mount: Mount) -> None: ...
    def set_profile(self, profile: RobotProfile) -> None: ...
