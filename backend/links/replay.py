"""`replay://capture.bin` — a raw capture (backend.recording) played back as a robot.

    replay://capture.bin?speed=1     relative path; replay:///abs/path/capture.bin too
    replay://run.mcap?robot=NAME     the raw link bytes of an MCAP recording (backend.mcap_capture)
    options: speed=X (1 = as recorded, "max" or 0 = as fast as possible);
             robot=NAME (MCAP: which robot, needed only when the file holds several)

The received ('R') chunks are handed to the session at their recorded link-clock times, the
session is ticked every 10 ms of replay clock, and `clock()` is the recorded clock — so a
replayed session decodes exactly the frames the live one did. What the session writes is
discarded (there is no robot to hear it). At the end of the capture the link ends by itself.

A damaged chunk is skipped and the replay resynchronises on the next good one
(`CaptureReader`); each damaged stretch is reported as the link going LOST (detail: where and
how many bytes) and CONNECTED again, and `skipped_bytes` / `damage` say what was lost in all.

The rig geometry recorded in the capture's header becomes the link's `mount`, so the replayed
session reconstructs with the same mount as the live one. It is checked as a scene file's rig
is (`backend.sim.scene.mount_from_fields`): a malformed or out-of-range rig is a LinkError,
never a silent fall-back to the default geometry. A capture with no rig at all (not written by
a session) replays with the user's rig, like a live serial robot.
"""
from __future__ import annotations

from backend.recording import RX, CaptureError, CaptureReader

from .base import TICK_S, Link, LinkError, LinkState, Pacer
from .sim import parse_speed


def _recorded_mount(meta: dict, path):
    """The rig the capture was made with (written by RobotSession.start_capture), None if the
    header has none; LinkError (one line) if it is malformed or out of range."""
    from backend.sim.scene import SceneError, mount_from_fields

    if "mount" not in meta:
        return None
    try:
        return mount_from_fields(meta["mount"], f"{path} header")
    except (SceneError, ValueError) as exc:
        raise LinkError(f"unusable rig in capture: {exc}") from None


def _open_reader(path, robot=None):
    """A capture reader for an MSCAP file, or for one robot's raw bytes in an MCAP recording."""
    try:
        with open(path, "rb") as f:
            mcap = f.read(8) == b"\x89MCAP0\r\n"   # the MCAP magic
    except OSError:
        mcap = False   # CaptureReader says why, in its words
    if mcap:
        try:
            from backend.mcap_capture import McapCaptureReader
        except ImportError as exc:
            raise CaptureError(
                "replaying MCAP needs the foxglove extra "
                f"(pip install 'mirrorscan[foxglove]'): {exc}"
            ) from None
        return McapCaptureReader(path, robot)
    if robot is not None:
        raise CaptureError(f"robot={robot} only applies to MCAP recordings, not {path}")
    return CaptureReader(path)


class ReplayLink(Link):
    scheme = "replay"

    def __init__(self, uri: str, reader: CaptureReader, speed: float = 1.0):
        super().__init__(uri)
        self.path = reader.path
        self.meta = reader.meta
        self.mount = _recorded_mount(reader.meta, reader.path)
        self._reader = reader
        self._damage_reported = 0
        self._chunks = iter(reader)
        self._pacer = Pacer(speed)
        self._pending = self._next_chunk()  # the first chunk fixes the replay clock's start
        self._t = self._pending.t if self._pending is not None else 0.0
        self.discarded_write_bytes = 0

    @classmethod
    def from_uri(cls, uri, parts, options) -> ReplayLink:
        path = parts.netloc + parts.path
        if not path:
            raise LinkError(f"no capture file in {uri!r} (expected replay://capture.bin)")
        speed = parse_speed(options.get("speed", 1))
        try:
            reader = _open_reader(path, options.get("robot"))
        except CaptureError as exc:
            raise LinkError(str(exc)) from None
        try:
            return cls(uri, reader, speed)
        except LinkError:
            reader.close()
            raise

    @property
    def skipped_bytes(self) -> int:
        """Bytes of damaged chunks skipped so far."""
        return self._reader.skipped_bytes

    @property
    def damage(self):
        """The damaged stretches skipped so far (`recording.Damage`, the first 100)."""
        return list(self._reader.damage)

    def damage_summary(self) -> str:
        """One line on what was skipped ("" if nothing was)."""
        reader = self._reader
        if not reader.skipped_bytes:
            return ""
        first = reader.damage[0]
        places = "1 place" if reader.damaged_regions == 1 else f"{reader.damaged_regions} places"
        return (f"{self.path} is damaged: skipped {reader.skipped_bytes} bytes in {places} "
                f"(first at byte {first.offset}: {first.what}); the rest was replayed")

    def _next_chunk(self):
        """The next received chunk (damaged ones skipped), or None at the end."""
        for chunk in self._chunks:
            if chunk.direction == RX:
                return chunk
        return None

    def _report_damage(self) -> None:
        """Each damaged stretch found since the last call: LOST (where, how much), then
        CONNECTED again where the replay picks up."""
        kept = self._reader.damage
        while self._damage_reported < len(kept):
            damage = kept[self._damage_reported]
            self._damage_reported += 1
            self._set_state(LinkState.LOST, damage.text(self.path))
            self._set_state(LinkState.CONNECTED, f"replaying {self.path} (resynchronised at byte "
                                                 f"{damage.offset + damage.length})")

    def clock(self) -> float:
        return self._t

    def write(self, data: bytes) -> None:
        self.discarded_write_bytes += len(data)

    def _close_transport(self) -> None:
        self._reader.close()

    def _run(self) -> None:
        self._set_state(LinkState.CONNECTED, f"replaying {self.path}")
        self._end_detail = "end of capture"
        self._report_damage()  # damage before the first good chunk
        while not self._should_stop():
            wait = self._pacer.delay(self._t)
            if wait:
                self._stop.wait(wait)
                continue
            while self._pending is not None and self._pending.t <= self._t:
                self._emit_bytes(self._pending.data, self._pending.t)
                self._pending = self._next_chunk()
                self._report_damage()
            if self._pending is None:
                self._tick(self._t)
                if self.skipped_bytes:
                    self._end_detail = (
                        f"end of capture ({self.skipped_bytes} damaged bytes skipped)"
                    )
                return
            self._t += TICK_S
            self._tick(self._t)
