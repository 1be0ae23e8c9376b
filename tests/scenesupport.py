"""Scene geometry for tests that check reconstructed points against the virtual robot's world."""
import math

import numpy as np


def to_world(points_odom, start):
    """Odometry-frame points (the robot's start pose is the origin) into scene coordinates."""
    x0, y0, h0 = start
    c, s = math.cos(h0), math.sin(h0)
    x, y = points_odom[:, 0], points_odom[:, 1]
    return np.c_[x0 + c * x - s * y, y0 + s * x + c * y, points_odom[:, 2]]


def distance_to_solids(points, scene):
    """Distance of each point to the nearest surface: floor or any box of the scene."""
    best = np.abs(points[:, 2]) if scene.floor else np.full(len(points), np.inf)
    for b in scene.walls + scene.boxes:
        c, s = math.cos(b.yaw), math.sin(b.yaw)
        dx, dy = points[:, 0] - b.center[0], points[:, 1] - b.center[1]
        local = np.c_[c * dx + s * dy, -s * dx + c * dy, points[:, 2] - (b.z[0] + b.z[1]) / 2]
        q = np.abs(local) - np.array([b.size[0] / 2, b.size[1] / 2, (b.z[1] - b.z[0]) / 2])
        signed = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
        best = np.minimum(best, np.abs(signed))
    return best
