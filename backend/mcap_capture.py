"""The raw link bytes of an MCAP recording (backend.mcap_recorder), read as a capture.

`McapCaptureReader` has the reading interface of `backend.recording.CaptureReader` — `meta`,
iteration for `Chunk`s in the order they were written, `skipped_bytes`, `damage`,
`damaged_regions`, `close()` — so `replay://run.mcap` plays one robot's `/<r>/link/rx` bytes
exactly as `replay://run.mscap` plays a capture's. Times come back from the MCAP log times
(nanoseconds), i.e. within 0.5 ns of the link clock they were recorded at.

The file is read front to back with the official `mcap` reader's non-seeking reader, which
needs no footer: a recording whose process was killed (no summary, the last chunk unfinished)
replays up to its last finished chunk, and the unreadable tail is reported as damage.
"""
from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.records import Metadata
from mcap.stream_reader import StreamReader

from backend.mcap_recorder import METADATA_PREFIX
from backend.recording import RX, TX, CaptureError, Chunk, Damage

MCAP_MAGIC = b"\x89MCAP0\r\n"
_READ_ERRORS = (McapError, EOFError, ValueError, OSError, KeyError)


def is_mcap(path: str | Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(len(MCAP_MAGIC)) == MCAP_MAGIC
    except OSError:
        return False


def recorded_robots(path: str | Path) -> dict[str, dict]:
    """{prefix: capture header} of the robots in a recording, from its metadata records
    (one per robot, written when it was attached; chunks are skipped, not decompressed)."""
    robots: dict[str, dict] = {}
    try:
        with open(path, "rb") as f:
            for record in StreamReader(f, skip_magic=False, emit_chunks=True).records:
                if isinstance(record, Metadata) and record.name.startswith(METADATA_PREFIX):
                    robots[record.name[len(METADATA_PREFIX) :]] = json.loads(
                        record.metadata.get("meta", "{}")
                    )
    except _READ_ERRORS:
        pass  # a damaged or unfinished tail: the robots found before it
    return robots


class McapCaptureReader:
    def __init__(self, path: str | Path, robot: str | None = None):
        self.path = Path(path)
        if not is_mcap(self.path):
            raise CaptureError(f"{self.path} is not an MCAP file (bad magic)")
        robots = recorded_robots(self.path)
        if not robots:
            raise CaptureError(f"{self.path}: no mirrorscan robot recorded in this MCAP file")
        if robot is None:
            if len(robots) > 1:
                raise CaptureError(
                    f"{self.path} holds {len(robots)} robots: pick one with ?robot=NAME "
                    f"({', '.join(sorted(robots))})"
                )
            robot = next(iter(robots))
        if robot not in robots:
            raise CaptureError(
                f"{self.path}: no robot {robot!r} (recorded: {', '.join(sorted(robots))})"
            )
        self.robot = robot
        self.meta = robots[robot]
        self._topics = {f"/{robot}/link/rx": RX, f"/{robot}/link/tx": TX}
        self._file = open(self.path, "rb")
        self.skipped_bytes = 0
        self.damaged_regions = 0
        self.damage: list[Damage] = []

    def __iter__(self) -> Iterator[Chunk]:
        reader = NonSeekingReader(self._file, validate_crcs=True)
        last_good = 0
        try:
            for _, channel, message in reader.iter_messages(
                topics=list(self._topics), log_time_order=False
            ):
                last_good = self._file.tell()
                yield Chunk(
                    self._topics[channel.topic], message.log_time / 1e9, message.data, last_good
                )
        except _READ_ERRORS as exc:
            # the tail after the last finished chunk (a killed recording) or a damaged record
            size = self.path.stat().st_size
            what = " ".join(str(exc).split()) or type(exc).__name__
            self.damage.append(
                Damage(last_good, max(0, size - last_good), f"unreadable MCAP ({what})")
            )
            self.damaged_regions += 1
            self.skipped_bytes += max(1, size - last_good)

    def close(self) -> None:
        self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
