"""Measuring an autonomous run: what the headless report and the scenario tests state.

:class:`RunMonitor` watches one :class:`~backend.session.RobotSession` — every perception
update (on the link thread) and the arbiter's transitions — and, when the link is the virtual
robot, the simulator's ground truth: the body's collisions and distance travelled, and the
scene's scripted boxes, so the *detection latency* of a box that appears mid-run is measured:
the time from the box appearing to the first perception update with an occupied voxel
inside its footprint.  That includes waiting for the LIDAR to pass over it — ahead of the
robot only the mirrored fan looks, so until the sweep reaches a mirror angle whose ray meets
the box — and up to one perception period.

The report's fields (docs/perception-control.md):

* ``collisions``: contacts the simulated body recorded ([t, obstacle name]); None off the sim.
* ``min_clearance_m``: the true minimum distance between the robot's footprint and any obstacle
  reaching into its height over the run (the simulator's ground truth; None off the sim).
* ``min_seen_clearance_m``: the same as perception saw it (footprint to the nearest occupied
  column in the height band, any direction) while moving (None: nothing seen).
* ``min_free_travel_m``: the shortest free travel ahead along the corridor while driving
  forward (None: never blocked within the look-ahead).
* ``stuck``: the reason AUTO gave up (mode STUCK), else None; ``blocked``: the notes of the
  times AUTO found no path that keeps the minimum clearance.
* ``distance_m``: travelled (the body's odometer in the sim, else summed odometry poses).
* ``transitions``: the arbiter's mode transitions with their reasons.
* ``obstacles_seen``: distinct obstacle ids reported; ``obstacles_persistent``: those reported
  in at least PERSISTENT_UPDATES updates; ``obstacles_in_corridor``: ever inside the corridor.
* ``detections``: per scripted box: appeared_t, first_report_t, latency_s, and the id of the
  smallest reported obstacle holding the detection (0: occupied voxels, no obstacle yet).
"""
from __future__ import annotations

import collections
import math
import threading
from dataclasses import dataclass

import numpy as np

from backend.geometry import odom_to_robot
from backend.perception import PerceptionResult

PERSISTENT_UPDATES = 10
"""An obstacle id reported in at least this many perception updates (1 s at 10 Hz) counts as
persistent — not a fragment of sparse points that came and went."""


@dataclass
class Watched:
    """A scripted box the monitor waits to see reported (odometry-frame footprint)."""

    name: str
    appeared_t: float
    corners_odom: np.ndarray  # (4, 2)
    z: tuple[float, float]
    first_report_t: float | None = None
    obstacle_id: int | None = None

    def as_dict(self) -> dict:
        latency = (
            None if self.first_report_t is None else round(self.first_report_t - self.appeared_t, 3)
        )
        return {
            "name": self.name,
            "appeared_t": round(self.appeared_t, 3),
            "first_report_t": None
            if self.first_report_t is None
            else round(self.first_report_t, 3),
            "latency_s": latency,
            "obstacle_id": self.obstacle_id,
        }


class RunMonitor:
    """Collects an autonomous run's figures from a session (and its virtual robot, if any).

    Args:
        session: the robot's session; the monitor subscribes to its perception.
        robot: the :class:`~backend.sim.VirtualRobot` behind a sim link (default: the link's
            ``robot`` attribute when it has one), for collisions and scripted boxes.
        margin_m: a reported obstacle matches a scripted box if their footprints overlap
            after growing the box by this much.
    """

    def __init__(self, session, robot=None, margin_m: float = 0.05):
        self.session = session
        self.robot = robot if robot is not None else getattr(session.link, "robot", None)
        self.margin_m = margin_m
        self._lock = threading.Lock()
        self.min_free_travel_m = math.inf
        self.min_seen_clearance_m = math.inf
        self.blocked: list[tuple[float, str]] = []
        self.updates = 0
        self.obstacles_seen: collections.Counter[int] = collections.Counter()  # id → updates
        self.obstacles_in_corridor: set[int] = set()
        self._odometry_distance = 0.0
        self._last_pose: tuple[float, float, float] | None = None
        self.watched = self._scripted_boxes()
        session.perception.subscribe(self._on_perception)

    def _scripted_boxes(self) -> list[Watched]:
        if self.robot is None:
            return []
        scene = self.robot.scene
        x0, y0, h0 = scene.robot.start
        watched = []
        for event in scene.events:
            box = event.add_box
            if box is None:
                continue
            # World → odometry frame (odometry starts at the start pose).
            corners = odom_to_robot(
                np.c_[box.corners(), np.zeros(4)].astype(np.float32), x0, y0, h0
            )[:, :2]
            watched.append(Watched(box.name, float(event.t), corners, tuple(box.z)))
        return watched

    def _on_perception(self, result: PerceptionResult) -> None:
        command = self.session.arbiter.last_command
        with self._lock:
            self.updates += 1
            if command.speed_mm_s > 0 and not result.corridor.in_place:
                self.min_free_travel_m = min(self.min_free_travel_m, result.clearance_m)
            if not command.is_stop:
                self.min_seen_clearance_m = min(self.min_seen_clearance_m, result.nearest_m())
            if command.note.startswith("blocked") and (
                not self.blocked or self.blocked[-1][1] != command.note
            ):
                self.blocked.append((result.t, command.note))
            for o in result.obstacles:
                self.obstacles_seen[o.id] += 1
                if o.in_corridor:
                    self.obstacles_in_corridor.add(o.id)
            if self._last_pose is not None:
                self._odometry_distance += math.hypot(result.pose[0] - self._last_pose[0],
                                                      result.pose[1] - self._last_pose[1])
            self._last_pose = result.pose
            for w in self.watched:
                if w.first_report_t is None and result.t >= w.appeared_t:
                    hit = self._reported(w, result)
                    if hit is not None:
                        w.first_report_t, w.obstacle_id = result.t, hit

    def _reported(self, w: Watched, result: PerceptionResult) -> int | None:
        """If this result has an occupied voxel column inside the box's footprint (grown by
        the margin), the id of the smallest obstacle whose bounds hold one; else None."""
        xy = result.blocking_xy
        if len(xy) == 0:
            return None
        corners = odom_to_robot(
            np.c_[w.corners_odom, np.zeros(4)].astype(np.float32), *result.pose
        )[:, :2]
        inside = _in_convex(xy, corners, self.margin_m)
        if not inside.any():
            return None
        hits = xy[inside]
        best, best_area = 0, math.inf  # 0: occupied, but not part of a reported obstacle
        for o in result.obstacles:
            holds = ((hits[:, 0] >= o.lo[0] - 0.05) & (hits[:, 0] <= o.hi[0] + 0.05)
                     & (hits[:, 1] >= o.lo[1] - 0.05) & (hits[:, 1] <= o.hi[1] + 0.05)).any()
            area = (o.hi[0] - o.lo[0]) * (o.hi[1] - o.lo[1])
            if holds and area < best_area:
                best, best_area = o.id, area
        return best

    # -- results -----------------------------------------------------------------------------
    @property
    def collisions(self) -> list[tuple[float, str]] | None:
        return None if self.robot is None else list(self.robot.body.collisions)

    @property
    def true_min_clearance_m(self) -> float | None:
        return None if self.robot is None else _finite(self.robot.body.min_clearance_m)

    @property
    def distance_m(self) -> float:
        return (
            self.robot.body.distance_travelled
            if self.robot is not None
            else self._odometry_distance
        )

    def report(self) -> dict:
        """The autonomy part of the headless report (JSON-ready)."""
        collisions = self.collisions
        stuck = [d for d in list(self.session.arbiter.transitions) if d["to"] == "STUCK"]
        with self._lock:
            return {
                "collisions": None
                if collisions is None
                else [[round(t, 3), name] for t, name in collisions],
                "collision_count": None if collisions is None else len(collisions),
                "min_clearance_m": self.true_min_clearance_m,
                "min_seen_clearance_m": _finite(self.min_seen_clearance_m),
                "min_free_travel_m": _finite(self.min_free_travel_m),
                "stuck": stuck[-1]["reason"] if stuck else None,
                "blocked": [[round(t, 3), note] for t, note in self.blocked],
                "distance_m": round(self.distance_m, 3),
                "transitions": [
                    {"t": round(d["t"], 3), "from": d["from"], "to": d["to"], "reason": d["reason"]}
                    for d in list(self.session.arbiter.transitions)
                ],
                "obstacles_seen": len(self.obstacles_seen),
                "obstacles_persistent": sum(
                    1 for n in self.obstacles_seen.values() if n >= PERSISTENT_UPDATES
                ),
                "obstacles_in_corridor": len(self.obstacles_in_corridor),
                "perception_updates": self.updates,
                "detections": [w.as_dict() for w in self.watched],
                "final_mode": self.session.arbiter.mode.value,
            }


def engage_autonomy(session, goal: tuple[float, float] | None = None) -> RunMonitor:
    """Put a session's arbiter into AUTO now (toward ``goal``, odometry frame, or along +x)
    and return the monitor that measures the run.  Used by ``mirrorscan --autonomous``."""
    monitor = RunMonitor(session)
    if goal is not None:
        session.arbiter.set_auto(goal_xy=(float(goal[0]), float(goal[1])))
    session.arbiter.engage_auto(session.link.clock(), reason="autonomous run")
    return monitor


def _in_convex(xy: np.ndarray, corners: np.ndarray, margin: float) -> np.ndarray:
    """Mask of the points within ``margin`` of (or inside) the convex polygon ``corners``
    (counter-clockwise or clockwise, (4, 2))."""
    edges = np.roll(corners, -1, axis=0) - corners
    normals = np.stack((edges[:, 1], -edges[:, 0]), axis=1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    centre = corners.mean(axis=0)
    # Point every normal outward, then a point is inside if it is behind all edges (+ margin).
    outward = np.sign(np.einsum("ij,ij->i", corners - centre, normals))[:, None] * normals
    depth = np.einsum("kj,nj->nk", outward, xy) - np.einsum("kj,kj->k", outward, corners)[None, :]
    return np.all(depth <= margin, axis=1)


def _finite(value: float) -> float | None:
    return None if math.isinf(value) else round(value, 3)
