"""The differential-drive body: motion, and collisions with the table top but not its legs."""
import math

import pytest
from simsupport import RobotProbe

from backend import protocol as wire
from backend.sim import VirtualRobot, load_scene
from backend.sim.body import Body
from backend.sim.scene import Box, RobotSpec, Scene, scene_from_dict


def drive_for(gw, seconds, speed=300, turn=0):
    def every_100ms(t):
        if round(t * 100) % 10 == 0:
            gw.send(wire.Drive(speed, turn, wire.DriveMode.MANUAL))
    gw.run(seconds, each_step=every_100ms)


def test_drives_between_the_legs_into_the_table_top():
    gw = RobotProbe(VirtualRobot(load_scene("demo"), seed=0))
    drive_for(gw, 8.0)
    body = gw.robot.body
    names = [name for _, name in body.collisions]
    assert names == ["table top"]  # once, and never a leg
    t, _ = body.collisions[0]
    x, y, heading = body.pose
    top = next(b for b in gw.robot.scene.obstacles if b.name == "table top")
    front = x + body.spec.footprint[0] / 2
    near_edge = top.center[0] - top.size[0] / 2
    assert front == pytest.approx(near_edge, abs=0.01)  # stopped at the top's edge
    assert y == pytest.approx(2.0, abs=1e-6) and heading == pytest.approx(0.0, abs=1e-9)
    assert body.blocked
    # 0.6 → 2.025 m at 0.3 m/s (after the motors' 50 ms lag): ≈ 4.8 s.
    assert 4.5 < t < 5.2
    assert body.distance_travelled == pytest.approx(front - (0.6 + 0.175), abs=0.01)


def test_a_higher_table_lets_the_robot_pass_between_its_legs():
    data = {
        "boxes": [
            {"name": "top", "center": [2.0, 0.0], "size": [0.8, 1.0], "z": [0.6, 0.65]},
            {"name": "leg a", "center": [2.0, 0.475], "size": [0.05, 0.05], "z": [0.0, 0.6]},
            {"name": "leg b", "center": [2.0, -0.475], "size": [0.05, 0.05], "z": [0.0, 0.6]},
        ],
        "robot": {"start": [0.5, 0.0, 0.0]},
    }
    gw = RobotProbe(VirtualRobot(scene_from_dict(data), seed=0))
    drive_for(gw, 10.0)
    assert gw.robot.body.collisions == []
    assert gw.robot.body.pose[0] > 3.0


def test_legs_collide_when_the_robot_drives_into_one():
    scene = Scene(name="t", boxes=[Box("leg", (1.0, 0.1), (0.05, 0.05), (0.0, 0.4))])
    body = Body(scene, RobotSpec(start=(0.0, 0.0, 0.0)))
    for i in range(600):  # PWM 100 ≈ 0.2 m/s for 6 s
        body.step(i * 0.01, 0.01, 100, 100)
    assert [n for _, n in body.collisions] == ["leg"]
    assert body.pose[0] + 0.175 == pytest.approx(0.975, abs=0.01)


def test_yawed_obstacle_and_turning_in_place():
    scene = Scene(
        name="t", boxes=[Box("slab", (0.0, 0.6), (1.0, 0.2), (0.0, 1.0), math.radians(30))]
    )
    body = Body(scene, RobotSpec(start=(0.0, 0.0, 0.0)))
    # Turn in place: a 0.35 × 0.3 footprint sweeps a circle of radius 0.23 — clear of the slab.
    for i in range(100):
        body.step(i * 0.01, 0.01, -128, 128)
    assert body.collisions == [] and body.pose[0] == pytest.approx(0.0, abs=1e-9)
    assert abs(body.pose[2]) > 0.5
    assert body.overlapping(0.0, 0.35, 0.0) == ["slab"]
    assert body.overlapping(0.6, -0.3, 0.0) == []


def test_obstacle_above_the_robot_is_not_a_collision():
    scene = Scene(name="t", boxes=[Box("shelf", (1.0, 0.0), (0.5, 2.0), (0.55, 0.6))])
    body = Body(scene, RobotSpec(start=(0.0, 0.0, 0.0), height=0.5))
    assert body.overlapping(1.0, 0.0, 0.0) == []
    assert Body(scene, RobotSpec(height=0.56)).overlapping(1.0, 0.0, 0.0) == ["shelf"]
