"""Scenarios on the virtual robot: avoidance in AUTO, the value of the 3D window, takeover.

The robot (backend.sim.VirtualRobot) and the gateway (backend.session.RobotSession with its
Perception and Arbiter) run in lockstep in the test's thread on simulated time — 10 ms steps,
exactly as the sim:// link steps them, but with no thread and no pacing, so every run is
deterministic and runs as fast as the machine goes.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from backend import protocol as p
from backend.autonomy import RunMonitor
from backend.control import Mode
from backend.links.base import Link, LinkState
from backend.perception import Perception, PerceptionParams
from backend.profile import profile_from_scene
from backend.session import RobotSession
from backend.sim import VirtualRobot, load_scene

SCENES = Path(__file__).with_name("scenes")
STEP = 0.01
PLANAR_ONLY = p.ScanConfig(-2000, 2000, 0, 0, 100, 20, 2, 1)  # mirror fixed at the horizon


class LockstepLink(Link):
    """The virtual robot as a link the test steps by hand.  `alive = False` cuts the wire
    both ways (the gateway keeps sending into the void; the robot runs on)."""

    def __init__(self, robot: VirtualRobot):
        super().__init__("lockstep://virtual")
        self.robot = robot
        self.mount = robot.mount
        self.profile = profile_from_scene(robot.scene)  # as sim:// does: the scene's robot
        self.t = 0.0
        self.alive = True
        self.drop_estops = False  # lose ESTOP frames on the wire (DRIVE still gets through)
        self._downlink = bytearray()
        self.drives: list[tuple[float, p.Drive]] = []  # DRIVE frames as the robot received them
        self._decoder = p.Decoder()

    def clock(self) -> float:
        return self.t

    def write(self, data: bytes) -> None:
        if self.alive and not (
            self.drop_estops and p.decode(data) and isinstance(p.decode(data)[0], p.EStop)
        ):
            self._downlink += data

    def step(self, session: RobotSession) -> None:
        if self._downlink:
            data, self._downlink = bytes(self._downlink), bytearray()
            self.robot.receive(data)
            self.drives += [(self.t, m) for m in self._decoder.feed(data) if isinstance(m, p.Drive)]
        uplink = self.robot.step(STEP)
        self.t = self.robot.time
        if self.alive:
            session.on_bytes(uplink, self.t)
        session.on_tick(self.t)


class Run:
    """A robot, its session and a monitor; `advance(seconds, until=…)` steps them."""

    def __init__(self, scene="demo", config=None, goal=None, seed=0):
        self.robot = VirtualRobot(load_scene(scene) if isinstance(scene, str) else scene, seed=seed)
        self.link = LockstepLink(self.robot)
        self.session = RobotSession(self.link)
        self.monitor = RunMonitor(self.session)
        self.session.on_link_state(LinkState.CONNECTED, "lockstep")
        if config is not None:
            self.session.set_config(config)
        if goal is not None:
            self.session.arbiter.set_auto(goal_xy=goal)
        self.track: list[tuple[float, float, float, float]] = []  # t, world x, y, heading

    @property
    def arbiter(self):
        return self.session.arbiter

    @property
    def t(self) -> float:
        return self.link.t

    def advance(self, seconds: float, until=None, each=None) -> None:
        for _ in range(int(round(seconds / STEP))):
            self.link.step(self.session)
            self.track.append((self.t, *self.robot.body.pose))
            if each is not None:
                each(self)
            if until is not None and until(self):
                return

    def world_track(self) -> np.ndarray:
        return np.array(self.track)


def goal_world_to_odom(scene_name, world_xy):
    x0, y0, h0 = load_scene(scene_name).robot.start
    c, s = math.cos(h0), math.sin(h0)
    dx, dy = world_xy[0] - x0, world_xy[1] - y0
    return (c * dx + s * dy, -s * dx + c * dy)


DEMO_GOAL = goal_world_to_odom("demo", (4.6, 2.0))  # across the room, past the low table
TABLE_X = (2.2, 3.0)  # the table's extent along the robot's line (demo.json)


@pytest.fixture(scope="module")
def demo_3d():
    run = Run("demo", goal=DEMO_GOAL)
    run.arbiter.engage_auto(0.0)
    run.advance(40.0, until=lambda r: r.arbiter.mode is Mode.IDLE)
    return run


@pytest.fixture(scope="module")
def demo_planar():
    run = Run("demo", config=PLANAR_ONLY, goal=DEMO_GOAL)
    run.arbiter.engage_auto(0.0)
    run.advance(20.0, until=lambda r: bool(r.robot.body.collisions) or r.arbiter.mode is Mode.IDLE)
    return run


# -- AUTO in the demo room ---------------------------------------------------------------------

def test_auto_crosses_the_demo_room_without_a_collision(demo_3d):
    report = demo_3d.monitor.report()
    assert report["collisions"] == []
    assert (
        demo_3d.arbiter.mode is Mode.IDLE
        and demo_3d.arbiter.transitions[-1]["reason"] == "goal reached"
    )
    assert demo_3d.robot.body.pose[0] > 4.3
    assert report["distance_m"] > 4.0
    assert report["obstacles_seen"] >= 3 and report["obstacles_in_corridor"] >= 1
    assert report["min_clearance_m"] is not None and report["min_clearance_m"] > 0.0


def test_facing_the_low_table_it_turns_before_the_top(demo_3d):
    track = demo_3d.world_track()
    beside = track[(track[:, 1] > TABLE_X[0]) & (track[:, 1] < TABLE_X[1])]
    assert len(beside)  # its centre did pass the table's x range …
    # … outside the top (y 1.5 … 2.5) by more than half its own width (0.15 m).
    assert np.all(np.abs(beside[:, 2] - 2.0) > 0.5 + 0.15)
    # The top was seen as an obstacle in the corridor before the robot turned away.
    first_turn = track[np.abs(track[:, 3]) > math.radians(5)][0]
    assert first_turn[1] < TABLE_X[0] - 0.5


def test_collapsed_to_planar_the_same_run_hits_the_table_top(demo_planar, demo_3d):
    collisions = demo_planar.monitor.report()["collisions"]
    assert [name for _, name in collisions] == ["table top"]
    # Under the table legs' gap, facing straight ahead: the planar scan saw only the legs.
    x, y, _ = demo_planar.robot.body.pose
    assert TABLE_X[0] - 0.3 < x < TABLE_X[0] and abs(y - 2.0) < 0.05
    assert demo_planar.session.config_state().applied.alpha_max_cdeg == 0
    # The 3D run, identical but for the mirror, did not touch it.
    assert demo_3d.monitor.report()["collisions"] == []


def test_a_box_appearing_in_the_path_is_detected_and_avoided():
    scene = str(SCENES / "box_appears.json")
    run = Run(scene, goal=goal_world_to_odom(scene, (5.0, 1.5)))
    run.arbiter.engage_auto(0.0)
    run.advance(40.0, until=lambda r: r.arbiter.mode is Mode.IDLE)
    report = run.monitor.report()
    (detection,) = report["detections"]
    assert detection["name"] == "dropped box" and detection["appeared_t"] == 3.0
    assert detection["first_report_t"] is not None
    assert 0.0 < detection["latency_s"] < 0.5 and detection["obstacle_id"] > 0
    # When it appeared the robot was well short of it, heading for it.
    at_drop = run.world_track()[np.searchsorted(run.world_track()[:, 0], 3.0)]
    assert 2.7 - 0.2 - at_drop[1] > 0.8 and abs(at_drop[2] - 1.5) < 0.05
    assert report["collisions"] == []
    assert run.arbiter.transitions[-1]["reason"] == "goal reached"
    assert run.robot.body.pose[0] > 4.7


def test_detection_needs_points_in_the_box_not_a_big_bounding_box():
    run = Run(str(SCENES / "box_appears.json"))
    (watched,) = run.monitor.watched  # the dropped box: odometry (2.2, 0), 0.4 m square
    ys = np.linspace(-1.5, 1.5, 61)
    xs = np.linspace(-0.5, 5.5, 121)
    hall = np.vstack(
        [np.c_[xs, np.full_like(xs, y), np.full_like(xs, 0.15)] for y in (-1.5, 1.5)]
        + [np.c_[np.full_like(ys, x), ys, np.full_like(ys, 0.15)] for x in (-0.5, 5.5)]
    )
    perception = Perception(PerceptionParams(max_obstacle_extent_m=0))  # keep the hall whole
    empty = perception.update(hall.astype(np.float32), (0.0, 0.0, 0.0), now=3.1)
    assert len(empty.obstacles) == 1  # one cluster whose bounds span the whole hall …
    assert run.monitor._reported(watched, empty) is None  # … is not the box
    box = (np.array([2.0, -0.2, 0.0]) + np.random.default_rng(2).random((300, 3)) * [0.4, 0.4, 0.4])
    seen = perception.update(np.vstack((hall, box)).astype(np.float32), (0.5, 0.1, 0.2), now=3.2)
    found = run.monitor._reported(watched, seen)
    assert found and seen.obstacle(found).count < 300


# -- manual takeover ------------------------------------------------------------------------

def cruising_in_auto(seconds=2.0) -> Run:
    run = Run("demo", goal=DEMO_GOAL)
    run.arbiter.engage_auto(0.0)
    run.advance(seconds)
    assert run.arbiter.mode is Mode.AUTO and run.robot.firmware.motor_left > 0
    return run


def test_manual_takeover_overrides_auto_within_one_command_period():
    run = cruising_in_auto()
    t0 = run.t
    run.arbiter.manual_setpoint(0, 800, t0)  # a setpoint alone (a keep-alive in flight) …
    assert run.arbiter.mode is Mode.AUTO      # … takes nothing over
    run.arbiter.take_manual(t0)               # the operator's act does
    run.arbiter.manual_setpoint(0, 800, t0)  # turn on the spot, left
    run.advance(0.1)
    after = [(t, m) for t, m in run.link.drives if t > t0]
    first_t, first = after[0]
    assert first.mode == p.DriveMode.MANUAL and first_t - t0 <= 0.05 + 1e-9
    assert all(m.mode == p.DriveMode.MANUAL for _, m in after)
    assert first.speed_mm_s < run.link.drives[-len(after) - 1][1].speed_mm_s  # braking at once
    run.advance(1.0, each=lambda r: r.arbiter.manual_setpoint(0, 800, r.t))
    assert run.robot.firmware.motor_left < 0 < run.robot.firmware.motor_right  # spinning left


def test_estop_stops_the_robot_and_stays_latched():
    run = cruising_in_auto()
    run.arbiter.estop(run.t, reason="test")
    run.advance(0.05)
    assert run.robot.firmware.estop_latched
    assert run.robot.firmware.motor_left == run.robot.firmware.motor_right == 0
    run.advance(0.3)
    x_stopped = run.robot.body.pose[0]
    assert not run.arbiter.manual_setpoint(300, 0, run.t)
    assert not run.arbiter.engage_auto(run.t)
    run.advance(3.0, each=lambda r: r.arbiter.manual_setpoint(300, 0, r.t))  # an operator insisting
    assert run.robot.body.pose[0] == pytest.approx(x_stopped, abs=0.005)
    assert run.arbiter.mode is Mode.ESTOP and run.robot.firmware.estop_latched
    assert run.session.snapshot(points=False).robot_state & p.State.ESTOP_LATCHED
    run.arbiter.reset_estop(run.t)
    run.advance(0.5)
    assert not run.robot.firmware.estop_latched and run.arbiter.mode is Mode.IDLE
    assert run.robot.body.pose[0] == pytest.approx(x_stopped, abs=0.005)  # released into IDLE


def test_stale_manual_input_stops_the_robot():
    run = Run("demo")
    run.advance(0.5)
    run.arbiter.take_manual(run.t)
    run.advance(1.5, each=lambda r: r.arbiter.manual_setpoint(200, 0, r.t))
    last_setpoint = run.t
    assert run.robot.firmware.motor_left > 0
    run.advance(1.5)  # the operator's joystick went quiet
    x = run.robot.body.pose[0]
    run.advance(1.0)
    assert run.robot.body.pose[0] == pytest.approx(x, abs=0.002)
    assert run.robot.firmware.motor_left == run.robot.firmware.motor_right == 0
    assert run.arbiter.mode is Mode.MANUAL  # stopped, not handed to AUTO
    stale = [e for e in run.session.events.recent("control") if "stale" in e.text]
    assert len(stale) == 1 and 0.5 <= stale[0].t - last_setpoint <= 0.56
    # The gateway kept sending (zero) DRIVEs all along: the robot stopped on the command.
    assert [m.speed_mm_s for t, m in run.link.drives if t > last_setpoint + 1.0][-5:] == [0] * 5


def test_link_dying_stops_the_robot_by_its_own_watchdog():
    run = cruising_in_auto()
    assert run.robot.firmware.motor_left > 0
    t_cut = run.t
    run.link.alive = False  # gateway and link gone: no more DRIVE reaches the robot
    stopped_at = []
    run.advance(
        1.0,
        each=lambda r: (
            stopped_at.append(r.t)
            if (not stopped_at and r.robot.firmware.motor_left == r.robot.firmware.motor_right == 0)
            else None
        ),
    )
    assert stopped_at and 0.40 <= stopped_at[0] - t_cut <= 0.52
    x = run.robot.body.pose[0]
    run.advance(1.0)
    assert run.robot.body.pose[0] == pytest.approx(x, abs=0.002)
    # The gateway noticed the silence and left AUTO, so the link coming back moves nothing.
    assert run.arbiter.mode is Mode.IDLE and run.arbiter.transitions[-1]["reason"] == "robot silent"
    run.link.alive = True
    run.advance(2.0)
    assert run.robot.body.pose[0] == pytest.approx(x, abs=0.002)


def test_a_lost_estop_frame_is_repeated_until_the_robot_latches():
    run = cruising_in_auto()
    run.link.drop_estops = True
    run.arbiter.estop(run.t, reason="test")
    run.advance(0.3)
    assert not run.robot.firmware.estop_latched  # the frame was lost …
    assert run.robot.firmware.motor_left == 0  # … but the zero DRIVEs stopped the motors
    run.link.drop_estops = False
    run.advance(0.8)
    assert run.robot.firmware.estop_latched


def test_an_estop_latched_on_the_robot_is_taken_over_by_the_arbiter():
    run = cruising_in_auto()
    run.robot.receive(p.encode(p.EStop(1)))  # latched by someone else (another gateway)
    run.advance(0.5)
    assert run.arbiter.mode is Mode.ESTOP
    assert "robot reports" in run.arbiter.transitions[-1]["reason"]


# -- the headless run --------------------------------------------------------------------------

def test_headless_autonomous_report(tmp_path):
    from app.main import main

    out = tmp_path / "report.json"
    scene = SCENES / "box_appears.json"
    code = main(["--headless", "--link", "sim://", "--scene", str(scene), "--speed", "max",
                 "--duration", "8", "--autonomous", "--goal", "4.5,0", "--report", str(out)])
    assert code == 0
    auto = json.loads(out.read_text())["autonomy"]
    assert auto["collisions"] == [] and auto["collision_count"] == 0
    assert (
        auto["transitions"][0]["to"] == "AUTO"
        and auto["transitions"][0]["reason"] == "autonomous run"
    )
    assert auto["distance_m"] > 1.0 and auto["perception_updates"] >= 70
    (box,) = auto["detections"]
    assert box["name"] == "dropped box" and 0 < box["latency_s"] < 0.5
    assert auto["obstacles_seen"] >= 1 and auto["min_clearance_m"] > 0


@pytest.mark.parametrize("argv,message", [
    (["--goal", "1,2"], "--goal only applies with --autonomous"),
    (["--autonomous", "--goal", "north"], "expected X,Y"),
])
def test_headless_autonomous_bad_arguments(argv, message, capsys):
    from app.main import main

    with pytest.raises(SystemExit) as exc:
        main(["--headless", "--duration", "1"] + argv)
    assert exc.value.code == 2 and message in capsys.readouterr().err
