"""The session's link key: read from the key store at the start, again on `rekey()` (the robot
paired, re-keyed or forgotten while connected; docs/security.md "Keys"), and by itself when
SECURE frames arrive that it cannot open (at most every KEY_LOOK_S: `mirrorscan pair` in a
shell). The link is then secured, re-keyed or unsecured without a reconnect, on the link
thread, between two frames."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

from backend.keystore import KeyStoreError

if TYPE_CHECKING:
    from backend.session.robot import RobotSession

WRONG_KEY_AFTER = 10   # bad tags, none opened: the session says the key looks wrong
KEY_LOOK_S = 1.0       # SECURE frames it cannot open: the session reads the key store again


class LinkKey:
    """One robot's key from a `backend.keystore.KeyStore` (None: no key store, never secured)."""

    def __init__(self, session: RobotSession, keys):
        self._s = session
        self._keys = keys
        self.key = keys.key(session.name) if keys is not None else None
        self._wanted = False          # rekey() → the key store read on the link thread
        self._failures_seen = 0       # SECURE frames not opened, when last looked
        self._next_look_t = -math.inf
        self._wrong_key_said = False

    def endpoint(self):
        """The link's first `security` endpoint, or None (no key store, or no key in it)."""
        return self._keys.endpoint(self._s.name) if self._keys is not None else None

    def rekey(self) -> None:
        self._wanted = True
        self._s._tick_soon()

    def look(self, t: float) -> None:
        """Read the key store again if asked to, or if frames came that did not open (link
        thread, on every batch and tick; usually nothing to do)."""
        if self._keys is None:
            return
        s = self._s
        stats = s.dispatch.decoder.stats
        failures = stats.secure_frames_unverified + stats.secure_frames_rejected
        if failures != self._failures_seen and t >= self._next_look_t:
            self._failures_seen, self._next_look_t = failures, t + KEY_LOOK_S
            self._wanted = True
            security = s.link_security
            if (security is not None and not self._wrong_key_said and security.stats.accepted == 0
                    and security.stats.rejected["bad_tag"] >= WRONG_KEY_AFTER):
                self._wrong_key_said = True  # once: the window's lock and stats keep saying it
                s._event("error", f"{s.name}: none of the robot's frames opens under its "
                         "stored link key (another key?): it refuses our commands; "
                         "pair it again")
        if not self._wanted:
            return
        self._wanted = False
        try:
            key = self._keys.key(s.name)
            if key == self.key:
                return
            endpoint = self._keys.endpoint(s.name) if key is not None else None
        except KeyStoreError as exc:
            s._event("error", f"link key of {s.name}: {exc}")
            return
        s.wire.switch_security(endpoint)
        s.dispatch.decoder.open_secure = endpoint.open if endpoint is not None else None
        self.key, self._wrong_key_said = key, False
        s._event("link", f"{s.name}: new link key from the key store, link secured"
                 if endpoint is not None
                 else f"{s.name}: no link key any more, link not secured")
