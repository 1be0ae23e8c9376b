"""Scene files and ray casting against hand-worked cases."""
import json
import math

import numpy as np
import pytest

from backend.sim.scene import FLOOR, NO_HIT, Box, Scene, SceneError, load_scene, scene_from_dict


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_demo_scene_has_the_low_table_case():
    scene = load_scene("demo")
    names = [b.name for b in scene.obstacles]
    top = scene.obstacles[names.index("table top")]
    legs = [b for b in scene.obstacles if b.name.startswith("table leg")]
    x0, y0, heading = scene.robot.start
    assert heading == 0.0
    half_width = scene.robot.footprint[1] / 2
    # The top is across the robot's path and below its height, above the LIDAR's plane.
    assert abs(top.center[1] - y0) < top.size[1] / 2 - half_width
    assert scene.mount.height < top.z[0] < scene.robot.height
    # Every leg is outside the robot's corridor and tall enough for the planar scan to see.
    assert len(legs) == 4
    for leg in legs:
        assert abs(leg.center[1] - y0) - leg.size[1] / 2 > half_width
        assert leg.z[0] <= scene.mount.height <= leg.z[1]


def test_load_by_path_and_errors(tmp_path):
    good = tmp_path / "one.json"
    good.write_text(
        json.dumps({"boxes": [{"name": "b", "center": [1, 0], "size": [0.2, 0.2], "z": [0, 1]}]})
    )
    scene = load_scene(str(good))
    assert scene.name == "one" and [b.name for b in scene.obstacles] == ["b"]

    with pytest.raises(SceneError, match=r"nope\.json: no such scene file"):
        load_scene(str(tmp_path / "nope.json"))
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    with pytest.raises(SceneError, match=r"^bad\.json: not valid JSON"):
        load_scene(str(bad))


@pytest.mark.parametrize(
    "patch, message",
    [
        (
            {
                "walls": [{"name": "a", "center": [0, 0], "size": [1, 1], "z": [0, 1]}] * 2
                + [{"name": "c", "center": [0, 0], "size": [1, 1, 1], "z": [0, 1]}]
            },
            r"walls\[2\]\.size: expected 2 numbers",
        ),
        (
            {"boxes": [{"name": "a", "center": [0, "x"], "size": [1, 1], "z": [0, 1]}]},
            r"boxes\[0\]\.center\[1\]: expected a number",
        ),
        (
            {"boxes": [{"name": "a", "center": [0, 0], "size": [1, 1], "z": [1, 0.5]}]},
            r"boxes\[0\]\.z: top 0\.5 must be above",
        ),
        (
            {"boxes": [{"name": "a", "center": [0, 0], "size": [0, 1], "z": [0, 1]}]},
            r"boxes\[0\]\.size\[0\]: 0 out of range",
        ),
        (
            {"boxes": [{"name": "a", "center": [0, 0], "size": [1, 1], "z": [0, 1], "colour": 3}]},
            r"boxes\[0\]\.colour: unknown field",
        ),
        ({"robot": {"height": -1}}, r"robot\.height: -1 out of range"),
        ({"lidar": {"rotation_hz": 20}}, r"lidar\.rotation_hz: 20 out of range"),
        ({"rig": {"upside_down": "yes"}}, r"rig\.upside_down: expected true or false"),
        (
            {"rig": {"mirror_offset": 1e300}},
            r"rig\.mirror_offset: 1e\+300 out of range \(expected > 0\.0 and <= 1\.0\)",
        ),
        ({"rig": {"height": 7}}, r"rig\.height: 7 out of range"),
        ({"rig": {"y": -6}}, r"rig\.y: -6 out of range \(expected within -5\.0…5\.0\)"),
        ({"rig": {"yaw_deg": 400}}, r"rig\.yaw_deg: 400 out of range"),
        ({"rig": {"yaw": 0.1}}, r"rig\.yaw: unknown field"),
        ({"events": [{"t": 1}]}, r"events\[0\]: expected exactly one of add_box, remove"),
        ({"walls": {}}, r"walls: expected a list"),
        (
            {"boxes": [{"name": "a", "center": [0, 0], "size": [1, 1], "z": [0, 1]}] * 2},
            r"boxes\[1\]\.name: 'a' is used twice",
        ),
    ],
)
def test_validation_messages(patch, message):
    with pytest.raises(SceneError, match=r"^t\.json: " + message):
        scene_from_dict(patch, "t.json")


def test_scene_error_is_one_line():
    with pytest.raises(SceneError) as info:
        scene_from_dict({"walls": [{"name": "w"}]}, "x.json")
    assert "\n" not in str(info.value) and str(info.value) == "x.json: walls[0].center: missing"


def _one_box(**kw) -> Scene:
    box = dict(name="b", center=(2.0, 0.0), size=(1.0, 2.0), z=(0.0, 1.0))
    box.update(kw)
    return Scene(name="t", boxes=[Box(**box)])


def test_cast_axis_aligned_box_and_floor():
    scene = _one_box()
    origins = np.array([[0, 0, 0.5], [0, 0, 0.5], [0, 0, 0.5], [0, 0, 0.5], [0, 3, 0.5]], float)
    dirs = unit([[1, 0, 0], [1, 0.5, 0], [-1, 0, 0], [1, 0, -1], [1, 0, 0]])
    d, hit = scene.cast(origins, dirs)
    assert hit.tolist() == [0, 0, NO_HIT, FLOOR, NO_HIT]
    assert d[0] == pytest.approx(1.5)  # the box's face x = 1.5
    assert d[1] == pytest.approx(1.5 * math.hypot(1, 0.5))  # still the x-face: y = 0.75 < 1
    assert math.isinf(d[2]) and math.isinf(d[4])
    assert d[3] == pytest.approx(0.5 * math.sqrt(2))  # floor before the box (z = 0 at x = 0.5)


def test_cast_top_face_z_range_and_normals():
    scene = _one_box(z=(0.4, 0.45))  # a table top
    origins = np.array([[0, 0, 0.15], [0, 0, 0.15], [2, 0, 1.0]], float)
    dirs = unit([[1, 0, 0], [1.5, 0, 0.25 + 1e-9], [0, 0, -1]])
    d, hit, normal = scene.cast_with_normals(origins, dirs)
    assert hit[0] == NO_HIT  # passes under the top (no floor hit: horizontal)
    assert hit[1] == 0 and normal[1] == pytest.approx([-1, 0, 0], abs=1e-6)  # the near edge
    assert hit[2] == 0 and d[2] == pytest.approx(0.55) and normal[2] == pytest.approx([0, 0, 1])


def test_cast_yawed_box_matches_rotated_geometry():
    # A 1 x 1 box at the origin turned 45°: its corner points along +x at x = √2/2.
    scene = Scene(
        name="t",
        floor=False,
        boxes=[Box("d", (0.0, 0.0), (1.0, 1.0), (0.0, 1.0), math.radians(45))],
    )
    d, hit, normal = scene.cast_with_normals(np.array([[-3, 0.2, 0.5]]), np.array([[1.0, 0, 0]]))
    # Face x·cos45 − y·sin45 ... the face through (−√2/2, 0) and (0, √2/2): y = x + √2/2.
    assert hit[0] == 0
    assert -3 + d[0] == pytest.approx(0.2 - math.sqrt(2) / 2)
    assert normal[0] == pytest.approx([-math.sqrt(0.5), math.sqrt(0.5), 0])


def test_cast_inside_box_and_parallel_rays():
    scene = _one_box()
    d, hit = scene.cast(
        np.array([[2, 0, 0.5], [0, 1.0, 0.5], [0, 1.0001, 0.5]]),
        unit([[1, 0, 0], [1, 0, 0], [1, 0, 0]]),
    )
    assert hit[0] == 0 and d[0] == 0.0  # starts inside
    assert hit[1] == 0 and d[1] == pytest.approx(1.5)  # grazes the side face y = 1: inclusive
    assert hit[2] == NO_HIT


def test_cast_is_vectorised_over_many_rays_and_boxes():
    scene = load_scene("demo")
    rng = np.random.default_rng(1)
    n = 5000
    origins = np.tile([1.0, 2.0, 0.3], (n, 1))
    dirs = unit(rng.normal(size=(n, 3)))
    d, hit = scene.cast(origins, dirs)
    assert d.shape == (n,) and hit.shape == (n,)
    # Every hit point lies on the surface it reports: inside its box's slab (with tolerance).
    pts = origins + d[:, None] * dirs
    for i in np.flatnonzero(hit >= 0)[:500]:
        b = scene.obstacles[hit[i]]
        c, s = math.cos(-b.yaw), math.sin(-b.yaw)
        rel = pts[i, :2] - b.center
        local = (c * rel[0] - s * rel[1], s * rel[0] + c * rel[1])
        assert abs(local[0]) <= b.size[0] / 2 + 1e-9 and abs(local[1]) <= b.size[1] / 2 + 1e-9
        assert b.z[0] - 1e-9 <= pts[i, 2] <= b.z[1] + 1e-9
    floor = hit == FLOOR
    assert floor.any() and np.allclose(pts[floor, 2], 0.0)


def test_events_add_and_remove_boxes_on_a_copy():
    scene = scene_from_dict(
        {
            "events": [
                {
                    "t": 1.0,
                    "add_box": {"name": "new", "center": [1, 0], "size": [0.2, 0.2], "z": [0, 0.5]},
                },
                {"t": 2.0, "remove": "new"},
            ]
        }
    )
    work = scene.copy()
    work.apply_event(scene.events[0])
    assert [b.name for b in work.obstacles] == ["new"] and scene.obstacles == []
    _, hit = work.cast(np.array([[0, 0, 0.2]]), np.array([[1.0, 0, 0]]))
    assert hit[0] == 0
    work.apply_event(scene.events[1])
    assert work.obstacles == []
