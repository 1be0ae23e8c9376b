"""Scenes of the virtual robot: a floor, oriented boxes, the robot and its rig, scripted events.

A scene file is JSON (format in docs/simulator.md).  Everything solid is an *oriented box*: a
rectangle on the floor plan (centre, size, yaw) extruded over a z-range — walls, boxes, a
table's legs and its top alike.  :meth:`Scene.cast` ray-casts against all of them and the floor
plane z = 0 at once (slab method, NumPy over rays × boxes).

Bad files raise :class:`SceneError` with one line that names the file and the field, e.g.
``demo.json: walls[2].size: expected 2 numbers``.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import NoReturn

import numpy as np

from backend.geometry import Mount

from .rig_errors import RigErrors, rig_errors_from_dict

SCENES_DIR = Path(__file__).with_name("scenes")

NO_HIT = -1
"""`hit_id` of a ray that hits nothing."""
FLOOR = -2
"""`hit_id` of a ray that hits the floor plane z = 0."""


class SceneError(ValueError):
    """A scene file cannot be used; the message is one line naming the file and the field."""


@dataclass(frozen=True)
class Box:
    """An oriented box: footprint centre (x, y), size (along its own x, y), z-range, yaw."""

    name: str
    center: tuple[float, float]
    size: tuple[float, float]
    z: tuple[float, float]
    yaw: float = 0.0  # radians, counter-clockwise

    def corners(self) -> np.ndarray:
        """The footprint's four corners (4, 2), world frame."""
        hx, hy = self.size[0] / 2, self.size[1] / 2
        local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return local @ np.array([[c, s], [-s, c]]) + np.asarray(self.center)


@dataclass(frozen=True)
class RobotSpec:
    """The robot's start pose and body."""

    start: tuple[float, float, float] = (0.0, 0.0, 0.0)  # x, y (m), heading (rad, CCW from +x)
    footprint: tuple[float, float] = (0.35, 0.30)  # length (along heading), width, metres
    height: float = 0.5


@dataclass(frozen=True)
class LidarSpec:
    """RPLIDAR A1 model parameters (backend.sim.lidar documents each)."""

    rotation_hz: float = 7.5
    sample_rate_hz: float = 2000.0
    rotation_jitter: float = 0.01  # relative standard deviation of each rotation's period
    angle_jitter_deg: float = 0.05
    dropout_rate: float = 0.015
    azimuth_deg: float = 0.0  # A1 angle of the mirror's β = 0 ray
    range_noise: float = 1.0  # scale of the range noise model (0: exact ranges)


@dataclass(frozen=True)
class Event:
    """A scripted change at simulated time t: add a box or remove one by name."""

    t: float
    add_box: Box | None = None
    remove: str | None = None


@dataclass
class Scene:
    """A loaded scene.  The solid boxes are `walls + boxes` (+ those added by events)."""

    name: str
    walls: list[Box] = field(default_factory=list)
    boxes: list[Box] = field(default_factory=list)
    floor: bool = True
    robot: RobotSpec = field(default_factory=RobotSpec)
    mount: Mount = field(default_factory=Mount)
    lidar: LidarSpec = field(default_factory=LidarSpec)
    events: list[Event] = field(default_factory=list)
    description: str = ""
    rig_errors: RigErrors | None = None  # the real rig's deviations (backend/sim/rig_errors.py)

    def __post_init__(self):
        self._rebuild()

    # -- obstacles -----------------------------------------------------------------------
    @property
    def obstacles(self) -> list[Box]:
        """Every solid box; `hit_id` values index this list."""
        return self._obstacles

    def copy(self) -> Scene:
        """An independent copy (events applied to it leave this scene unchanged)."""
        return replace(
            self, walls=list(self.walls), boxes=list(self.boxes), events=list(self.events)
        )

    def add_box(self, box: Box) -> None:
        if any(b.name == box.name for b in self._obstacles):
            raise SceneError(f"{self.name}: a box named {box.name!r} exists already")
        self.boxes.append(box)
        self._rebuild()

    def remove_box(self, name: str) -> bool:
        """Remove the wall or box called `name`; False if there is none."""
        before = len(self.walls) + len(self.boxes)
        self.walls = [b for b in self.walls if b.name != name]
        self.boxes = [b for b in self.boxes if b.name != name]
        self._rebuild()
        return len(self.walls) + len(self.boxes) != before

    def apply_event(self, event: Event) -> None:
        if event.add_box is not None:
            self.add_box(event.add_box)
        if event.remove is not None:
            self.remove_box(event.remove)

    def _rebuild(self) -> None:
        boxes = self.walls + self.boxes
        self._obstacles = boxes
        self._center = np.array(
            [[b.center[0], b.center[1], (b.z[0] + b.z[1]) / 2] for b in boxes]
        ).reshape(-1, 3)
        self._half = np.array(
            [[b.size[0] / 2, b.size[1] / 2, (b.z[1] - b.z[0]) / 2] for b in boxes]
        ).reshape(-1, 3)
        self._cos = np.cos([b.yaw for b in boxes]).reshape(-1)
        self._sin = np.sin([b.yaw for b in boxes]).reshape(-1)

    # -- ray casting -----------------------------------------------------------------------
    def cast(self, origins, dirs) -> tuple[np.ndarray, np.ndarray]:
        """Nearest hit of each ray: (distance along `dirs` in its units, hit_id).

        `origins`, `dirs`: (N, 3) world frame.  `hit_id` indexes :attr:`obstacles`, or is
        :data:`FLOOR` / :data:`NO_HIT` (distance inf).  A ray starting inside a box hits it at 0.
        """
        distance, hit_id, _ = self.cast_with_normals(origins, dirs)
        return distance, hit_id

    def cast_with_normals(self, origins, dirs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As :meth:`cast`, plus the unit surface normal at each hit (N, 3; zeros for no hit)."""
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(dirs, dtype=np.float64).reshape(-1, 3)
        n = o.shape[0]
        best = np.full(n, np.inf)
        hit_id = np.full(n, NO_HIT, dtype=np.int64)
        normal = np.zeros((n, 3))

        if self.floor:
            with np.errstate(divide="ignore", invalid="ignore"):
                t_floor = np.where(d[:, 2] < 0, -o[:, 2] / d[:, 2], np.inf)
            t_floor = np.where(o[:, 2] < 0, np.inf, t_floor)  # below the floor: nothing to see
            floor_hit = t_floor < best
            best = np.where(floor_hit, t_floor, best)
            hit_id[floor_hit] = FLOOR
            normal[floor_hit] = (0.0, 0.0, 1.0)

        if len(self._obstacles):
            t_box, axis, sign = self._slabs(o, d)  # (N, M) each
            nearest = np.argmin(t_box, axis=1)
            rows = np.arange(n)
            t_near = t_box[rows, nearest]
            box_hit = t_near < best
            best = np.where(box_hit, t_near, best)
            hit_id[box_hit] = nearest[box_hit]
            # Normal of the entered face: local axis, rotated back by the box's yaw.
            ax = axis[rows, nearest][box_hit]
            sg = sign[rows, nearest][box_hit]
            local = np.zeros((ax.size, 3))
            local[np.arange(ax.size), ax] = sg
            c, s = self._cos[nearest[box_hit]], self._sin[nearest[box_hit]]
            normal[box_hit] = np.stack((c * local[:, 0] - s * local[:, 1],
                                        s * local[:, 0] + c * local[:, 1], local[:, 2]), axis=1)
        return best, hit_id, normal

    def _slabs(self, o: np.ndarray, d: np.ndarray):
        """Entry distance of every ray into every box (inf where it misses), the entry axis and
        the sign of the outward normal on it, all (N, M)."""
        c, s = self._cos[None, :], self._sin[None, :]
        rel = o[:, None, :] - self._center[None, :, :]  # (N, M, 3)
        # World → box frame: rotate by −yaw about z.
        lo = np.stack(
            (c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1], rel[..., 2]),
            axis=-1,
        )
        dx, dy = d[:, None, 0], d[:, None, 1]
        dz = np.broadcast_to(d[:, None, 2], rel.shape[:2])
        ld = np.stack((c * dx + s * dy, -s * dx + c * dy, dz), axis=-1)
        h = self._half[None, :, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-h - lo) / ld
            t2 = (h - lo) / ld
        t_lo = np.minimum(t1, t2)
        t_hi = np.maximum(t1, t2)
        # A ray parallel to a slab is inside it for all t, or never.
        parallel = ld == 0
        inside = np.abs(lo) <= h
        t_lo = np.where(parallel, np.where(inside, -np.inf, np.inf), t_lo)
        t_hi = np.where(parallel, np.where(inside, np.inf, -np.inf), t_hi)
        axis = np.argmax(t_lo, axis=2)
        t_enter = np.take_along_axis(t_lo, axis[..., None], axis=2)[..., 0]
        t_exit = np.min(t_hi, axis=2)
        hit = (t_exit >= np.maximum(t_enter, 0.0))
        t = np.where(hit, np.maximum(t_enter, 0.0), np.inf)
        d_axis = np.take_along_axis(ld, axis[..., None], axis=2)[..., 0]
        sign = np.where(d_axis > 0, -1.0, 1.0)
        return t, axis, sign


# ---------------------------------------------------------------------------------------------
# Loading and validation
# ---------------------------------------------------------------------------------------------

def load_scene(name_or_path: str | Path) -> Scene:
    """A built-in scene by name ("demo") or a scene file by path.  Raises SceneError."""
    text = str(name_or_path)
    path = Path(text)
    if (
        not text.endswith(".json")
        and path.parent == Path(".")
        and (SCENES_DIR / f"{text}.json").exists()
    ):
        path = SCENES_DIR / f"{text}.json"
    label = path.name
    try:
        raw = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        builtin = ", ".join(sorted(p.stem for p in SCENES_DIR.glob("*.json")))
        raise SceneError(f"{text}: no such scene file (built-in scenes: {builtin})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(f"{label}: cannot read: {exc}") from None
    try:
        data = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise SceneError(
            f"{label}: not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
        ) from None
    return scene_from_dict(data, label)


def scene_from_dict(data, label: str = "scene") -> Scene:
    """Validate a parsed scene file strictly (unknown keys are errors) and build the Scene."""
    r = _Reader(label)
    top = r.obj(data, "", required=(), optional=("name", "description", "floor", "walls", "boxes",
                                                "robot", "rig", "rig_errors", "lidar", "events"))
    name = r.string(top.get("name", Path(label).stem), "name")
    walls = [r.box(b, f"walls[{i}]") for i, b in enumerate(r.array(top.get("walls", []), "walls"))]
    boxes = [r.box(b, f"boxes[{i}]") for i, b in enumerate(r.array(top.get("boxes", []), "boxes"))]
    seen: set[str] = set()
    for where, box in [(f"walls[{i}]", b) for i, b in enumerate(walls)] + [
        (f"boxes[{i}]", b) for i, b in enumerate(boxes)
    ]:
        if box.name in seen:
            raise SceneError(f"{label}: {where}.name: {box.name!r} is used twice")
        seen.add(box.name)
    scene = Scene(
        name=name,
        description=r.string(top.get("description", ""), "description"),
        floor=r.boolean(top.get("floor", True), "floor"),
        walls=walls,
        boxes=boxes,
        robot=r.robot(top.get("robot", {}), "robot"),
        mount=r.rig(top.get("rig", {}), "rig"),
        lidar=r.lidar(top.get("lidar", {}), "lidar"),
        events=[
            r.event(e, f"events[{i}]")
            for i, e in enumerate(r.array(top.get("events", []), "events"))
        ],
        rig_errors=r.rig_errors(top["rig_errors"], "rig_errors") if "rig_errors" in top else None,
    )
    return scene


def mount_from_fields(data, label: str, where: str = "mount") -> Mount:
    """A Mount from its own field names (`yaw` in radians, as `RobotSession.start_capture`
    writes them into a capture), checked exactly as a scene file's rig is. Raises SceneError,
    one line: "LABEL: mount.mirror_offset: 1e+300 out of range (…)"."""
    return _Reader(label).rig(data, where, yaw_key="yaw")


class _Reader:
    """Typed accessors that raise SceneError("FILE: PATH: what was expected")."""

    def __init__(self, label: str):
        self.label = label

    def fail(self, where: str, what: str) -> NoReturn:
        raise SceneError(f"{self.label}: {where}: {what}" if where else f"{self.label}: {what}")

    def obj(self, v, where, required, optional) -> dict:
        if not isinstance(v, dict):
            self.fail(where, "expected an object")
        for key in required:
            if key not in v:
                self.fail(_join(where, key), "missing")
        for key in v:
            if key not in required and key not in optional:
                allowed = ", ".join(list(required) + list(optional))
                self.fail(_join(where, key), f"unknown field (allowed: {allowed})")
        return v

    def array(self, v, where) -> list:
        if not isinstance(v, list):
            self.fail(where, "expected a list")
        return v

    def string(self, v, where) -> str:
        if not isinstance(v, str):
            self.fail(where, "expected a string")
        return v

    def boolean(self, v, where) -> bool:
        if not isinstance(v, bool):
            self.fail(where, "expected true or false")
        return v

    def number(self, v, where, lo=-math.inf, hi=math.inf, lo_open=False) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            self.fail(where, "expected a number")
        if v < lo or v > hi or (lo_open and v == lo):
            bound = f"> {lo}" if lo_open else f">= {lo}"
            rng = (
                bound
                if hi == math.inf
                else f"{bound} and <= {hi}"
                if lo_open
                else f"within {lo}…{hi}"
            )
            self.fail(where, f"{v} out of range (expected {rng})")
        return float(v)

    def numbers(self, v, where, n: int, lo=-math.inf, lo_open=False) -> tuple[float, ...]:
        if not isinstance(v, list) or len(v) != n:
            self.fail(where, f"expected {n} numbers")
        return tuple(
            self.number(x, f"{where}[{i}]", lo=lo, lo_open=lo_open) for i, x in enumerate(v)
        )

    def pair(self, v, where, lo=-math.inf, lo_open=False) -> tuple[float, float]:
        a, b = self.numbers(v, where, 2, lo=lo, lo_open=lo_open)
        return a, b

    def box(self, v, where) -> Box:
        d = self.obj(v, where, required=("name", "center", "size", "z"), optional=("yaw_deg",))
        name = self.string(d["name"], _join(where, "name"))
        if not name:
            self.fail(_join(where, "name"), "must not be empty")
        z = self.pair(d["z"], _join(where, "z"))
        if z[1] <= z[0]:
            self.fail(_join(where, "z"), f"top {z[1]} must be above bottom {z[0]}")
        return Box(
            name=name,
            center=self.pair(d["center"], _join(where, "center")),
            size=self.pair(d["size"], _join(where, "size"), lo=0.0, lo_open=True),
            z=z,
            yaw=math.radians(self.number(d.get("yaw_deg", 0.0), _join(where, "yaw_deg"))),
        )

    def robot(self, v, where) -> RobotSpec:
        d = self.obj(v, where, required=(), optional=("start", "footprint", "height"))
        default = RobotSpec()
        start = self.numbers(d["start"], _join(where, "start"), 3) if "start" in d else None
        return RobotSpec(
            start=(start[0], start[1], math.radians(start[2])) if start else default.start,
            footprint=self.pair(d["footprint"], _join(where, "footprint"), lo=0.0, lo_open=True)
            if "footprint" in d
            else default.footprint,
            height=self.number(
                d.get("height", default.height), _join(where, "height"), lo=0.0, lo_open=True
            ),
        )

    def rig(self, v, where, yaw_key: str = "yaw_deg") -> Mount:
        """A rig within physical bounds (metres): |OH| ≤ 1, the LIDAR ≤ 5 above the floor and
        ≤ 5 from the robot's origin, a yaw of at most one turn. `yaw_key` "yaw" takes radians
        (a Mount's own field names, as a capture's header has them)."""
        degrees = yaw_key == "yaw_deg"
        # calibrated (docs/geometry.md §7)
        angles = ("tilt_bias", "servo_hysteresis", "mirror_yaw", "mirror_roll")
        angle_keys = [a + "_deg" if degrees else a for a in angles]
        d = self.obj(
            v,
            where,
            required=(),
            optional=(
                "mirror_offset",
                "mirror_half_width_deg",
                "height",
                "upside_down",
                yaw_key,
                "x",
                "y",
                "servo_scale",
                *angle_keys,
            ),
        )
        m = Mount()
        turn = 360.0 if degrees else 2 * math.pi
        yaw = self.number(d.get(yaw_key, 0.0), _join(where, yaw_key), -turn, turn)
        limit = 10.0 if degrees else math.radians(10.0)
        calibrated = {
            a: self.number(d.get(k, 0.0), _join(where, k), -limit, limit)
            for a, k in zip(angles, angle_keys, strict=False)
        }
        if degrees:
            calibrated = {a: math.radians(v) for a, v in calibrated.items()}
        return Mount(
            servo_scale=self.number(
                d.get("servo_scale", 1.0), _join(where, "servo_scale"), 0.5, 1.5
            ),
            **calibrated,
            mirror_offset=self.number(
                d.get("mirror_offset", m.mirror_offset),
                _join(where, "mirror_offset"),
                lo=0.0,
                hi=1.0,
                lo_open=True,
            ),
            mirror_half_width_deg=self.number(
                d.get("mirror_half_width_deg", m.mirror_half_width_deg),
                _join(where, "mirror_half_width_deg"),
                lo=0.0,
                hi=80.0,
            ),
            height=self.number(
                d.get("height", m.height), _join(where, "height"), lo=0.0, hi=5.0, lo_open=True
            ),
            upside_down=self.boolean(
                d.get("upside_down", m.upside_down), _join(where, "upside_down")
            ),
            yaw=math.radians(yaw) if yaw_key == "yaw_deg" else yaw,
            x=self.number(d.get("x", m.x), _join(where, "x"), -5.0, 5.0),
            y=self.number(d.get("y", m.y), _join(where, "y"), -5.0, 5.0),
        )

    def rig_errors(self, v, where) -> RigErrors:
        return rig_errors_from_dict(
            v, lambda key, what: self.fail(_join(where, key) if key else where, what)
        )

    def lidar(self, v, where) -> LidarSpec:
        d = self.obj(
            v,
            where,
            required=(),
            optional=(
                "rotation_hz",
                "sample_rate_hz",
                "rotation_jitter",
                "angle_jitter_deg",
                "dropout_rate",
                "azimuth_deg",
                "range_noise",
            ),
        )
        s = LidarSpec()
        return LidarSpec(
            rotation_hz=self.number(
                d.get("rotation_hz", s.rotation_hz), _join(where, "rotation_hz"), 5.5, 10.0
            ),
            sample_rate_hz=self.number(
                d.get("sample_rate_hz", s.sample_rate_hz),
                _join(where, "sample_rate_hz"),
                500.0,
                8000.0,
            ),
            rotation_jitter=self.number(
                d.get("rotation_jitter", s.rotation_jitter),
                _join(where, "rotation_jitter"),
                0.0,
                0.1,
            ),
            angle_jitter_deg=self.number(
                d.get("angle_jitter_deg", s.angle_jitter_deg),
                _join(where, "angle_jitter_deg"),
                0.0,
                1.0,
            ),
            dropout_rate=self.number(
                d.get("dropout_rate", s.dropout_rate), _join(where, "dropout_rate"), 0.0, 0.5
            ),
            azimuth_deg=self.number(
                d.get("azimuth_deg", s.azimuth_deg), _join(where, "azimuth_deg"), -180.0, 360.0
            ),
            range_noise=self.number(
                d.get("range_noise", s.range_noise), _join(where, "range_noise"), 0.0, 10.0
            ),
        )

    def event(self, v, where) -> Event:
        d = self.obj(v, where, required=("t",), optional=("add_box", "remove"))
        if ("add_box" in d) == ("remove" in d):
            self.fail(where, "expected exactly one of add_box, remove")
        return Event(
            t=self.number(d["t"], _join(where, "t"), lo=0.0),
            add_box=self.box(d["add_box"], _join(where, "add_box")) if "add_box" in d else None,
            remove=self.string(d["remove"], _join(where, "remove")) if "remove" in d else None,
        )


def rig_from_dict(data, label: str) -> Mount:
    """A rig (``"rig"`` of a scene file, ``[rig]`` of a robot profile), checked by the scene
    file's rules; SceneError names ``label`` and the field."""
    return _Reader(label).rig(data, "rig")


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key
