"""The robot profile: one robot's size, rig, limits and the clearance AUTO keeps.

One :class:`RobotProfile` per robot is the single source of everything that depends on the
robot's body: perception's corridor and height band (:meth:`RobotProfile.perception_params`),
the arbiter's speed / turn / acceleration limits (:meth:`RobotProfile.limits`), the AUTO
policy's minimum clearance (:meth:`RobotProfile.auto_params`) and the rig geometry used for
reconstruction (:attr:`RobotProfile.mount`).

Where it comes from: for ``sim://`` the scene (its robot's footprint and height and its rig);
for a real robot a profile file (``mirrorscan --robot-profile FILE``) or the terminal's
settings.  The file is TOML (docs/perception-control.md, "Robot profile")::

    name = "rover-2"
    length_m = 0.42          # footprint along the heading
    width_m = 0.56           # footprint across
    height_m = 0.30          # top of the robot (rig included) above the floor
    min_clearance_m = 0.10   # AUTO keeps at least this between the footprint and anything seen

    [limits]                 # any of these; the robot itself clamps to 500 mm/s, 2000 mrad/s
    max_speed_mm_s = 300
    max_accel_mm_s2 = 600
    max_decel_mm_s2 = 1200
    max_turn_mrad_s = 1500
    max_turn_accel_mrad_s2 = 6000

    [rig]                    # as in a scene file: mirror_offset, mirror_half_width_deg, height, …
    height = 0.15
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

from backend.avoidance import AutoParams
from backend.board import MAX_SPEED_MM_S, MAX_TURN_MRAD_S
from backend.control import Limits
from backend.geometry import Mount
from backend.perception import PerceptionParams
from backend.sim.scene import SceneError, rig_from_dict

MAX_CLEARANCE_M = 1.0   # a larger margin would leave AUTO nowhere to go indoors
_TOP_KEYS = ("name", "length_m", "width_m", "height_m", "min_clearance_m", "limits", "rig")


class ProfileError(ValueError):
    """A profile that cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class RobotProfile:
    """A robot's body, rig, limits and clearance (defaults: the demo robot)."""

    name: str = "default"
    length_m: float = 0.35
    width_m: float = 0.30
    height_m: float = 0.50
    min_clearance_m: float = 0.10
    limits: Limits = field(default_factory=Limits)
    mount: Mount = field(default_factory=Mount)

    def __post_init__(self):
        for key in ("length_m", "width_m", "height_m"):
            value = getattr(self, key)
            if not (_is_number(value) and 0.05 <= value <= 3.0):
                raise ProfileError(f"{key} must be a number of metres in 0.05 … 3, got {value!r}")
        if not (
            _is_number(self.min_clearance_m) and 0.0 <= self.min_clearance_m <= MAX_CLEARANCE_M
        ):
            raise ProfileError(
                f"min_clearance_m must be in 0 … {MAX_CLEARANCE_M} m, got {self.min_clearance_m!r}"
            )
        if (
            self.limits.max_speed_mm_s > MAX_SPEED_MM_S
            or self.limits.max_turn_mrad_s > MAX_TURN_MRAD_S
        ):
            raise ProfileError(f"limits above what the robot accepts ({MAX_SPEED_MM_S} mm/s, "
                               f"{MAX_TURN_MRAD_S} mrad/s): {self.limits.max_speed_mm_s:g} mm/s, "
                               f"{self.limits.max_turn_mrad_s:g} mrad/s")

    # -- what the rest of the backend takes from it ---------------------------------------------
    def perception_params(self, base: PerceptionParams | None = None) -> PerceptionParams:
        """Perception's parameters for this body: the corridor is the footprint grown by the
        minimum clearance on each side, the height band reaches the robot's top."""
        base = base or PerceptionParams()
        return replace(base, robot_length_m=self.length_m, robot_width_m=self.width_m,
                       robot_height_m=self.height_m, side_margin_m=self.min_clearance_m)

    def auto_params(self, base: AutoParams | None = None) -> AutoParams:
        base = base or AutoParams()
        return replace(base, min_clearance_m=self.min_clearance_m,
                       cruise_speed_mm_s=min(base.cruise_speed_mm_s, self.limits.max_speed_mm_s),
                       min_speed_mm_s=min(base.min_speed_mm_s, self.limits.max_speed_mm_s))

    # -- files ----------------------------------------------------------------------------------
    def as_dict(self) -> dict:
        m = self.mount
        mount = {"mirror_offset": m.mirror_offset, "mirror_half_width_deg": m.mirror_half_width_deg,
                 "height": m.height, "upside_down": m.upside_down, "yaw_deg": math.degrees(m.yaw),
                 "x": m.x, "y": m.y, "servo_scale": m.servo_scale,
                 **{f"{k}_deg": math.degrees(getattr(m, k))
                    for k in ("tilt_bias", "servo_hysteresis", "mirror_yaw", "mirror_roll")}}
        return {"name": self.name, "length_m": self.length_m, "width_m": self.width_m,
                "height_m": self.height_m, "min_clearance_m": self.min_clearance_m,
                "limits": asdict(self.limits), "rig": mount}

    @classmethod
    def from_dict(cls, data, where: str = "profile") -> RobotProfile:
        """Build from a parsed file (or settings); every problem is a :class:`ProfileError`
        naming ``where`` and the field."""
        if not isinstance(data, dict):
            raise ProfileError(f"{where}: expected a table of settings, got {type(data).__name__}")
        _no_unknown(data, _TOP_KEYS, where)
        default = cls()
        try:
            limits = data.get("limits", {})
            if not isinstance(limits, dict):
                raise ProfileError("[limits] must be a table")
            _no_unknown(limits, [f.name for f in fields(Limits)], f"{where} [limits]")
            for key, value in limits.items():
                if not _is_number(value):
                    raise ProfileError(f"{key} must be a finite number, got {value!r}")
            # the rig as a scene file has it, checked by the scene loader's own rules
            mount = rig_from_dict(data.get("rig", {}), where)
            name = data.get("name", default.name)
            if not isinstance(name, str) or not name.strip():
                raise ProfileError(f"name must be a non-empty string, got {name!r}")
            return cls(
                name=name.strip(),
                length_m=_number(data, "length_m", default.length_m),
                width_m=_number(data, "width_m", default.width_m),
                height_m=_number(data, "height_m", default.height_m),
                min_clearance_m=_number(data, "min_clearance_m", default.min_clearance_m),
                limits=Limits(
                    **{**asdict(default.limits), **{k: float(v) for k, v in limits.items()}}
                ),
                mount=mount,
            )
        except ProfileError as e:
            raise ProfileError(f"{where}: {e}") from None
        except SceneError as e:   # already names where and what
            raise ProfileError(str(e)) from None
        except ValueError as e:   # Limits / Mount say what is wrong
            raise ProfileError(f"{where}: {e}") from None

    @classmethod
    def load(cls, path: str | Path) -> RobotProfile:
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as e:
            raise ProfileError(
                f"robot profile {path}: cannot read it ({e.strerror or e})"
            ) from None
        except UnicodeDecodeError:
            raise ProfileError(f"robot profile {path}: not a text file") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ProfileError(f"robot profile {path}: not valid TOML ({e})") from None
        return cls.from_dict(data, f"robot profile {path}")


def profile_from_scene(scene) -> RobotProfile:
    """The profile of a scene's robot (``sim://``): its footprint, height and rig."""
    length, width = scene.robot.footprint
    return RobotProfile(
        name=f"sim: {scene.name}" if getattr(scene, "name", "") else "sim",
        length_m=float(length),
        width_m=float(width),
        height_m=float(scene.robot.height),
        mount=scene.mount,
    )


def _no_unknown(data: dict, allowed, where: str) -> None:
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise ProfileError(f"{where}: unknown setting {unknown[0]!r} (known: {', '.join(allowed)})")


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _number(data: dict, key: str, default: float) -> float:
    value = data.get(key, default)
    if not _is_number(value):
        raise ProfileError(f"{key} must be a finite number, got {value!r}")
    return float(value)
