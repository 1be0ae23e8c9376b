"""The headless run on the virtual robot: geometry, loss, wire cost, report, capture/replay,
errors, determinism, several sessions. Simulated time runs unpaced (--speed max)."""
import json
import subprocess
import sys

import numpy as np
import pytest
from linksupport import CollectingSink
from scenesupport import distance_to_solids, to_world

from app.main import main
from backend import protocol as p
from backend.gateway import Gateway
from backend.links import open_link
from backend.recording import RX, read_capture
from backend.session import RobotSession
from backend.sim import load_scene


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    """One 20-simulated-second headless run of the demo scene, shared by the tests below."""
    d = tmp_path_factory.mktemp("run")
    files = {k: d / n for k, n in (("report", "r.json"), ("capture", "c.bin"), ("points", "p.npy"))}
    rc = main(
        [
            "--headless",
            "--link",
            "sim://demo",
            "--duration",
            "20",
            "--speed",
            "max",
            "--seed",
            "3",
            *(x for k, f in files.items() for x in (f"--{k}", str(f))),
        ]
    )
    assert rc == 0
    return {"report": json.loads(files["report"].read_text()), "points": np.load(files["points"]),
            "capture": files["capture"]}







def test_clean_link_loses_nothing_and_is_cheap_on_the_wire(demo_run):
    r = demo_run["report"]
    assert r["frames"] > 800 and r["slices"] > 100
    assert r["frames_lost"] == 0 and r["frames_corrupt"] == 0 and r["discarded_bytes"] == 0
    assert 0 < r["bytes_per_sample_wire"] <= 4.5
    assert r["duration_s"] == pytest.approx(20.0, abs=0.02)


def test_points_hit_the_wall_behind_the_window(demo_run):
    scene = load_scene("demo")
    world = to_world(demo_run["points"], scene.robot.start)
    # the mirror looks along +x from the start pose: the east wall is behind the window
    east = max(scene.walls, key=lambda b: b.center[0])
    face = east.center[0] - east.size[0] / 2
    near = world[world[:, 0] > face - 0.4]
    assert len(near) > 300
    error = np.abs(near[:, 0] - face)
    assert np.median(error) < 0.03 and np.percentile(error, 95) < 0.08  # A1 noise: 0.5 % of 5.4 m
    assert near[:, 2].max() > 1.5  # the reflected fan climbs the wall


def test_every_point_lies_on_a_surface_and_the_table_top_is_seen(demo_run):
    scene = load_scene("demo")
    world = to_world(demo_run["points"], scene.robot.start)
    assert np.percentile(distance_to_solids(world, scene), 99) < 0.08
    top = next(b for b in scene.boxes if b.name == "table top")
    on_top = (
        (np.abs(world[:, 0] - top.center[0]) < top.size[0] / 2)
        & (np.abs(world[:, 1] - top.center[1]) < top.size[1] / 2)
        & (np.abs(world[:, 2] - top.z[0]) < 0.05)
    )
    assert on_top.sum() > 10


def test_report_fields_are_present_and_sane(demo_run):
    r = demo_run["report"]
    for key in ("frames", "samples", "points", "frames_lost", "frames_corrupt", "discarded_bytes",
                "bytes_per_sample_wire", "latency_ms", "sweep_time_s", "slices", "planar_points",
                "link_events", "config_applied"):
        assert key in r, key
    assert r["samples"] >= r["points"] == len(demo_run["points"]) > 1000
    assert 0 < r["latency_ms"]["p50"] <= r["latency_ms"]["p99"]
    # default sweep: 21 positions at ≈ 7.5 rotations/s (plus settle waits) ≈ 2.8 s
    assert 2.0 < r["sweep_time_s"] < 4.0
    assert 150 < r["planar_points"] < 400
    assert r["config_applied"]["beta_min_cdeg"] == p.ScanConfig.DEFAULT.beta_min_cdeg
    assert [e["text"].split(":")[0] for e in r["link_events"]] == [
        "connecting",
        "connected",
        "closed",
    ]


def test_capture_replays_to_the_same_frames_and_points(demo_run, tmp_path):
    captured = b"".join(c.data for c in read_capture(demo_run["capture"], RX))
    live_messages = p.decode(captured)
    # the replay link delivers exactly the captured bytes …
    link = open_link(f"replay://{demo_run['capture']}", speed="max")
    sink = CollectingSink()
    link.start(sink)
    assert link.wait(10)
    assert p.decode(bytes(sink.data)) == live_messages
    # … and a session on it reconstructs the same points as the live run; with no --duration
    # the replay runs to the end of the capture (it knows its length)
    report_path = tmp_path / "replay.json"
    points_path = tmp_path / "replay.npy"
    assert main(["--headless", "--link", f"replay://{demo_run['capture']}", "--speed", "max",
                 "--report", str(report_path), "--points", str(points_path)]) == 0
    again = json.loads(report_path.read_text())
    assert again["link_events"][-1]["text"] == "closed: end of capture"
    assert again["duration_s"] == pytest.approx(demo_run["report"]["duration_s"], abs=0.05)
    for key in ("frames", "samples", "points", "slices", "frames_lost", "sweep_time_s"):
        assert again[key] == demo_run["report"][key], key
    np.testing.assert_array_equal(np.load(points_path), demo_run["points"])


def sim_capture(tmp_path, name, seed, speed, seconds=2.0):
    session = RobotSession(open_link("sim://demo", seed=seed, speed=speed))
    session.start_capture(tmp_path / name)
    session.link.stop_at = seconds
    session.start()
    assert session.link.wait(20)
    session.stop()
    return b"".join(c.data for c in read_capture(tmp_path / name, RX))


def test_same_seed_same_bytes_at_any_speed(tmp_path):
    fast = sim_capture(tmp_path, "a.bin", seed=7, speed="max")
    paced = sim_capture(tmp_path, "b.bin", seed=7, speed=40)  # 2 s simulated = 50 ms wall
    other = sim_capture(tmp_path, "c.bin", seed=8, speed="max")
    assert len(fast) > 10_000
    assert fast == paced
    assert fast != other


def test_two_sessions_at_once_are_independent():
    with Gateway() as gateway:
        a = gateway.connect("sim://demo", seed=1, speed="max", start=False)
        b = gateway.connect("sim://demo", seed=2, speed="max", start=False)
        assert a.name != b.name and gateway.sessions == [a, b]
        for s in (a, b):
            s.link.stop_at = 3.0
        a.arbiter.manual_timeout_s = 10.0  # one setpoint held for the whole run
        a.drive(200, 0)  # only robot a is told to move
        a.start()
        b.start()
        assert a.link.wait(20) and b.link.wait(20)
        sa, sb = a.stats(), b.stats()
        start_x = a.link.robot.scene.robot.start[0]
        assert a.link.robot.body.pose[0] > start_x + 0.2
        assert b.link.robot.body.pose[0] == pytest.approx(start_x)
        assert a.snapshot().pose[0] > 0.2 and b.snapshot().pose == (0.0, 0.0, 0.0)
        assert sa.frames > 100 and sb.frames > 100 and sa.frames_lost == sb.frames_lost == 0
        assert not np.array_equal(a.points.snapshot().xyz[:50], b.points.snapshot().xyz[:50])
    assert gateway.sessions == []


@pytest.mark.parametrize("argv,what", [
    (["--link", "warp://nowhere"], "unknown link type"),
    (["--link", "/dev/ttyDOESNOTEXIST0"], "does not exist"),
    (["--link", "sim://demo", "--scene", "{bad_scene}"], "bad scene"),
    (["--link", "sim:///no/such/scene.json"], "no such scene"),
    (["--link", "sim://demo?speed=warp"], "bad speed"),
    (["--link", "replay://{bad_scene}"], "not a mirrorscan capture"),
    (["--link", "replay://{bad_scene}", "--seed", "2"], "--seed only applies to sim:// and avr://"),
])
def test_bad_input_exits_2_with_one_line(argv, what, tmp_path, capsys):
    bad_scene = tmp_path / "broken.json"
    bad_scene.write_text('{"walls": [ {"center": [1, 2]} ')  # truncated JSON
    argv = [a.replace("{bad_scene}", str(bad_scene)) for a in argv]
    assert main(["--headless", "--duration", "1", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mirrorscan: ") and what in err[0]


def test_console_script_bad_uri_exit_code():
    proc = subprocess.run(
        [sys.executable, "-m", "app.main", "--headless", "--link", "nope://x", "--duration", "1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "unknown link type" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_headless_needs_a_duration(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--headless"])
    assert exit_.value.code == 2 and "--duration" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv,what",
    [
        (
            ["--in-process", "--rt-priority", "20"],
            "needs the backend in its own process, and --in-process",
        ),
        (["--in-process", "--backend-process"], "not allowed with argument"),
        (["--headless", "--duration", "1", "--in-process"], "is for the terminal"),
        (["--backend-process", "--rt-priority", "0"], "must be 1…99, got 0"),
        (["--backend-process", "--rt-priority", "high"], "not a whole number"),
        (["--headless", "--duration", "1", "--backend-process"], "is for the terminal"),
    ],
)
def test_backend_process_options_are_checked(argv, what, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2 and what in capsys.readouterr().err
