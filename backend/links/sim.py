"""`sim://` — the built-in virtual robot as a link.

    sim://demo                      the demo room (default)
    sim:///path/to/scene.json       any scene file (sim://relative/scene.json works too)
    options: key=<64 hex digits> (and epoch=N): the robot is paired with that link key
             (docs/security.md); seed=N (default 0), speed=X (1 = real time, 20 = 20x,
             "max" or 0 = as fast as the machine goes), autostart=0|1 (0: the simulated clock
             waits for `resume()`),
             rig_errors=typical|none (the rig's error preset, backend/sim/rig_errors.py)

The robot runs on the link thread in fixed 10 ms simulated steps. Each step: bytes written by
the session since the last step are handed to `robot.receive`, the robot advances 10 ms, its
uplink bytes go to the sink stamped with the simulated time, then the sink is ticked. Steps are
paced so that simulated time runs at `speed` x wall time; pacing only decides *when* a step
runs, never what it computes, so a run is byte-for-byte the same at any speed for one seed
(as long as commands come from the session's own tick, as they do headless).
"""
from __future__ import annotations

import math
from pathlib import Path

from backend.profile import profile_from_scene

from .base import Link, LinkError, LinkState, Pacer, WriteQueue

STEP_S = 0.010


def parse_speed(value) -> float:
    """'max' or 0 → 0.0 (unpaced); a positive number → that factor. LinkError otherwise."""
    if value is None:
        return 1.0
    if isinstance(value, str) and value.strip().lower() in ("max", "inf", "fast"):
        return 0.0
    try:
        speed = float(value)
    except (TypeError, ValueError):
        raise LinkError(f"bad speed {value!r}: expected a number > 0 or 'max'") from None
    if not math.isfinite(speed) or speed < 0:
        raise LinkError(f"bad speed {value!r}: expected a number > 0 or 'max'")
    return speed


def parse_bool(name: str, value) -> bool:
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ("1", "true", "yes", "on"):
        return True
    if text in ("0", "false", "no", "off"):
        return False
    raise LinkError(f"bad {name} {value!r}: expected 0 or 1")


def load_scene_option(scene_ref: str):
    """The scene a simulated link runs (a name like "demo" or a path), or a one-line LinkError."""
    try:
        from backend.sim import SceneError, load_scene
    except ImportError as exc:
        raise LinkError(f"the simulator is not available: {exc}") from None
    try:
        return load_scene(scene_ref)
    except SceneError as exc:
        raise LinkError(f"bad scene {scene_ref!r}: {exc}") from None
    except OSError as exc:
        raise LinkError(f"cannot read scene {scene_ref!r}: {exc.strerror or exc}") from None


def with_rig_errors(scene, preset: str):
    """The scene with a named rig-error preset turned on, or a one-line LinkError."""
    from dataclasses import replace

    from backend.sim.rig_errors import PRESETS
    if preset not in PRESETS:
        raise LinkError(f"bad rig_errors {preset!r}: expected one of {', '.join(PRESETS)}")
    return replace(scene, rig_errors=None if preset == "none" else PRESETS[preset])


def parse_int(name: str, value) -> int:
    try:
        return int(value)
    except (TypeError, ValueError):
        raise LinkError(f"bad {name} {value!r}: expected an integer") from None


class SimLink(Link):
    scheme = "sim"

    def __init__(
        self, uri: str, robot, scene_name: str, speed: float = 1.0, autostart: bool = True
    ):
        super().__init__(uri)
        self.robot = robot
        self.mount = robot.mount
        scene = getattr(robot, "scene", None)   # a stand-in robot (tests) may have none
        self.profile = profile_from_scene(scene) if scene is not None else None
        self.scene_name = scene_name
        self._pacer = Pacer(speed)
        self._paused = not autostart
        self._downlink = WriteQueue()
        self._t = float(robot.time)

    @classmethod
    def from_uri(cls, uri, parts, options) -> SimLink:
        scene_ref = options.get("scene") or (parts.netloc + parts.path) or "demo"
        seed = parse_int("seed", options.get("seed", 0))
        speed = parse_speed(options.get("speed", 1))
        autostart = parse_bool("autostart", options.get("autostart", 1))
        scene = load_scene_option(scene_ref)
        # a real rig's errors on the virtual one (backend/sim/rig_errors.py)
        if "rig_errors" in options:
            scene = with_rig_errors(scene, options["rig_errors"])
        from backend.security import parse_key_options
        from backend.sim import VirtualRobot
        key, epoch = parse_key_options(options)  # key=<64 hex>: the robot's EEPROM holds it
        robot = VirtualRobot(scene, seed=seed, key=key, epoch=epoch)
        name = Path(scene_ref).stem if scene_ref != "demo" else "demo"
        return cls(uri, robot, name, speed=speed, autostart=autostart)

    # -- control ----------------------------------------------------------------------
    @property
    def speed(self) -> float:
        return self._pacer.speed

    def set_speed(self, speed) -> None:
        """Change the pacing while running (takes effect at the next step)."""
        self._pacer.speed = parse_speed(speed)

    def pause(self) -> None:
        self._paused = True

    def resume(self) -> None:
        self._paused = False

    @property
    def paused(self) -> bool:
        return self._paused

    # -- Link -------------------------------------------------------------------------
    def clock(self) -> float:
        return self._t

    def write(self, data: bytes) -> None:
        self._downlink.put(data)

    def _run(self) -> None:
        self._set_state(LinkState.CONNECTED, f"virtual robot in scene {self.scene_name}")
        while not self._should_stop():
            if self._paused:
                self._stop.wait(STEP_S)
                self._pacer.reanchor()
                continue
            wait = self._pacer.delay(self._t)
            if wait:
                self._stop.wait(wait)
                continue
            self._step()

    def _step(self) -> None:
        downlink = self._downlink.take()
        if downlink:
            self.robot.receive(downlink)
        uplink = self.robot.step(STEP_S)
        self._t = float(self.robot.time)
        self._emit_bytes(uplink, self._t)
        self._tick(self._t)
