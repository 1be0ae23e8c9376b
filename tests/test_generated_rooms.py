"""AUTO in rooms nobody designed: generated from a fixed seed list (tests/scenegen.py), with
random robot sizes, so nothing is tuned to the demo room.

The robot's profile comes from each scene (as sim:// does), so perception's corridor, height
band and clearance fit the generated body.  Seeds: SEEDS by default; MIRRORSCAN_ROOM_SEEDS=A-B
runs more (e.g. 0-9: docs/perception-control.md gives the figures of such a run).
"""
from __future__ import annotations

import os
import random

import numpy as np
import pytest
import scenegen
from test_scenarios import Run

from backend.control import Mode
from backend.sim.scene import scene_from_dict

SEEDS = [0, 1]
if os.environ.get("MIRRORSCAN_ROOM_SEEDS"):
    a, b = os.environ["MIRRORSCAN_ROOM_SEEDS"].split("-")
    SEEDS = list(range(int(a), int(b) + 1))


def drive(scene_dict, facts, seconds):
    scene = scene_from_dict(scene_dict)
    run = Run(scene)
    x0, y0, _ = scene.robot.start          # every generated start faces +x
    gx, gy = facts["goal"]
    run.arbiter.set_auto(goal_xy=(gx - x0, gy - y0))
    run.arbiter.engage_auto(0.0)
    run.advance(
        seconds, until=lambda r: r.arbiter.mode is not Mode.AUTO or bool(r.robot.body.collisions)
    )
    return run, run.monitor.report()


@pytest.mark.parametrize("seed", SEEDS)
def test_cluttered_room_no_contact_and_the_clearance_kept(seed):
    run, report = drive(*scenegen.clutter(random.Random(seed)), seconds=40)
    assert report["collision_count"] == 0, report["collisions"]
    # the profile's 0.10 m, less one 5 cm voxel of perception's quantisation
    assert report["min_clearance_m"] >= 0.05
    assert run.arbiter.mode in (Mode.IDLE, Mode.STUCK, Mode.AUTO)


@pytest.mark.parametrize("seed", SEEDS)
def test_a_gap_narrower_than_the_robot_is_a_stop_never_contact(seed):
    scene, facts = scenegen.gap(random.Random(seed), passable=False)
    # searching along the wall for a way through ends 20 s after the goal last came nearer
    run, report = drive(scene, facts, seconds=70)
    assert report["collision_count"] == 0, report["collisions"]
    track = run.world_track()
    assert track[:, 1].max() < facts["wall_x"]          # never through the wall
    assert run.arbiter.mode is Mode.STUCK and report["stuck"]   # it stopped and says why
    assert report["final_mode"] == "STUCK"


@pytest.mark.parametrize("seed", SEEDS)
def test_a_table_the_robot_fits_under_it_passes_under(seed):
    scene, facts = scenegen.table(random.Random(seed), fits_under=True)
    run, report = drive(scene, facts, seconds=40)
    assert report["collision_count"] == 0, report["collisions"]
    assert any(t["reason"] == "goal reached" for t in report["transitions"])
    x0, x1 = facts["table_x"]
    track = run.world_track()
    assert (track[:, 1] > x1).any() and np.all(
        np.abs(track[:, 2] - scene["robot"]["start"][1]) < 0.5
    )


@pytest.mark.parametrize("seed", SEEDS)
def test_a_table_too_low_to_pass_under_is_a_stop_never_contact(seed):
    scene, facts = scenegen.table(random.Random(seed), fits_under=False)
    run, report = drive(scene, facts, seconds=40)
    assert report["collision_count"] == 0, report["collisions"]
    x0, _ = facts["table_x"]
    front = run.world_track()[:, 1] + scene["robot"]["footprint"][0] / 2
    assert front.max() < x0                               # never under the top
    assert run.arbiter.mode is Mode.STUCK
