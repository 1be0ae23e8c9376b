"""The robot profile: one source for the body, the limits and the clearance, from a file, the
scene or the window; bad files are one clear line."""
from __future__ import annotations

import subprocess
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from backend.links import open_link
from backend.profile import ProfileError, RobotProfile, profile_from_scene
from backend.session import RobotSession
from backend.sim.scene import scene_from_dict

GOOD = """
name = "rover-2"
length_m = 0.42
width_m = 0.56
height_m = 0.30
min_clearance_m = 0.12

[limits]
max_speed_mm_s = 250
max_accel_mm_s2 = 400

[rig]
height = 0.2
mirror_offset = 0.06
yaw_deg = 90
"""


def test_a_profile_file_sets_the_body_limits_clearance_and_rig(tmp_path):
    path = tmp_path / "rover.toml"
    path.write_text(GOOD)
    prof = RobotProfile.load(path)
    assert (prof.name, prof.length_m, prof.width_m, prof.height_m, prof.min_clearance_m) == \
        ("rover-2", 0.42, 0.56, 0.30, 0.12)
    assert prof.limits.max_speed_mm_s == 250 and prof.limits.max_accel_mm_s2 == 400
    assert prof.limits.max_decel_mm_s2 == RobotProfile().limits.max_decel_mm_s2  # unset: default
    assert prof.mount.height == 0.2 and prof.mount.mirror_offset == 0.06
    assert prof.mount.yaw == pytest.approx(1.5707963)
    params = prof.perception_params()
    # the corridor is the footprint grown by the clearance; the band reaches the robot's top
    assert params.half_width_m == pytest.approx(0.56 / 2 + 0.12)
    assert params.corridor_z[1] == pytest.approx(0.30 + params.height_margin_m)
    assert (
        prof.auto_params().min_clearance_m == 0.12 and prof.auto_params().cruise_speed_mm_s <= 250
    )
    assert RobotProfile.from_dict(prof.as_dict()) == prof   # settings round trip


@pytest.mark.parametrize("text,message", [
    ("width_m = 'wide'", "width_m must be a finite number"),
    ("width_m = 0.01", "width_m must be a number of metres in 0.05 … 3"),
    ("min_clearance_m = -0.1", "min_clearance_m must be in 0 … 1.0 m"),
    ("colour = 'red'", "unknown setting 'colour'"),
    ("[limits]\nmax_speed_mm_s = 900", "limits above what the robot accepts"),
    ("[limits]\nmax_speed_mm_s = 0", "Limits.max_speed_mm_s must be a number > 0"),
    ("[limits]\nwarp = 9", "unknown setting 'warp'"),
    ("[rig]\nmirror_offset = -1", "rig.mirror_offset"),
    ("[rig]\nupside_down = 3", "rig.upside_down: expected true or false"),
    ("[rig]\nroll = 3", "rig.roll: unknown field"),
    ("width_m = ", "not valid TOML"),
])
def test_bad_profiles_are_one_line_naming_the_file_and_field(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ProfileError) as info:
        RobotProfile.load(path)
    assert (
        message in str(info.value) and str(path) in str(info.value) and "\n" not in str(info.value)
    )


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(ProfileError, match="cannot read it"):
        RobotProfile.load(tmp_path / "nope.toml")
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ProfileError, match="not a text file|not valid TOML"):
        RobotProfile.load(tmp_path / "bin.toml")


@settings(max_examples=200, deadline=None)
@given(
    st.dictionaries(
        st.sampled_from(
            ["name", "length_m", "width_m", "height_m", "min_clearance_m", "limits", "rig", "other"]
        ),
        st.one_of(
            st.none(),
            st.booleans(),
            st.floats(allow_nan=True),
            st.text(max_size=5),
            st.dictionaries(st.text(max_size=12), st.floats(allow_nan=True), max_size=3),
        ),
    )
)
def test_any_parsed_document_is_a_profile_or_a_profile_error(data):
    try:
        prof = RobotProfile.from_dict(data)
    except ProfileError as e:
        assert "\n" not in str(e)
    else:
        assert 0.05 <= prof.width_m <= 3 and prof.limits.max_speed_mm_s > 0


def test_sim_takes_its_robot_from_the_scene():
    scene = scene_from_dict({"name": "wide", "robot": {"footprint": [0.4, 0.56], "height": 0.3}})
    prof = profile_from_scene(scene)
    assert (prof.length_m, prof.width_m, prof.height_m) == (0.4, 0.56, 0.3)
    link = open_link("sim://demo", autostart=False)
    session = RobotSession(link)
    assert session.profile.width_m == 0.30 and session.perception.params.robot_width_m == 0.30
    explicit = RobotSession(
        open_link("sim://demo", autostart=False), profile=RobotProfile(width_m=0.5)
    )
    assert explicit.perception.params.robot_width_m == 0.5
    # a link that does not know its robot: the default profile (the terminal's settings)
    fallback = RobotSession(
        open_link("tcp://127.0.0.1:9"), default_profile=RobotProfile(width_m=0.45)
    )
    assert fallback.profile.width_m == 0.45


def test_set_profile_switches_on_the_link_thread():
    session = RobotSession(open_link("sim://demo", autostart=False))
    session.set_profile(RobotProfile(width_m=0.5, min_clearance_m=0.2,
                                     limits=RobotProfile().limits.__class__(max_speed_mm_s=150)))
    assert session.perception.params.robot_width_m == 0.30   # not yet: between two batches
    session.on_tick(0.0)
    assert (
        session.perception.params.robot_width_m == 0.5
        and session.perception.params.side_margin_m == 0.2
    )
    assert session.arbiter.limits.max_speed_mm_s == 150
    assert session.arbiter.policy.params.min_clearance_m == 0.2
    assert any("robot profile" in e.text for e in session.events.recent())


def test_command_line_profile(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("width_m = 9")
    p = subprocess.run([sys.executable, "-m", "app.main", "--headless", "--duration", "1",
                        "--robot-profile", str(bad)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "width_m must be a number of metres" in p.stderr
    # after argparse's usage
    assert "width_m must be a number" in p.stderr.strip().splitlines()[-1]
