"""The scan-config round trip: CONFIG_SET out, CONFIG_APPLIED back, retries, `ConfigState`.

A config sent stays pending until the robot echoes its config_id. The newest one is resent
every CONFIG_RETRY_S until it is (a frame lost on a noisy Bluetooth link must not leave the
window "pending" forever), CONFIG_TRIES times in all, then reported unacknowledged; older
ones are superseded, not retried.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

from backend import protocol as p
from backend.session.timing import TIMER_SLACK_S

if TYPE_CHECKING:
    from backend.session.robot import RobotSession

CONFIG_RETRY_S = 0.5            # resend an unacknowledged CONFIG_SET after this long …
CONFIG_TRIES = 4                # … this many times in all, then report it unacknowledged
PENDING_KEPT = 16               # a robot that never answers: the pending configs stay bounded


@dataclass(frozen=True)
class ConfigState:
    applied: p.ScanConfig | None             # what the robot last said it runs
    applied_id: int | None
    clamped: p.ConfigField                   # fields the robot changed in that answer
    pending: dict[int, p.ScanConfig]         # sent, not yet echoed (config_id → requested)
    requested: p.ScanConfig | None = None    # what that answer answers (None: the robot's own)


class ConfigRoundTrip:
    """One robot's requested and applied scan config. `send` from any thread; `on_applied`
    and `retry` on the link thread; the state is shared under the session's state lock."""

    def __init__(self, session: RobotSession):
        self._s = session
        self._lock = session._lock
        self.applied: p.ScanConfig | None = None
        self.applied_id: int | None = None
        self.clamped = p.ConfigField(0)
        self.requested: p.ScanConfig | None = None
        self.pending: dict[int, p.ScanConfig] = {}
        self._next_id = 1
        self._retry: tuple[int, p.ScanConfig, float, int] | None = None  # id, config, sent, tries

    def send(self, config: p.ScanConfig) -> int:
        """Send CONFIG_SET; returns its config_id. It stays pending until the robot echoes it."""
        s = self._s
        with self._lock:
            config_id = self._next_id
            self._next_id = config_id % 255 + 1  # 1 … 255; 0 is the robot's boot config
            self.pending[config_id] = config
            while len(self.pending) > PENDING_KEPT:
                self.pending.pop(next(iter(self.pending)))
            self._retry = (config_id, config, s.link.clock(), 1)
        s.wire.send(p.ConfigSet(config_id, config))
        s._event("config", f"config {config_id} sent", config_id=config_id)
        return config_id

    def state(self) -> ConfigState:
        with self._lock:
            return ConfigState(self.applied, self.applied_id, self.clamped,
                               dict(self.pending), self.requested)

    def on_applied(self, m: p.ConfigApplied, t: float) -> None:
        clamped = m.clamped.names()
        with self._lock:
            unchanged = (m.config_id, m.config) == (self.applied_id, self.applied)
            requested = self.pending.pop(m.config_id, None)
            if requested is not None:
                self.requested = requested
            elif m.config_id != self.applied_id:  # the robot's own (boot) config
                self.requested = None
            self.applied = m.config
            self.applied_id = m.config_id
            self.clamped = m.clamped
        event = self._s._event
        data: dict[str, Any] = {"config_id": m.config_id, "clamped": list(clamped),
                                "config": asdict(m.config)}
        if clamped:
            event("config", f"config {m.config_id} applied; robot clamped {', '.join(clamped)}",
                  **data)
        elif requested is not None:
            event("config", f"config {m.config_id} applied as sent", **data)
        elif not unchanged:  # a REQUEST answered with what we knew already is no news
            event("config", f"robot runs config {m.config_id}", **data)

    def retry(self, t: float) -> None:
        """Resend the newest unacknowledged config when it is due, or give it up."""
        with self._lock:
            retry = self._retry
            if retry is None:
                return
            config_id, config, sent_t, tries = retry
            if config_id not in self.pending:   # echoed (or superseded): done
                self._retry = None
                return
            if t - sent_t < CONFIG_RETRY_S - TIMER_SLACK_S:
                return
            if tries >= CONFIG_TRIES:
                self._retry = None
                self.pending.pop(config_id, None)
                give_up = True
            else:
                self._retry = (config_id, config, t, tries + 1)
                give_up = False
        s = self._s
        if give_up:
            s._event("error", f"robot did not acknowledge config {config_id} "
                              f"({CONFIG_TRIES} tries, {CONFIG_RETRY_S:.1f} s apart)", t=t,
                     config_id=config_id)
        else:
            s.wire.send(p.ConfigSet(config_id, config))
            s._event("config", f"config {config_id} resent (no answer yet)", t=t,
                     config_id=config_id)

    def due(self) -> float | None:
        """The link time of the next resend, or None if none is waiting."""
        retry = self._retry
        return None if retry is None else retry[2] + CONFIG_RETRY_S
