"""The virtual robot as a whole: determinism, scripted events, and geometry that reconstructs."""
import math

import numpy as np
import pytest
from simsupport import RobotProbe

from backend import protocol as wire
from backend.sim import VirtualRobot, load_scene
from backend.sim.scene import scene_from_dict


def scripted_run(seed: int, seconds: float = 3.0) -> bytes:
    robot = VirtualRobot(load_scene("demo"), seed=seed)
    enc = wire.Encoder()
    out = bytearray()
    for k in range(int(seconds / 0.01)):
        if k % 10 == 0 and k < 150:
            robot.receive(enc.encode(wire.Drive(250, 300, wire.DriveMode.AUTO)))
        if k == 120:
            robot.receive(
                enc.encode(
                    wire.ConfigSet(5, wire.ScanConfig(-1500, 1500, 200, 1200, 200, 30, 1, 2))
                )
            )
        out += robot.step(0.01)
    return bytes(out)


def test_same_seed_identical_bytes_other_seed_differs():
    a, b, c = scripted_run(3), scripted_run(3), scripted_run(4)
    assert len(a) > 15000
    assert a == b
    assert a != c


def test_step_size_does_not_change_the_measurements():
    """Samples depend on simulated time, not on how it is cut into steps."""
    def slices(dt):
        gw = RobotProbe(VirtualRobot(load_scene("demo"), seed=9))
        gw.run(2.0, dt=dt)
        return [(s.rotation, s.step, s.samples) for s in gw.of(wire.ScanSlice)]
    assert slices(0.01) == slices(0.05)


def test_bad_step_is_rejected():
    robot = VirtualRobot(load_scene("demo"))
    with pytest.raises(ValueError):
        robot.step(0.2)
    with pytest.raises(ValueError):
        robot.step(0.0)


def world_points(gw):
    """Reconstruct every slice with the robot's own Mount, at its (static) start pose."""
    x0, y0, h0 = gw.robot.scene.robot.start
    pts = []
    for s in gw.of(wire.ScanSlice):
        d = s.distance_mm() / 1000.0
        ok = d > 0
        beta = np.radians(s.beta_q6()[ok] / 64.0)
        p = gw.robot.mount.points_from_samples(math.radians(s.alpha_meas_cdeg / 100), beta, d[ok])
        pts.append(p)
    p = np.concatenate(pts).astype(float)
    c, s = math.cos(h0), math.sin(h0)
    return np.stack(
        (x0 + c * p[:, 0] - s * p[:, 1], y0 + s * p[:, 0] + c * p[:, 1], p[:, 2]), axis=1
    )


def test_slices_reconstruct_the_demo_room():
    gw = RobotProbe(VirtualRobot(load_scene("demo"), seed=0))
    gw.run(12.0)
    p = world_points(gw)
    assert len(p) > 1000
    # The east wall behind the window, at x = 6.0, seen above the crate.
    wall = p[(p[:, 0] > 5.7) & (np.abs(p[:, 1] - 2.0) < 0.3) & (p[:, 2] > 0.3)]
    assert len(wall) > 100 and np.median(wall[:, 0]) == pytest.approx(6.0, abs=0.02)
    # The table top's underside: the paper's case, invisible to the planar scan.
    top = p[
        (p[:, 0] > 2.2)
        & (p[:, 0] < 3.0)
        & (np.abs(p[:, 1] - 2.0) < 0.5)
        & (p[:, 2] > 0.3)
        & (p[:, 2] < 0.5)
    ]
    assert len(top) > 50 and np.median(top[:, 2]) == pytest.approx(0.40, abs=0.01)
    # The crate's front face at x = 5.15, z < 0.25.
    crate = p[(p[:, 0] > 4.9) & (p[:, 0] < 5.3) & (np.abs(p[:, 1] - 2.0) < 0.25) & (p[:, 2] < 0.25)]
    assert len(crate) > 10 and np.median(crate[:, 0]) == pytest.approx(5.15, abs=0.03)


def test_in_plane_slices_see_only_the_legs_of_the_table():
    """At α = 0 the mirror passes rays on in the scan plane (z = 0.15 m): what a planar LIDAR
    sees ahead.  Under the table it sees the legs, outside the robot's corridor, never the top."""
    gw = RobotProbe(VirtualRobot(load_scene("demo"), seed=0))
    gw.send(wire.ConfigSet(1, wire.ScanConfig(-2000, 2000, 0, 0, 100, 20, 0, 0)))
    gw.run(2.0)
    p = world_points(gw)
    assert np.allclose(p[:, 2], 0.15, atol=1e-3)
    under_table = p[(p[:, 0] > 2.15) & (p[:, 0] < 3.05) & (np.abs(p[:, 1] - 2.0) < 0.6)]
    assert len(under_table) > 20
    assert (np.abs(under_table[:, 1] - 2.0) > 0.44).all()  # legs at |y − 2| = 0.45…0.5
    half_width = gw.robot.scene.robot.footprint[1] / 2
    # the corridor looks free
    assert not (np.abs(p[:, 1] - 2.0) < half_width)[(p[:, 0] < 5.0)].any()


def test_scripted_box_appears_mid_run_and_blocks():
    data = {
        "walls": [{"name": "far wall", "center": [5.0, 0.0], "size": [0.1, 6.0], "z": [0.0, 2.0]}],
        "robot": {"start": [0.0, 0.0, 0.0]},
        "events": [
            {
                "t": 1.0,
                "add_box": {
                    "name": "surprise",
                    "center": [1.5, 0.0],
                    "size": [0.3, 0.6],
                    "z": [0, 0.3],
                },
            }
        ],
    }
    scene = scene_from_dict(data, "ev.json")
    gw = RobotProbe(VirtualRobot(scene, seed=0))
    gw.send(wire.ConfigSet(1, wire.ScanConfig(-1000, 1000, 0, 0, 100, 20, 0, 0)))  # in-plane only

    def ahead_mm():
        d = gw.of(wire.ScanSlice)[-1].distance_mm()
        return float(np.median(d[d > 0]))

    gw.run(0.9)
    assert ahead_mm() == pytest.approx(4960, abs=40)  # the wall face at x = 4.95, slightly oblique
    gw.run(
        7.0,
        each_step=lambda t: gw.send(wire.Drive(200, 0, 1)) if round(t * 100) % 10 == 0 else None,
    )
    assert [n for _, n in gw.robot.body.collisions] == ["surprise"]
    assert ahead_mm() < 400  # the box, right in front
    assert [b.name for b in scene.obstacles] == ["far wall"]  # the caller's scene is untouched
