"""Sessions out to the robotics ecosystem: MCAP recordings and a live Foxglove WebSocket server.

A `Publisher` is one foxglove-sdk `Context` with its sinks — an MCAP file (`record=`), a
WebSocket server (`serve=`), or both. `Publisher.attach(session)` gives the robot its channels
under its own prefix (`/<robot>/…`, frames `<robot>/odom` …) and becomes the session's capture
writer (`RobotSession.start_capture`), so it sees every byte received and sent on the link
thread, exactly where the MSCAP writer does, and then the messages the session decoded from
them (`on_messages`). From those and the session's state it logs, each channel only while
some sink (the file, a subscribed viewer) wants it:

    /<r>/link/rx, /<r>/link/tx   the raw link bytes, link-clock log times (replay://run.mcap)
    /<r>/points                  foxglove.PointCloud: the session's new 3D points (x y z time sweep)
    /<r>/scan                    foxglove.LaserScan: each planar rotation, binned by bearing
    /<r>/tf                      foxglove.FrameTransforms: odom → base → lidar → mirror (live α)
    /<r>/obstacles               foxglove.SceneUpdate: obstacle boxes and the drive corridor
    /<r>/telemetry, /<r>/mode, /<r>/config   JSON (with JSON schemas)
    /<r>/log                     foxglove.Log: the session's event log

All log times are the link clock in nanoseconds (simulated time for sim://), so a recording
plays in step with the bytes it came from. docs/recording.md has the details.

Crash safety: the MCAP writer is flushed (its open chunk finished and written) at least every
`FLUSH_PERIOD_S` wall seconds while data comes in, so a process killed outright loses at most
that much; the footer-less file still reads with the official reader (`backend.mcap_capture`).
"""
from __future__ import annotations

import json
import math
import re
import threading
import time
from dataclasses import fields
from pathlib import Path
from typing import Any

import foxglove
import numpy as np
from foxglove.channels import (
    FrameTransformsChannel,
    LaserScanChannel,
    LogChannel,
    PointCloudChannel,
    SceneUpdateChannel,
)
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from foxglove.messages import (
    Color,
    CubePrimitive,
    FrameTransform,
    FrameTransforms,
    LaserScan,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    PackedElementField,
    PackedElementFieldNumericType,
    Point3,
    PointCloud,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    Timestamp,
    Vector3,
)

from backend import protocol as p
from backend.recording import RX, TX, CaptureError

FLUSH_PERIOD_S = 0.5          # wall seconds: what a SIGKILL can cost at most
POINTS_PERIOD_S = 0.1         # link clock: new points go out this often …
STATE_PERIOD_S = 0.5          # … obstacles, corridor and mode this often (a snapshot and the
                              # obstacle clustering each time: 2 Hz keeps recording cheap)
TF_PERIOD_S = 0.1             # link clock: frame tree at most this often
SCAN_BIN_DEG = 1                   # LaserScan bins (the planar samples are not evenly spaced)
SCAN_BIN_RAD = math.radians(SCAN_BIN_DEG)
SCAN_BINS = 360 // SCAN_BIN_DEG
_HALF_TURN_Q6, _BIN_Q6 = 180 * 64, SCAN_BIN_DEG * 64   # β comes in 1/64 degree
_LAST_CHUNK = int(p.PlanarFlag.LAST_CHUNK)   # a plain int: IntFlag's & costs microseconds
RAW_ENCODING = "mirrorscan.link-bytes"   # the message is the bytes as they crossed the link
RAW_SCHEMA = "mirrorscan.LinkBytes"
DEFAULT_FOXGLOVE_HOST = "127.0.0.1"
# + prefix: one metadata record per robot (its capture header)
METADATA_PREFIX = "mirrorscan.robot/"

# The window's colours (widgets/topview.py, widgets/view3d.py), RGBA 0–1.
OBSTACLE_RGBA = (255 / 255, 180 / 255, 50 / 255, 0.35)
BLOCKING_RGBA = (255 / 255, 60 / 255, 40 / 255, 0.5)
CORRIDOR_RGBA = (60 / 255, 240 / 255, 115 / 255, 0.9)

_OBSTACLE, _BLOCKING, _CORRIDOR = (Color(r=c[0], g=c[1], b=c[2], a=c[3])
                                   for c in (OBSTACLE_RGBA, BLOCKING_RGBA, CORRIDOR_RGBA))
_IDENTITY = Pose(
    position=Vector3(x=0.0, y=0.0, z=0.0), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
)

POINT_DTYPE = np.dtype(
    [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("time", "<f8"), ("sweep", "<u4")]
)
_F = PackedElementFieldNumericType
POINT_FIELDS = [PackedElementField(name="x", offset=0, type=_F.Float32),
                PackedElementField(name="y", offset=4, type=_F.Float32),
                PackedElementField(name="z", offset=8, type=_F.Float32),
                PackedElementField(name="time", offset=12, type=_F.Float64),
                PackedElementField(name="sweep", offset=20, type=_F.Uint32)]

_LOG_LEVEL = {"error": LogLevel.Error, "link": LogLevel.Warning, "mode": LogLevel.Info,
              "control": LogLevel.Info, "config": LogLevel.Info, "info": LogLevel.Info}


def _json_schema(title: str, props: dict) -> dict:
    return {"title": title, "type": "object", "properties": props}


_TELEMETRY_FIELDS = tuple(f.name for f in fields(p.Telemetry))
TELEMETRY_SCHEMA = _json_schema("mirrorscan.Telemetry",
                                {name: {"type": "integer"} for name in _TELEMETRY_FIELDS})
MODE_SCHEMA = _json_schema(
    "mirrorscan.Mode",
    {
        "mode": {"type": "string"},
        "robot_state": {"type": "integer"},
        "estop_engaged": {"type": "boolean"},
        "speed_mm_s": {"type": "integer"},
        "turn_mrad_s": {"type": "integer"},
        "reason": {"type": "string"},
        "link_state": {"type": "string"},
    },
)
CONFIG_SCHEMA = _json_schema(
    "mirrorscan.ConfigApplied",
    {
        "config_id": {"type": "integer"},
        "clamped": {"type": "integer"},
        "config": {
            "type": "object",
            "properties": {n: {"type": "integer"} for n in p.ScanConfig.FIELD_NAMES},
        },
    },
)


def topic_prefix(name: str) -> str:
    """A robot's name as a topic/frame prefix: 'sim://demo' → 'sim_demo'."""
    return re.sub(r"[^A-Za-z0-9_-]+", "_", name).strip("_") or "robot"


def ns(t: float) -> int:
    """Link-clock seconds → MCAP nanoseconds (≥ 0)."""
    return max(0, int(round(t * 1e9)))


def _stamp(t: float) -> Timestamp:
    n = ns(t)
    return Timestamp(sec=n // 1_000_000_000, nsec=n % 1_000_000_000)


def _yaw_quat(yaw: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def _matrix_quat(m: np.ndarray) -> Quaternion:
    """A rotation matrix as a unit quaternion (Shepperd's method, the largest-pivot branch)."""
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        w, x, y, z = (
            s / 4,
            (m[2, 1] - m[1, 2]) / s,
            (m[0, 2] - m[2, 0]) / s,
            (m[1, 0] - m[0, 1]) / s,
        )
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        w, x, y, z = (
            (m[2, 1] - m[1, 2]) / s,
            s / 4,
            (m[0, 1] + m[1, 0]) / s,
            (m[0, 2] + m[2, 0]) / s,
        )
    elif m[1, 1] >= m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        w, x, y, z = (
            (m[0, 2] - m[2, 0]) / s,
            (m[0, 1] + m[1, 0]) / s,
            s / 4,
            (m[1, 2] + m[2, 1]) / s,
        )
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        w, x, y, z = (
            (m[1, 0] - m[0, 1]) / s,
            (m[0, 2] + m[2, 0]) / s,
            (m[1, 2] + m[2, 1]) / s,
            s / 4,
        )
    return Quaternion(x=float(x), y=float(y), z=float(z), w=float(w))


class Publisher:
    """One foxglove Context with an MCAP file and/or a live WebSocket server for its robots."""

    def __init__(self, record: str | Path | None = None, serve: tuple[str, int] | None = None):
        self.context = foxglove.Context()
        self.path: Path | None = None
        self._writer: Any = None  # the SDK's MCAPWriter while recording
        self.server = None
        self._lock = threading.Lock()
        self._last_flush = time.monotonic()
        self._robots: list[RobotChannels] = []
        self.error: str | None = None
        self.recording_started: float | None = None   # time.monotonic() of start_recording
        if record is not None:
            self.start_recording(record)
        if serve is not None:
            host, port = serve
            try:
                self.server = foxglove.start_server(name="mirrorscan", host=host, port=port,
                                                    context=self.context)
            except Exception as exc:
                self.close()
                raise CaptureError(f"cannot start the Foxglove server on {host}:{port}: "
                                   f"{' '.join(str(exc).split())}") from None

    @property
    def port(self) -> int | None:
        return None if self.server is None else self.server.port

    @property
    def recording(self) -> bool:
        return self._writer is not None

    @property
    def robots(self) -> list[RobotChannels]:
        with self._lock:
            return list(self._robots)

    def start_recording(self, path: str | Path) -> None:
        """Record every channel to a new MCAP file from now on (CaptureError, one line)."""
        options = MCAPWriteOptions(compression=MCAPCompression.Zstd, compression_threads=0)
        with self._lock:
            if self._writer is not None:
                raise CaptureError(f"already recording to {self.path}")
            try:
                writer = foxglove.open_mcap(path, allow_overwrite=True, context=self.context,
                                            writer_options=options)
            except Exception as exc:  # the SDK raises its own FoxgloveError for I/O problems
                raise CaptureError(
                    f"cannot write recording {path}: {' '.join(str(exc).split())}"
                ) from None
            self._writer, self.path, self.error = writer, Path(path), None
            self._last_flush = self.recording_started = time.monotonic()
            for robot in self._robots:
                self._write_header(robot)

    def _write_header(self, robot: RobotChannels) -> None:
        """The robot's capture header (uri, name, rig …) as a metadata record: a replay
        reconstructs with the rig used live. Caller holds the lock."""
        self._writer.write_metadata(
            f"{METADATA_PREFIX}{robot.prefix}",
            {"prefix": robot.prefix, "meta": json.dumps(robot.header, sort_keys=True)},
        )

    def stop_recording(self) -> None:
        """Finish the file (summary and footer); the live server, if any, goes on."""
        for robot in self.robots:
            robot.publish_state()   # what the last bytes led to goes into the file
        with self._lock:
            writer, self._writer = self._writer, None
            self.recording_started = None
        if writer is not None:
            try:
                writer.close()
            except Exception as exc:
                self._failed(f"recording {self.path}: {' '.join(str(exc).split())}")

    def attach(self, session, meta: dict | None = None, owned: bool = False) -> RobotChannels:
        """Give `session` its channels and make them its capture writer. `meta` is added to
        its header. `owned`: the session's stop_capture closes the publisher too."""
        header = {
            "uri": session.link.uri,
            "name": session.name,
            "mount": {
                f.name: getattr(session.mount, f.name) for f in fields(session.mount) if f.init
            },
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            **(meta or {}),
        }
        robot = RobotChannels(self, session, header, owned=owned)
        with self._lock:
            self._robots.append(robot)
            if self._writer is not None:
                self._write_header(robot)
        session.start_capture(robot)
        return robot

    def size_bytes(self) -> int:
        try:
            return self.path.stat().st_size if self.path is not None else 0
        except OSError:
            return 0

    def maybe_flush(self) -> None:
        """Finish the open chunk if the last flush is FLUSH_PERIOD_S old (any thread)."""
        if self._writer is None:
            return
        now = time.monotonic()
        if now - self._last_flush < FLUSH_PERIOD_S:
            return
        with self._lock:
            if self._writer is None or now - self._last_flush < FLUSH_PERIOD_S:
                return
            self._last_flush = now
            try:
                self._writer.flush()
                return
            except Exception as exc:  # disk full …: stop recording, keep the robots running
                self._writer = None
                error = f"recording {self.path} stopped: {' '.join(str(exc).split())}"
        self._failed(error)

    def _failed(self, error: str) -> None:
        self.error = error
        for robot in self.robots:
            robot.report(error)

    def close(self) -> None:
        """Publish what the robots still hold, detach them, close the file (footer) and the
        server."""
        self.stop_recording()
        with self._lock:
            robots, self._robots = self._robots, []
            server, self.server = self.server, None
        for robot in robots:
            robot.detach()
        if server is not None:
            server.stop()


def record_session(session, path, meta: dict | None = None) -> RobotChannels:
    """`session.start_capture("run.mcap")`: a file of its own for one robot."""
    publisher = Publisher(record=path)
    return publisher.attach(session, meta, owned=True)


class RobotChannels:
    """One robot's channels; the session's capture writer (`write`, `close`, `error`, `path`)."""

    def __init__(self, publisher: Publisher, session, header: dict, owned: bool = False):
        self.publisher = publisher
        self._owned = owned
        self.session = session
        self.header = header
        self.error: str | None = None   # (the session reads it if write() says False)
        self.prefix = prefix = topic_prefix(session.name)
        self.frames = {k: f"{prefix}/{k}" for k in ("odom", "base", "lidar", "mirror")}
        ctx = publisher.context
        raw_schema = foxglove.Schema(name=RAW_SCHEMA, encoding="", data=b"")
        meta = {"robot": session.name, "uri": session.link.uri}
        def raw_channel(direction: str) -> foxglove.Channel:
            return foxglove.Channel(f"/{prefix}/link/{direction}", message_encoding=RAW_ENCODING,
                                    schema=raw_schema, context=ctx,
                                    metadata={**meta, "direction": direction})

        self.rx, self.tx = raw_channel("rx"), raw_channel("tx")
        self.points = PointCloudChannel(f"/{prefix}/points", context=ctx)
        self.scan = LaserScanChannel(f"/{prefix}/scan", context=ctx)
        self.tf = FrameTransformsChannel(f"/{prefix}/tf", context=ctx)
        self.scene = SceneUpdateChannel(f"/{prefix}/obstacles", context=ctx)
        self.log = LogChannel(f"/{prefix}/log", context=ctx)
        self.telemetry = foxglove.Channel(
            f"/{prefix}/telemetry", schema=TELEMETRY_SCHEMA, context=ctx
        )
        self.mode = foxglove.Channel(f"/{prefix}/mode", schema=MODE_SCHEMA, context=ctx)
        self.config = foxglove.Channel(f"/{prefix}/config", schema=CONFIG_SCHEMA, context=ctx)
        self._derived = True          # False after a failure in the derived channels
        self._write_lock = threading.Lock()
        self._closed = False
        self._last_t = 0.0
        self._points_seen = session.points.appended   # points published (PointBuffer.appended)
        self._next_state_t = -math.inf
        self._next_points_t = -math.inf
        self._next_tf_t = -math.inf
        self._tf_dirty = True
        self._pose = (0.0, 0.0, 0.0)
        # (mount, its base → lidar transform parts, the hinge)
        self._rig: tuple[Any, ...] | None = None
        self._alpha = 0.0
        self._planar: list[p.PlanarScan] = []
        self._perception = None
        self._mode_key: tuple | None = None
        self.counts = {"points": 0, "point_messages": 0, "scans": 0, "log": 0}
        self.bytes = {RX: 0, TX: 0}
        self._unsubscribe = session.events.subscribe(self._on_event)

    # -- the capture-writer interface (RobotSession.start_capture) -----------------------------
    def write(self, direction: str, t: float, data: bytes) -> bool:
        if self._closed:
            return False
        if not data:
            return True
        with self._write_lock:
            t = max(float(t), self._last_t)   # two threads (link, GUI) may race by a hair
            self._last_t = t
            self.bytes[direction] += len(data)
            # the SDK's channel itself (`base`): its Python wrapper looks up the encoding
            # and type-checks every message, a cost on each of the link's chunks
            channel = (self.rx if direction == RX else self.tx).base
            if channel.has_sinks():
                channel.log(bytes(data), ns(t))
        self.publisher.maybe_flush()
        return True

    def on_messages(self, messages: list, t: float) -> None:
        """The messages the session decoded from the bytes it received at `t`, after its own
        handlers ran (link thread): the derived channels come from these."""
        with self._write_lock:
            if self._closed or not self._derived:
                return
            try:
                self._on_rx(messages, max(float(t), self._last_t))
            except Exception as exc:  # a bug here must not stop the link: keep the raw bytes
                self._derived = False
                self.report(f"recording {self.path or '(live)'}: only raw bytes from now on "
                            f"({type(exc).__name__}: {exc})")

    @property
    def path(self) -> Path | None:
        return self.publisher.path

    def close(self) -> None:
        """The session stopped its capture: publish what is left, write no more."""
        self.finish()
        if self._owned:
            self.publisher.close()

    def detach(self) -> None:
        """The publisher closes: leave the session (its capture slot) as if never attached."""
        self.finish()
        if self.session.wire.capture is self:   # not a newer capture
            self.session.stop_capture()

    def report(self, text: str) -> None:
        """One line into the session's event log (any thread)."""
        from backend.session import Event
        self.session.events.publish(Event(self._last_t, "error", text))

    def flush(self) -> None:
        self.publisher.maybe_flush()

    # -- derived channels (link thread) -------------------------------------------------------
    def _on_rx(self, messages: list, t: float) -> None:
        # The session has handled these messages: its state (points, verdict) includes them.
        if t >= self._next_points_t:
            self._next_points_t = t + POINTS_PERIOD_S
            self._publish_points(t)
        if t >= self._next_state_t:
            self._next_state_t = t + STATE_PERIOD_S
            self._publish_state(t)
        for m in messages:
            if isinstance(m, p.ScanSlice):
                self._alpha = m.alpha_meas_cdeg * math.pi / 18000.0
                self._tf_dirty = True
            elif isinstance(m, p.Odometry):
                self._pose = (m.x_mm / 1000.0, m.y_mm / 1000.0, m.heading_mrad / 1000.0)
                self._tf_dirty = True
            elif isinstance(m, p.PlanarScan):
                self._on_planar(m, t)
            elif isinstance(m, p.Telemetry) and self.telemetry.has_sinks():
                self.telemetry.log({k: getattr(m, k) for k in _TELEMETRY_FIELDS}, log_time=ns(t))
            elif isinstance(m, p.ConfigApplied):
                self.config.log(
                    {
                        "config_id": m.config_id,
                        "clamped": m.clamped,
                        "config": {n: int(getattr(m.config, n)) for n in m.config.FIELD_NAMES},
                    },
                    log_time=ns(t),
                )
        if self._tf_dirty and t >= self._next_tf_t and self.tf.has_sinks():
            self._next_tf_t = t + TF_PERIOD_S
            self._tf_dirty = False
            self._publish_tf(t)

    def _publish_state(self, t: float) -> None:
        mode, robot_state, estop, drive, perception = self.session.status()
        self._publish_points(t)
        key = (mode.value, robot_state, estop, drive.speed_mm_s, drive.turn_mrad_s, drive.note,
               self.session.link_state.value)
        if key != self._mode_key and self.mode.has_sinks():   # (a new subscriber gets it next)
            self._mode_key = key
            self.mode.log(
                dict(
                    zip(
                        (
                            "mode",
                            "robot_state",
                            "estop_engaged",
                            "speed_mm_s",
                            "turn_mrad_s",
                            "reason",
                            "link_state",
                        ),
                        key,
                        strict=False,
                    )
                ),
                log_time=ns(t),
            )
        if perception is not None and perception is not self._perception and self.scene.has_sinks():
            self._perception = perception
            self._publish_scene(perception)

    def _publish_points(self, t: float) -> None:
        total = self.session.points.appended
        new = total - self._points_seen
        if new <= 0:
            return
        self._points_seen = total
        if not self.points.has_sinks():   # nobody to send them to: skip them
            return
        cloud = self.session.points.newest(new)
        n = len(cloud)
        if n == 0:
            return
        packed = np.empty(n, POINT_DTYPE)
        packed["x"], packed["y"], packed["z"] = cloud.xyz[:, 0], cloud.xyz[:, 1], cloud.xyz[:, 2]
        packed["time"], packed["sweep"] = cloud.t, cloud.sweep
        self.points.log(
            PointCloud(
                timestamp=_stamp(float(cloud.t[-1])),
                frame_id=self.frames["odom"],
                pose=_IDENTITY,
                point_stride=POINT_DTYPE.itemsize,
                fields=POINT_FIELDS,
                data=packed.tobytes(),
            ),
            log_time=ns(t),
        )
        self.counts["points"] += n
        self.counts["point_messages"] += 1

    def _on_planar(self, m: p.PlanarScan, t: float) -> None:
        if self._planar and m.rotation != self._planar[0].rotation:
            self._planar = []   # the rest of a rotation was lost: start over
        self._planar.append(m)
        if not m.flags & _LAST_CHUNK:
            return
        chunks, self._planar = self._planar, []
        if not self.scan.has_sinks():   # a live viewer that shows no scan, and no file
            return
        beta_q6, distance_mm, _ = p.unpack_chunks([(c.samples, c.beta_start_q6) for c in chunks])
        # The LIDAR's ray at β leaves along (−cos β, sin β, 0): bearing π − β in its frame;
        # in whole 1/64 degrees, so the bin of a sample is exact integer arithmetic.
        index = np.remainder(_HALF_TURN_Q6 - beta_q6, 2 * _HALF_TURN_Q6) // _BIN_Q6
        ranges = np.full(SCAN_BINS, np.inf)
        np.minimum.at(ranges, index, distance_mm / 1000.0)
        self.scan.log(LaserScan(timestamp=_stamp(t), frame_id=self.frames["lidar"],
                                pose=_IDENTITY,
                                start_angle=0.0, end_angle=(SCAN_BINS - 1) * SCAN_BIN_RAD,
                                ranges=ranges.tolist(), intensities=[]), log_time=ns(t))
        self.counts["scans"] += 1

    def _publish_tf(self, t: float) -> None:
        mount = self.session.mount
        if self._rig is None or self._rig[0] is not mount:  # base → lidar: fixed per rig
            self._rig = (
                mount,
                Vector3(x=mount.x, y=mount.y, z=mount.height),
                _matrix_quat(mount.rotation),
                Vector3(x=-mount.mirror_offset, y=0.0, z=0.0),
            )
        _, lidar_at, lidar_rot, hinge = self._rig
        x, y, heading = self._pose
        stamp = _stamp(t)
        f = self.frames
        half = self._alpha / 2   # the mirror turns about its hinge (LIDAR y) by α
        self.tf.log(
            FrameTransforms(
                transforms=[
                    FrameTransform(
                        timestamp=stamp,
                        parent_frame_id=f["odom"],
                        child_frame_id=f["base"],
                        translation=Vector3(x=x, y=y, z=0.0),
                        rotation=_yaw_quat(heading),
                    ),
                    FrameTransform(
                        timestamp=stamp,
                        parent_frame_id=f["base"],
                        child_frame_id=f["lidar"],
                        translation=lidar_at,
                        rotation=lidar_rot,
                    ),
                    FrameTransform(
                        timestamp=stamp,
                        parent_frame_id=f["lidar"],
                        child_frame_id=f["mirror"],
                        translation=hinge,
                        rotation=Quaternion(x=0.0, y=math.sin(half), z=0.0, w=math.cos(half)),
                    ),
                ]
            ),
            log_time=ns(t),
        )

    def _publish_scene(self, result) -> None:
        """Obstacles (boxes) and the corridor (a loop) in the odometry frame: the result is in
        the robot frame at its pose, so each is placed with that pose."""
        x0, y0, heading = result.pose
        c, s = math.cos(heading), math.sin(heading)
        stamp = _stamp(result.t)
        obstacles = result.obstacles
        cubes = []
        if obstacles:
            lo = np.array([o.lo for o in obstacles], float)
            hi = np.array([o.hi for o in obstacles], float)
            mid, size = (lo + hi) / 2, hi - lo
            ox = x0 + c * mid[:, 0] - s * mid[:, 1]
            oy = y0 + s * mid[:, 0] + c * mid[:, 1]
            turn = _yaw_quat(heading)
            for o, px, py, pz, (sx, sy, sz) in zip(
                obstacles, ox.tolist(), oy.tolist(), mid[:, 2].tolist(), size.tolist(), strict=False
            ):
                cubes.append(
                    CubePrimitive(
                        pose=Pose(position=Vector3(x=px, y=py, z=pz), orientation=turn),
                        size=Vector3(x=sx, y=sy, z=sz),
                        color=_BLOCKING if o.in_corridor else _OBSTACLE,
                    )
                )
        polygon = np.asarray(result.corridor.polygon, float).reshape(-1, 2)
        lines = []
        if len(polygon):
            px = (x0 + c * polygon[:, 0] - s * polygon[:, 1]).tolist()
            py = (y0 + s * polygon[:, 0] + c * polygon[:, 1]).tolist()
            lines.append(
                LinePrimitive(
                    type=LinePrimitiveLineType.LineLoop,
                    pose=_IDENTITY,
                    thickness=2.0,
                    scale_invariant=True,
                    points=[Point3(x=a, y=b, z=0.0) for a, b in zip(px, py, strict=False)],
                    color=_CORRIDOR,
                )
            )
        self.scene.log(SceneUpdate(entities=[
            SceneEntity(timestamp=stamp, frame_id=self.frames["odom"], id="obstacles", cubes=cubes),
            SceneEntity(timestamp=stamp, frame_id=self.frames["odom"], id="corridor", lines=lines),
        ]), log_time=ns(result.t))

    def _on_event(self, event) -> None:
        if self._closed or not self.log.has_sinks():
            return
        self.log.log(Log(timestamp=_stamp(event.t), level=_LOG_LEVEL.get(event.kind, LogLevel.Info),
                         message=event.text, name=f"{self.prefix}/{event.kind}", file="", line=0),
                     log_time=ns(event.t))
        self.counts["log"] += 1

    def publish_state(self) -> None:
        """Publish the state the last bytes led to now (any thread)."""
        with self._write_lock:
            if not self._closed and self._derived:
                self._publish_state(self._last_t)

    def finish(self) -> None:
        """Publish the state the last bytes led to, then stop (idempotent)."""
        self.publish_state()
        with self._write_lock:
            if self._closed:
                return
            self._closed = True
        self._unsubscribe()
