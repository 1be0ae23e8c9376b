"""Corridor geometry: free travel along arcs, the spin disc, the footprint distance and the
corridor's outline — pure functions of the occupied columns, shared with the avoidance policy
(through :class:`~backend.perception.results.PerceptionResult`)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from backend.perception._arrays import _ANY
from backend.perception.params import PerceptionParams

if TYPE_CHECKING:
    from backend.perception.results import Corridor


def path_travel(xy: np.ndarray, curvature, params: PerceptionParams) -> np.ndarray:
    """(K, M) free travel (m) along forward arcs before the body meets each point.

    ``xy`` (M, 2): occupied columns in the robot frame.  ``curvature`` (K,) rad/m, + to the
    left (0 = straight).  Entry [k, m] is how far the robot's centre can move along arc k
    before point m reaches the body's front edge, or ``inf`` where the point is not in the
    swept band within ``lookahead_m``.  The front edge is taken ``front_m`` ahead of the centre
    along the arc: exact for straight paths, close for arcs no tighter than the body.
    Points beside or behind the front edge are not on the forward path; points inside the
    body are its own rig unless ``ignore_own_footprint`` is off (then they give 0).
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    k = np.atleast_1d(np.asarray(curvature, dtype=np.float64))[:, None]
    hw, front, look = params.half_width_m, params.front_m, params.lookahead_m
    x, y = xy[None, :, 0], xy[None, :, 1]
    straight = np.abs(k) < 1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        radius = np.where(straight, np.inf, 1.0 / np.where(straight, 1.0, k))  # centre at (0, R)
        # On an arc: the point's distance from the turn centre decides whether it is in the
        # band; the angle the robot turns until the point is straight ahead decides when.
        dist = np.hypot(x, y - radius)
        phi = np.mod(np.arctan2(x, np.where(radius > 0, radius - y, y - radius)), 2 * np.pi)
        arc_s = np.abs(radius) * phi - front
        arc_band = np.abs(dist - np.abs(radius)) <= hw
    s = np.where(straight, x - front, arc_s)
    band = np.where(straight, np.abs(y) <= hw, arc_band)
    hits = band & (s >= 0) & (s <= look)
    travel = np.where(hits, s, np.inf)
    if not params.ignore_own_footprint:
        travel = np.where(_inside_body(x, y, params), 0.0, travel)
    return travel


def path_clearance(xy: np.ndarray, curvature, params: PerceptionParams) -> np.ndarray:
    """(K,) free travel along each arc of ``curvature`` (inf if nothing is in the way)."""
    k = np.atleast_1d(np.asarray(curvature, dtype=np.float64))
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(xy) == 0:
        return np.full(k.shape, np.inf)
    return path_travel(xy, k, params).min(axis=1)


def footprint_distance(xy: np.ndarray, params: PerceptionParams) -> float:
    """Smallest distance (m) from the footprint to the columns ``xy`` (M, 2), robot frame.
    ``params`` are planning parameters (Perception.planning_params: the length already grown
    by half a voxel), so the distance is to the voxels' near faces; columns inside the body
    are its own rig where ``ignore_own_footprint`` says so."""
    if len(xy) == 0:
        return math.inf
    half_length = params.robot_length_m / 2
    half_width = params.robot_width_m / 2 + params.voxel_m / 2
    dx = np.maximum(np.abs(xy[:, 0]) - half_length, 0.0)
    dy = np.maximum(np.abs(xy[:, 1]) - half_width, 0.0)
    d = np.hypot(dx, dy)
    if params.ignore_own_footprint:
        d = d[(dx > 0) | (dy > 0)]
    return float(d.min()) if len(d) else math.inf


def _inside_body(x, y, params: PerceptionParams) -> np.ndarray:
    return (np.abs(x) <= params.robot_length_m / 2) & (np.abs(y) <= params.robot_width_m / 2)


def spin_clear(xy: np.ndarray, params: PerceptionParams) -> bool:
    """True if the body can turn on the spot: no occupied column in its swept disc."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(xy) == 0:
        return True
    r2 = np.einsum("ij,ij->i", xy, xy)
    inside = r2 <= params.turn_radius_m**2
    if params.ignore_own_footprint:
        inside &= ~_inside_body(xy[:, 0], xy[:, 1], params)
    return not _ANY(inside)


def corridor_polygon(
    curvature: float,
    params: PerceptionParams,
    in_place: bool = False,
    reverse: bool = False,
    n: int = 16,
) -> np.ndarray:
    """Outline (K, 2) float32 of the corridor: the band from the body's rear to the look-ahead.

    Straight or along an arc of ``curvature``; a disc of :attr:`~PerceptionParams.turn_radius_m`
    when turning on the spot; mirrored in x for reverse motion.
    """
    if in_place:
        a = np.linspace(0.0, 2 * np.pi, 4 * n, endpoint=False)
        r = params.turn_radius_m
        return np.stack((r * np.cos(a), r * np.sin(a)), axis=1).astype(np.float32)
    hw = params.half_width_m
    s = np.linspace(-params.front_m, params.front_m + params.lookahead_m, n)
    if abs(curvature) < 1e-6:
        cx, cy, hx, hy = s, np.zeros_like(s), np.zeros_like(s), np.ones_like(s)
    else:
        theta = curvature * s
        cx, cy = np.sin(theta) / curvature, (1 - np.cos(theta)) / curvature
        hx, hy = -np.sin(theta), np.cos(theta)  # unit normal to the left of the path
    left = np.stack((cx + hw * hx, cy + hw * hy), axis=1)
    right = np.stack((cx - hw * hx, cy - hw * hy), axis=1)
    poly = np.concatenate((left, right[::-1]))
    if reverse:
        poly[:, 0] *= -1
    return poly.astype(np.float32)


def _travel(xy: np.ndarray, curvature: float, params: PerceptionParams) -> np.ndarray:
    """:func:`path_travel` for one arc, (M,): the same arithmetic on scalars instead of
    (1, M) broadcasts."""
    hw, front, look = params.half_width_m, params.front_m, params.lookahead_m
    x, y = xy[:, 0], xy[:, 1]
    if abs(curvature) < 1e-6:
        s = x - front
        band = np.abs(y) <= hw
    else:
        radius = 1.0 / curvature  # centre at (0, R)
        dist = np.hypot(x, y - radius)
        phi = np.mod(np.arctan2(x, radius - y if radius > 0 else y - radius), 2 * np.pi)
        s = abs(radius) * phi - front
        band = np.abs(dist - abs(radius)) <= hw
    band &= s >= 0
    band &= s <= look
    travel = np.where(band, s, np.inf)
    if not params.ignore_own_footprint:
        travel[_inside_body(x, y, params)] = 0.0
    return travel


def _corridor_hits(
    blocking_xy: np.ndarray, corridor: Corridor, planning: PerceptionParams
) -> tuple[float, np.ndarray]:
    """(clearance along the corridor's path — 0 when turning on the spot is blocked —, mask
    of the columns inside the corridor)."""
    if len(blocking_xy) == 0:
        return math.inf, np.empty(0, bool)
    xy = blocking_xy.astype(np.float64)
    if corridor.in_place:
        hit = np.einsum("ij,ij->i", xy, xy) <= planning.turn_radius_m**2
        if planning.ignore_own_footprint:
            hit &= ~_inside_body(xy[:, 0], xy[:, 1], planning)
        return (0.0 if _ANY(hit) else math.inf), hit
    if corridor.reverse:
        xy[:, 0] *= -1
    travel = _travel(xy, corridor.turn_rad_per_m, planning)
    return float(travel.min()), np.isfinite(travel)
