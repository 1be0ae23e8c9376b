"""The differential-drive robot body: wheels, pose integration, collisions with the scene.

The firmware model drives two motors with PWM −255…255; each wheel's speed follows its PWM (linear,
MAX_SPEED_MM_S at 255, as the firmware maps it) through a first-order lag (`motor_tau_s`).  The pose
integrates the unicycle model exactly over each sub-step.  The footprint is a rectangle (length
along the heading, width across) tested against every box whose z-range overlaps [0, robot height] —
a table top at 0.40–0.45 m blocks a 0.5 m robot, its legs only where the footprint meets them.  A
move that would overlap an obstacle is not made (the robot is blocked, its wheels slip) and the
contact is recorded once, as (t, obstacle name), when it begins.
"""
from __future__ import annotations

import math

import numpy as np

from backend.board import MAX_SPEED_MM_S, MOTOR_PWM_MAX, WHEEL_TRACK_M

from .scene import RobotSpec, Scene

_MAX_SUBSTEP_S = 0.01


class Body:
    """The robot's body in the world: `pose`, `collisions`, `distance_travelled`."""

    def __init__(
        self,
        scene: Scene,
        spec: RobotSpec | None = None,
        *,
        wheel_track_m: float = WHEEL_TRACK_M,
        wheel_max_mm_s: float = MAX_SPEED_MM_S,
        motor_tau_s: float = 0.05,
    ):
        self.scene = scene
        self.spec = spec or scene.robot
        self.wheel_track_m = wheel_track_m
        self.wheel_max_m_s = wheel_max_mm_s / 1000.0
        self.motor_tau_s = motor_tau_s
        self.x, self.y, self.heading = (float(v) for v in self.spec.start)
        self.wheel_speeds = (0.0, 0.0)  # left, right, m/s
        self.collisions: list[tuple[float, str]] = []
        self.distance_travelled = 0.0
        self.blocked = False
        self._contacts: set[str] = set()
        self.min_clearance_m = math.inf   # smallest footprint-to-obstacle distance since the start
        self._moved = True                # since min_clearance_m was last updated

    @property
    def pose(self) -> tuple[float, float, float]:
        """(x, y, heading) in the world frame: metres, metres, radians CCW from +x."""
        return (self.x, self.y, self.heading)

    def step(self, t: float, dt: float, pwm_left: int, pwm_right: int) -> None:
        """Advance from time t by dt with the given motor PWM."""
        n = max(1, math.ceil(dt / _MAX_SUBSTEP_S - 1e-9))
        h = dt / n
        target_l = self.wheel_max_m_s * pwm_left / MOTOR_PWM_MAX
        target_r = self.wheel_max_m_s * pwm_right / MOTOR_PWM_MAX
        gain = 1.0 - math.exp(-h / self.motor_tau_s)
        for i in range(n):
            vl, vr = self.wheel_speeds
            vl += (target_l - vl) * gain
            vr += (target_r - vr) * gain
            self.wheel_speeds = (vl, vr)
            self._move(t + (i + 1) * h, h, (vl + vr) / 2, (vr - vl) / self.wheel_track_m)
        self._track_clearance()

    def _move(self, t: float, h: float, v: float, omega: float) -> None:
        if v == 0.0 and omega == 0.0:
            return
        if abs(omega) < 1e-9:
            nx = self.x + v * h * math.cos(self.heading)
            ny = self.y + v * h * math.sin(self.heading)
        else:  # exact arc
            r = v / omega
            nh = self.heading + omega * h
            nx = self.x + r * (math.sin(nh) - math.sin(self.heading))
            ny = self.y - r * (math.cos(nh) - math.cos(self.heading))
        nheading = math.remainder(self.heading + omega * h, math.tau)
        hits = self.overlapping(nx, ny, nheading)
        new = [name for name in hits if name not in self._contacts]
        for name in new:
            self.collisions.append((t, name))
        self.blocked = bool(hits)
        if hits:
            # Stay in contact (no move); forget obstacles no longer touched so a new bump counts.
            self._contacts = set(hits)
            return
        self._contacts = set()
        self.distance_travelled += abs(v) * h
        self.x, self.y, self.heading = nx, ny, nheading
        self._moved = True

    def _track_clearance(self) -> None:
        """After a step that moved: the ground-truth clearance."""
        if self._moved:
            self._moved = False
            self.min_clearance_m = min(self.min_clearance_m, self.clearance(*self.pose))

    def footprint(self, x: float, y: float, heading: float) -> np.ndarray:
        """The footprint's corners (4, 2) at this pose, world frame."""
        length, width = self.spec.footprint
        c, s = math.cos(heading), math.sin(heading)
        corners = np.array([[length / 2, width / 2], [-length / 2, width / 2],
                            [-length / 2, -width / 2], [length / 2, -width / 2]])
        return corners @ np.array([[c, s], [-s, c]]) + (x, y)

    def clearance(self, x: float, y: float, heading: float) -> float:
        """The true distance (m) from the footprint at this pose to the nearest obstacle that
        reaches into the robot's height (0 when touching; inf when there is none)."""
        boxes = [b for b in self.scene.obstacles if b.z[0] < self.spec.height and b.z[1] > 0.0]
        if not boxes:
            return math.inf
        if self.overlapping(x, y, heading):
            return 0.0
        robot = self.footprint(x, y, heading)
        others = np.stack([b.corners() for b in boxes])  # (M, 4, 2)
        mine = np.broadcast_to(robot, others.shape)
        # Two convex polygons apart: the nearest pair is a corner of one and an edge of the other.
        return float(
            min(
                _corner_edge_distance(mine, others).min(), _corner_edge_distance(others, mine).min()
            )
        )

    def overlapping(self, x: float, y: float, heading: float) -> list[str]:
        """Names of the obstacles the footprint at this pose overlaps (separating-axis test)."""
        boxes = [b for b in self.scene.obstacles if b.z[0] < self.spec.height and b.z[1] > 0.0]
        if not boxes:
            return []
        length, width = self.spec.footprint
        c, s = math.cos(heading), math.sin(heading)
        robot = np.array(
            [
                [length / 2, width / 2],
                [-length / 2, width / 2],
                [-length / 2, -width / 2],
                [length / 2, -width / 2],
            ]
        ) @ np.array([[c, s], [-s, c]])
        robot = robot + (x, y)  # (4, 2)
        others = np.stack([b.corners() for b in boxes])  # (M, 4, 2)
        yaws = np.array([b.yaw for b in boxes])
        # Candidate axes: the robot's two edge normals and each box's two.
        axes = np.concatenate(
            [
                np.broadcast_to(np.array([[c, s], [-s, c]]), (len(boxes), 2, 2)),
                np.stack(
                    [
                        np.stack([np.cos(yaws), np.sin(yaws)], 1),
                        np.stack([-np.sin(yaws), np.cos(yaws)], 1),
                    ],
                    1,
                ),
            ],
            axis=1,
        )  # (M, 4, 2)
        pr = np.einsum("vk,mak->mav", robot, axes)  # (M, axes, 4 corners)
        po = np.einsum("mvk,mak->mav", others, axes)
        separated = (pr.max(-1) <= po.min(-1)) | (po.max(-1) <= pr.min(-1))
        overlap = ~separated.any(axis=1)
        return [b.name for b, hit in zip(boxes, overlap, strict=False) if hit]


def _corner_edge_distance(corners: np.ndarray, polygons: np.ndarray) -> np.ndarray:
    """(M, 4, 4): distance of each corner of ``corners`` (M, 4, 2) to each edge of
    ``polygons`` (M, 4, 2), the edges running from corner k to corner k + 1."""
    a = polygons[:, None, :, :]                          # (M, 1, 4, 2) edge starts
    d = np.roll(polygons, -1, axis=1)[:, None] - a       # edge vectors
    p = corners[:, :, None, :] - a                       # (M, 4, 4, 2)
    u = np.clip((p * d).sum(-1) / np.maximum((d * d).sum(-1), 1e-18), 0.0, 1.0)
    return np.hypot(*np.moveaxis(p - u[..., None] * d, -1, 0))
