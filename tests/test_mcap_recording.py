"""MCAP recordings (backend/mcap_recorder.py) read back with independent readers: the official
`mcap` reader, `mcap-protobuf-support` for Foxglove's protobuf schemas, Foxglove's own schema
package for the names and fields; replay://run.mcap against replay:// of an MSCAP capture."""
import importlib
import json
import math

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from app.main import main
from backend.links import open_link
from backend.session import RobotSession

SEED = 3
SECONDS = 12

# channel → the Foxglove well-known schema (None: ours, JSON or raw bytes)
FOXGLOVE = {"points": "PointCloud", "scan": "LaserScan", "tf": "FrameTransforms",
            "obstacles": "SceneUpdate", "log": "Log"}
OURS = {
    "telemetry": "mirrorscan.Telemetry",
    "mode": "mirrorscan.Mode",
    "config": "mirrorscan.ConfigApplied",
    "link/rx": "mirrorscan.LinkBytes",
    "link/tx": "mirrorscan.LinkBytes",
}


def run_session(uri, record=None, seconds=None, **options):
    """A session on `uri` to its end (recording to `record` if given); the verdicts it published."""
    session = RobotSession(open_link(uri, **options))
    verdicts = []
    publish = session._publish_verdict

    def keep(result):  # every verdict, as the arbiter got it
        verdicts.append((round(result.t, 6), result.clearance_m, result.n_points))
        publish(result)
    session._publish_verdict = keep
    if record is not None:
        session.start_capture(record)
    if seconds is not None:
        session.link.stop_at = seconds
    session.start()
    assert session.link.wait(60)
    session.stop()
    return session, verdicts


def read_all(path):
    """{topic: [(schema name, message, decoded or None)]} with the official reader."""
    out = {}
    with open(path, "rb") as f:
        for schema, channel, message, decoded in _decoded(make_reader(f)):
            out.setdefault(channel.topic, []).append(
                (schema.name if schema else None, message, decoded)
            )
    return out


def _decoded(reader):
    """Every message, decoded where a decoder exists (protobuf; JSON by hand; raw bytes as is)."""
    factory = DecoderFactory()
    cache = {}
    for schema, channel, message in reader.iter_messages(log_time_order=False):
        if channel.message_encoding == "json":
            yield schema, channel, message, json.loads(message.data)
        elif channel.message_encoding == "protobuf":
            decode = cache.get(schema.id) or cache.setdefault(
                schema.id, factory.decoder_for("protobuf", schema)
            )
            yield schema, channel, message, decode(message.data)
        else:
            yield schema, channel, message, None


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("mcap")
    path = d / "run.mcap"
    session, verdicts = run_session(
        "sim://demo", record=path, seconds=SECONDS, seed=SEED, speed="max"
    )
    return {
        "path": path,
        "session": session,
        "verdicts": verdicts,
        "topics": read_all(path),
        "dir": d,
    }


def test_every_channel_is_there_with_foxglove_schemas(recorded):
    topics = recorded["topics"]
    prefix = "/sim_demo/"
    assert set(topics) == {prefix + k for k in (*FOXGLOVE, *OURS)}
    for name, kind in FOXGLOVE.items():
        # the name Foxglove's own schema package gives the type, and its fields all decoded
        official = importlib.import_module(f"foxglove_schemas_protobuf.{kind}_pb2")
        descriptor = getattr(official, kind).DESCRIPTOR
        schema_names = {s for s, _, _ in topics[prefix + name]}
        assert schema_names == {descriptor.full_name}, name
        decoded = topics[prefix + name][0][2]
        assert {f.name for f in descriptor.fields} <= {f.name for f in decoded.DESCRIPTOR.fields}
    for name, schema in OURS.items():
        assert {s for s, _, _ in topics[prefix + name]} == {schema}, name


def test_message_counts_match_the_session(recorded):
    topics, session = recorded["topics"], recorded["session"]
    stats = session.stats()
    clouds = [d for _, _, d in topics["/sim_demo/points"]]
    assert sum(len(c.data) // c.point_stride for c in clouds) == stats.points
    assert len(topics["/sim_demo/scan"]) == stats.planar_scans > 50
    assert len(topics["/sim_demo/log"]) == sum(session.events.counts.values()) >= 3
    assert sum(len(m.data) for _, m, _ in topics["/sim_demo/link/rx"]) == stats.bytes_received
    assert sum(len(m.data) for _, m, _ in topics["/sim_demo/link/tx"]) > 0
    assert [d for _, _, d in topics["/sim_demo/log"]][0].message == session.events.recent()[0].text
    # telemetry every 500 ms of the robot's clock
    assert abs(len(topics["/sim_demo/telemetry"]) - SECONDS / 0.5) <= 2


def test_point_clouds_are_the_sessions_points(recorded):
    clouds = [d for _, _, d in recorded["topics"]["/sim_demo/points"]]
    dtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("time", "<f8"), ("sweep", "<u4")])
    for c in clouds:
        assert c.frame_id == "sim_demo/odom" and c.point_stride == dtype.itemsize
        assert [(f.name, f.offset) for f in c.fields] == [
            (n, dtype.fields[n][1]) for n in dtype.names
        ]
    rows = np.concatenate([np.frombuffer(c.data, dtype) for c in clouds])
    mine = recorded["session"].points.snapshot()
    np.testing.assert_array_equal(np.stack([rows["x"], rows["y"], rows["z"]], 1), mine.xyz)
    np.testing.assert_array_equal(rows["time"], mine.t)
    np.testing.assert_array_equal(rows["sweep"], mine.sweep)


def test_frame_tree_carries_the_live_mirror_angle(recorded):
    session = recorded["session"]
    mount = session.mount
    alphas = []
    for _, _, d in recorded["topics"]["/sim_demo/tf"]:
        chain = [(t.parent_frame_id, t.child_frame_id) for t in d.transforms]
        assert chain == [("sim_demo/odom", "sim_demo/base"), ("sim_demo/base", "sim_demo/lidar"),
                         ("sim_demo/lidar", "sim_demo/mirror")]
        lidar, mirror = d.transforms[1], d.transforms[2]
        assert (lidar.translation.x, lidar.translation.z) == pytest.approx((mount.x, mount.height))
        assert mirror.translation.x == pytest.approx(-mount.mirror_offset)
        q = mirror.rotation
        assert q.x == q.z == 0 and q.y ** 2 + q.w ** 2 == pytest.approx(1)
        alphas.append(2 * math.atan2(q.y, q.w))
    # the mirror tilts through its sweep (sim: tens of degrees), not a constant
    assert math.degrees(max(alphas) - min(alphas)) > 10
    # the last odom → base is the session's pose
    last = recorded["topics"]["/sim_demo/tf"][-1][2].transforms[0]
    assert (last.translation.x, last.translation.y) == pytest.approx(
        session.snapshot(points=False).pose[:2], abs=1e-6
    )


def test_scene_has_the_obstacles_and_corridor_in_the_windows_colours(recorded):
    session = recorded["session"]
    final = session.snapshot(points=False).perception
    scene = recorded["topics"]["/sim_demo/obstacles"][-1][2]
    by_id = {e.id: e for e in scene.entities}
    assert len(by_id["obstacles"].cubes) == len(final.obstacles) > 0
    reds = [c for c in by_id["obstacles"].cubes if c.color.g < 0.3]
    assert len(reds) == sum(o.in_corridor for o in final.obstacles)
    (loop,) = by_id["corridor"].lines
    assert len(loop.points) == len(final.corridor.polygon) and loop.color.g > 0.9


def test_laser_scan_bins_the_planar_rotation(recorded):
    scans = [d for _, _, d in recorded["topics"]["/sim_demo/scan"]]
    s = scans[-1]
    ranges = np.array(s.ranges)
    assert s.frame_id == "sim_demo/lidar" and len(ranges) == 360
    finite = ranges[np.isfinite(ranges)]
    assert len(finite) > 100 and (finite > 0).all() and (finite < 12).all()


def test_telemetry_mode_config_are_json_with_their_fields(recorded):
    topics = recorded["topics"]
    telemetry = topics["/sim_demo/telemetry"][-1][2]
    assert telemetry["uptime_ms"] > 10_000 and set(telemetry) >= {"battery_mv", "state"}
    assert topics["/sim_demo/mode"][0][2]["mode"] == "IDLE"
    config = topics["/sim_demo/config"][-1][2]
    applied = recorded["session"].config_state()
    assert config["config_id"] == applied.applied_id
    assert config["config"] == {
        n: int(getattr(applied.applied, n)) for n in applied.applied.FIELD_NAMES
    }


def test_replay_of_mcap_is_replay_of_mscap(recorded, tmp_path):
    # the same seeded run captured as MSCAP: the simulation is deterministic
    mscap = tmp_path / "run.mscap"
    run_session("sim://demo", record=mscap, seconds=SECONDS, seed=SEED, speed="max")
    a, va = run_session(f"replay://{recorded['path']}", speed="max")
    b, vb = run_session(f"replay://{mscap}", speed="max")
    live = recorded["session"]
    sa, sb, sl = a.stats(), b.stats(), live.stats()
    for key in ("frames", "samples", "points", "slices", "sweeps", "planar_scans", "frames_lost"):
        assert getattr(sa, key) == getattr(sb, key) == getattr(sl, key), key
    pa, pb = a.points.snapshot(), b.points.snapshot()
    np.testing.assert_array_equal(pa.xyz, pb.xyz)
    np.testing.assert_array_equal(pa.xyz, live.points.snapshot().xyz)
    np.testing.assert_allclose(pa.t, pb.t, rtol=0, atol=1e-9)   # MCAP keeps nanoseconds
    assert va == vb and len(va) > 50
    assert a.link.mount == live.mount  # the rig came from the recording's metadata


def test_command_line_record_and_ply(tmp_path):
    from plyfile import PlyData

    rec, ply, report = tmp_path / "cli.mcap", tmp_path / "pts.ply", tmp_path / "r.json"
    assert (
        main(
            [
                "--headless",
                "--link",
                "sim://demo",
                "--duration",
                "4",
                "--speed",
                "max",
                "--seed",
                "5",
                "--record",
                str(rec),
                "--points",
                str(ply),
                "--report",
                str(report),
            ]
        )
        == 0
    )
    data = PlyData.read(str(ply))
    assert data.text is False and data.byte_order == "<"
    vertex = data["vertex"]
    assert [p.name for p in vertex.properties] == ["x", "y", "z", "t", "sweep"]
    assert json.loads(report.read_text())["points_kept"] == vertex.count > 100
    clouds = [d for _, _, d in read_all(rec)["/sim_demo/points"]]
    dtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("time", "<f8"), ("sweep", "<u4")])
    rows = np.concatenate([np.frombuffer(c.data, dtype) for c in clouds])
    for a, b in (("x", "x"), ("y", "y"), ("z", "z"), ("t", "time"), ("sweep", "sweep")):
        np.testing.assert_array_equal(vertex[a], rows[b])
    # and it replays from the command line
    assert (
        main(["--headless", "--link", f"replay://{rec}", "--speed", "max", "--report", str(report)])
        == 0
    )
    assert json.loads(report.read_text())["points_kept"] == vertex.count


@pytest.mark.parametrize("argv,what", [
    (["--record", "{d}/x.mscap"], "must end in .mcap"),
    (["--record", "{d}/x.mcap", "--capture", "{d}/c.bin"], "choose one"),
    (["--record", "/no/such/dir/x.mcap"], "no such directory"),
    (["--foxglove", "host:notaport"], "[HOST:]PORT"),
    (["--foxglove", "70000"], "out of range"),
])
def test_bad_recording_flags_exit_2(argv, what, tmp_path, capsys):
    argv = [a.replace("{d}", str(tmp_path)) for a in argv]
    with pytest.raises(SystemExit) as exit_:
        main(["--headless", "--link", "sim://demo", "--duration", "1", *argv])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert what in err and err.count("\n") == 1


def test_replay_picks_a_robot_in_a_fleet_recording(tmp_path):
    from backend.mcap_recorder import Publisher

    path = tmp_path / "fleet.mcap"
    publisher = Publisher(record=path)
    sessions = [
        RobotSession(open_link("sim://demo", seed=s, speed="max"), name=f"r{s}") for s in (1, 2)
    ]
    for s in sessions:
        publisher.attach(s)
        s.link.stop_at = 2.0
        s.start()
    for s in sessions:
        assert s.link.wait(30)
        s.stop()
    publisher.close()
    with pytest.raises(Exception, match="holds 2 robots"):
        open_link(f"replay://{path}")
    for s in sessions:
        again, _ = run_session(f"replay://{path}?robot={s.name}", speed="max")
        assert again.stats().frames == s.stats().frames > 50
        np.testing.assert_array_equal(again.points.snapshot().xyz, s.points.snapshot().xyz)
