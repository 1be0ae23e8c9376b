"""AUTO's avoidance policy: a reactive, arc-based cousin of the vector field histogram.

It scores a fan of constant-curvature arcs by free travel (from the perception's occupied
columns), agreement with the goal direction and smoothness, slows down as the free travel
shrinks, stops at a safety distance and then turns on the spot toward the freer side.  The
robot's minimum clearance (its profile's ``min_clearance_m``) is kept by the corridor itself:
perception grows the body by it on every side (``PerceptionParams.side_margin_m``), so an arc
is free only while the grown body meets nothing, and the stop distance is never below it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from backend.perception import PerceptionResult


@dataclass(frozen=True)
class AutoParams:
    """The AUTO policy's parameters (defaults fit the demo robot and room).

    Goal: follow ``goal_heading_rad`` (odometry frame; 0 = cross the room along +x), or reach
    ``goal_xy`` (odometry frame) within ``goal_tolerance_m`` and then stop (→ IDLE).
    Speed: ``cruise_speed_mm_s`` while the chosen arc is free for ``slow_distance_m``, scaled
    down linearly to ``min_speed_mm_s`` at ``stop_distance_m``; below the stop distance the
    robot stops and turns on the spot (``spin_turn_mrad_s``) toward the freer side — the side
    with less obstacle density within ``side_density_radius_m``, each occupied column weighted
    by (radius − its distance) — until an arc is free for ``stop_distance_m + resume_margin_m``.
    Too close to turn on the spot, it backs out straight at ``reverse_speed_mm_s`` while the way
    behind is free for ``reverse_free_m``; otherwise it holds still.
    Arcs: ``n_arcs`` curvatures in ±``max_curvature`` (rad/m; 2.5 = 0.4 m radius), each as
    free as the least free of it and its two neighbours in the fan, scored by
    ``w_free``·free/lookahead − ``w_goal``·|heading error after probe_m|/π −
    ``w_smooth``·|change of curvature|/(2·max).  A goal more than ``spin_to_goal_rad`` off
    the nose is turned toward on the spot.
    Safety: a perception update, or sensor data behind it, older than ``perception_timeout_s``
    stops the robot (AUTO never drives blind on a store that stopped filling).
    Margins: ``min_clearance_m`` is the distance AUTO keeps between the footprint and anything
    seen; the stop distance is at least that plus the braking distance (:attr:`stop_m`).
    Progress: ``stuck_after_s`` without progress (the goal no nearer by 0.1 m, nor the robot
    0.5 m from where it last made progress), or ``stall_window_s`` of commanded motion the
    odometry does not show, is "stuck" (:class:`backend.progress.ProgressWatch`).
    """

    goal_heading_rad: float = 0.0
    goal_xy: tuple[float, float] | None = None
    goal_tolerance_m: float = 0.25
    cruise_speed_mm_s: float = 250.0
    min_speed_mm_s: float = 60.0
    stop_distance_m: float = 0.20
    slow_distance_m: float = 0.90
    resume_margin_m: float = 0.15
    spin_turn_mrad_s: float = 900.0
    max_curvature: float = 2.5
    n_arcs: int = 21
    probe_m: float = 0.8
    w_free: float = 1.0
    w_goal: float = 0.8
    w_smooth: float = 0.15
    spin_to_goal_rad: float = 1.75
    side_density_radius_m: float = 1.5
    reverse_speed_mm_s: float = 80.0
    reverse_free_m: float = 0.25
    perception_timeout_s: float = 0.6
    min_clearance_m: float = 0.10
    stuck_after_s: float = 10.0
    stall_window_s: float = 1.5

    def __post_init__(self):
        if not self.min_clearance_m >= 0:
            raise ValueError(f"AutoParams.min_clearance_m must be >= 0, got {self.min_clearance_m}")
        if not (self.stuck_after_s > 0 and self.stall_window_s > 0):
            raise ValueError("AutoParams.stuck_after_s and stall_window_s must be > 0")

    @property
    def stop_m(self) -> float:
        """Free travel below which the robot stops: never less than the minimum clearance plus
        what it travels while braking from cruise speed (a command period's lag included)."""
        v = self.cruise_speed_mm_s / 1000.0
        return max(self.stop_distance_m, self.min_clearance_m + v * 0.1 + v * v / 2.4)


def _wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


class AvoidancePolicy:
    """Reactive avoidance (AUTO): one decision per command period from the latest perception.

    Stateful only for smoothness and hysteresis: the previous curvature, and while blocked the
    direction of the spin.
    """

    def __init__(self, params: AutoParams | None = None):
        self.params = params or AutoParams()
        self._curvature = 0.0
        self._spin_dir = 0  # 0: not blocked; ±1: turning on the spot that way
        self._backed_out = False  # backed out of a tight spot since the last free arc

    def reset(self) -> None:
        self._curvature = 0.0
        self._spin_dir = 0
        self._backed_out = False

    def goal_reached(self, pose) -> bool:
        goal = self.params.goal_xy
        return (
            goal is not None
            and math.hypot(goal[0] - pose[0], goal[1] - pose[1]) <= self.params.goal_tolerance_m
        )

    def goal_distance(self, pose) -> float:
        """How far the goal still is (m): to ``goal_xy``, or for a heading goal minus the
        distance made good along it (odometry frame) — smaller is progress either way."""
        x, y, _ = pose
        goal = self.params.goal_xy
        if goal is None:
            h = self.params.goal_heading_rad
            return -(x * math.cos(h) + y * math.sin(h))
        return math.hypot(goal[0] - x, goal[1] - y)

    def goal_bearing(self, pose) -> float:
        """Direction of the goal in the robot frame (rad, + left)."""
        x, y, heading = pose
        goal = self.params.goal_xy
        absolute = (
            self.params.goal_heading_rad if goal is None else math.atan2(goal[1] - y, goal[0] - x)
        )
        return float(_wrap(absolute - heading))

    def decide(self, perception: PerceptionResult) -> tuple[float, float, str]:
        """(speed mm/s, turn mrad/s, note) for the next period."""
        a = self.params
        bearing = self.goal_bearing(perception.pose)
        curvatures = np.linspace(-a.max_curvature, a.max_curvature, a.n_arcs)
        look = perception.params.lookahead_m
        free = np.minimum(perception.path_clearance(curvatures), look)
        # An arc is only as free as its neighbours in the fan (the VFH's valley smoothing):
        # the motion lags the choice by the turn-rate slew, and obstacles fall between arcs.
        free = np.minimum(free, np.minimum(np.r_[free[0], free[:-1]], np.r_[free[1:], free[-1]]))

        # Hysteresis: once blocked, go on only along a clearly free arc; after backing out of a
        # tight spot, only along an arc free for the whole slow-down zone (no shuttling).
        threshold = (a.slow_distance_m if self._backed_out else
                     a.stop_m + (a.resume_margin_m if self._spin_dir else 0.0))
        usable = free > threshold
        if abs(bearing) > a.spin_to_goal_rad and perception.spin_clear():
            self._spin_dir = 0
            return 0.0, math.copysign(a.spin_turn_mrad_s, bearing), "turning toward the goal"
        if not usable.any():
            return self._blocked(perception, bearing)
        self._spin_dir = 0
        self._backed_out = False

        heading_error = np.abs(_wrap(curvatures * a.probe_m - bearing))
        score = (a.w_free * free / look - a.w_goal * heading_error / np.pi
                 - a.w_smooth * np.abs(curvatures - self._curvature) / (2 * a.max_curvature))
        score = np.where(usable, score, -np.inf)
        best = int(np.argmax(score))
        k, room = float(curvatures[best]), float(free[best])
        self._curvature = k

        ramp = (room - a.stop_m) / max(a.slow_distance_m - a.stop_m, 1e-6)
        speed = a.min_speed_mm_s + (a.cruise_speed_mm_s - a.min_speed_mm_s) * min(
            max(ramp, 0.0), 1.0
        )
        speed *= 1.0 - 0.4 * abs(k) / a.max_curvature  # slower in tight turns
        note = "cruising" if ramp >= 1.0 else f"slowing: {room:.2f} m free"
        return speed, speed * k, note  # mm/s × rad/m = mrad/s

    def _blocked(self, perception, bearing) -> tuple[float, float, str]:
        a = self.params
        if not self._spin_dir:
            # Vector-field-histogram style: obstacle density on each side, nearer counts more.
            xy = perception.blocking_xy
            reach = a.side_density_radius_m
            weight = np.maximum(reach - np.hypot(xy[:, 0], xy[:, 1]), 0.0)
            left, right = weight[xy[:, 1] > 0].sum(), weight[xy[:, 1] < 0].sum()
            if math.isclose(left, right, rel_tol=0.05, abs_tol=1e-3):
                self._spin_dir = 1 if bearing >= 0 else -1
            else:
                self._spin_dir = 1 if left < right else -1
        if not perception.spin_clear():
            # Too close to turn: back out straight if the way behind is free, else hold.
            if perception.reverse_clearance() > a.reverse_free_m:
                self._backed_out = True
                return -a.reverse_speed_mm_s, 0.0, "blocked: backing out"
            return 0.0, 0.0, f"blocked: no path keeps {a.min_clearance_m:.2f} m clearance"
        side = "left" if self._spin_dir > 0 else "right"
        return 0.0, self._spin_dir * a.spin_turn_mrad_s, f"blocked: turning {side}"
