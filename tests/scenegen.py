"""Rooms nobody designed: scenes generated from a seed, for the autonomy tests.

Each generator takes a ``random.Random`` and returns ``(scene dict, facts)``: the dict goes
through the same loader as a scene file (backend.sim.scene_from_dict), the facts say what the
scene was made to test (gap width, table height, where the goal is — world frame).
"""
from __future__ import annotations

import math
import random

WALL = 0.1
HEIGHT = 2.0


def _walls(length: float, width: float) -> list[dict]:
    return [
        {
            "name": "wall south",
            "center": [length / 2, -WALL / 2],
            "size": [length + 2 * WALL, WALL],
            "z": [0, HEIGHT],
        },
        {
            "name": "wall north",
            "center": [length / 2, width + WALL / 2],
            "size": [length + 2 * WALL, WALL],
            "z": [0, HEIGHT],
        },
        {
            "name": "wall west",
            "center": [-WALL / 2, width / 2],
            "size": [WALL, width],
            "z": [0, HEIGHT],
        },
        {
            "name": "wall east",
            "center": [length + WALL / 2, width / 2],
            "size": [WALL, width],
            "z": [0, HEIGHT],
        },
    ]


def _robot(rng: random.Random, start, *, width=None, height=None) -> dict:
    length = round(rng.uniform(0.25, 0.45), 3)
    width = round(width if width is not None else rng.uniform(0.25, 0.55), 3)
    height = round(height if height is not None else rng.uniform(0.25, 0.6), 3)
    return {"start": list(start), "footprint": [length, width], "height": height}


def _scene(name, length, width, boxes, robot) -> dict:
    return {
        "name": name,
        "floor": True,
        "walls": _walls(length, width),
        "boxes": boxes,
        "robot": robot,
        "rig": {"height": round(min(0.15, robot["height"] - 0.05), 3)},
    }


def clutter(rng: random.Random) -> tuple[dict, dict]:
    """A room with a few boxes of random size, height and yaw between start and goal."""
    length, width = rng.uniform(4.5, 6.5), rng.uniform(3.0, 4.5)
    start = (0.6, width / 2 + rng.uniform(-0.3, 0.3), 0.0)
    goal = (length - 0.7, width / 2 + rng.uniform(-0.5, 0.5))
    boxes = []
    for i in range(rng.randint(2, 5)):
        for _ in range(50):
            cx, cy = rng.uniform(1.6, length - 1.4), rng.uniform(0.5, width - 0.5)
            if all(math.hypot(cx - b["center"][0], cy - b["center"][1]) > 1.0 for b in boxes):
                break
        boxes.append(
            {
                "name": f"box {i}",
                "center": [round(cx, 3), round(cy, 3)],
                "size": [round(rng.uniform(0.15, 0.6), 3), round(rng.uniform(0.15, 0.6), 3)],
                "z": [0.0, round(rng.uniform(0.2, 1.0), 3)],
                "yaw_deg": round(rng.uniform(0, 90), 1),
            }
        )
    scene = _scene("clutter", length, width, boxes, _robot(rng, start))
    return scene, {"goal": goal}


def gap(rng: random.Random, *, passable: bool) -> tuple[dict, dict]:
    """A wall across the room with one gap: narrower than the robot, or wide enough for it and
    its clearance on both sides."""
    length, width = rng.uniform(4.0, 5.5), rng.uniform(2.5, 3.5)
    robot_width = rng.uniform(0.3, 0.56)
    g = (
        (robot_width + 2 * 0.10 + rng.uniform(0.25, 0.45))
        if passable
        else robot_width * rng.uniform(0.6, 0.95)
    )
    x = rng.uniform(2.0, length - 1.6)
    centre = width / 2 + rng.uniform(-0.3, 0.3)
    lo, hi = centre - g / 2, centre + g / 2
    boxes = [
        {
            "name": "wall left of gap",
            "center": [x, (hi + width) / 2],
            "size": [0.1, width - hi],
            "z": [0, HEIGHT],
        },
        {"name": "wall right of gap", "center": [x, lo / 2], "size": [0.1, lo], "z": [0, HEIGHT]},
    ]
    start = (0.6, centre + rng.uniform(-0.2, 0.2), 0.0)
    scene = _scene("gap", length, width, boxes, _robot(rng, start, width=robot_width))
    return scene, {
        "goal": (length - 0.6, centre),
        "gap_m": g,
        "wall_x": x,
        "robot_width": robot_width,
    }


def table(rng: random.Random, *, fits_under: bool) -> tuple[dict, dict]:
    """A corridor blocked by a table that spans it, legs at the walls: the robot fits under the
    top (with the corridor's 5 cm height margin and 5 cm more) or is taller than its underside.
    A table that blocks the robot has its top no higher than 0.55 m: what the default scan
    window (mirror up to 20°, rays up to 40°) still sees from where the robot stops — a top
    the window cannot see up close is forgotten with the sweeps that saw it
    (docs/perception-control.md, "Limits")."""
    length, width = rng.uniform(4.5, 6.0), rng.uniform(1.3, 1.7)
    underside = rng.uniform(0.35, 0.75) if fits_under else rng.uniform(0.3, 0.55)
    height = (
        (underside - rng.uniform(0.12, 0.2)) if fits_under else underside + rng.uniform(0.05, 0.15)
    )
    height = max(height, 0.2)
    x0, x1 = rng.uniform(1.8, 2.4), None
    x1 = x0 + rng.uniform(0.6, 1.0)
    legs = [(x0, 0.05), (x0, width - 0.05), (x1, 0.05), (x1, width - 0.05)]
    boxes = [{"name": "table top", "center": [(x0 + x1) / 2, width / 2], "size": [x1 - x0, width],
              "z": [round(underside, 3), round(underside + 0.04, 3)]}]
    boxes += [
        {
            "name": f"table leg {i}",
            "center": [round(lx, 3), round(ly, 3)],
            "size": [0.05, 0.05],
            "z": [0.0, round(underside, 3)],
        }
        for i, (lx, ly) in enumerate(legs)
    ]
    start = (0.6, width / 2, 0.0)
    robot = _robot(rng, start, width=rng.uniform(0.25, min(0.4, width - 0.5)), height=height)
    scene = _scene("table", length, width, boxes, robot)
    return scene, {"goal": (length - 0.6, width / 2), "table_x": (x0, x1), "underside": underside}
