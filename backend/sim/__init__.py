"""mirrorscan: backend/sim — the built-in virtual robot (docs/simulator.md).

`load_scene("demo")` → :class:`Scene`; `VirtualRobot(scene, seed=0)` steps it on a simulated
clock and speaks the wire protocol exactly as the real robot does.
"""
from .robot import VirtualRobot
from .scene import Scene, SceneError, load_scene

__all__ = ["VirtualRobot", "Scene", "SceneError", "load_scene"]
