"""The fleet on Zenoh (backend/fleet): the point encoding, the fleet file, command checks, and
gateway processes on localhost seen by a terminal's FleetClient — data, liveliness (a killed
gateway's robots lost within 1 s, the others going on, back after a restart), e-stop all,
SIGTERM, and Zenoh's authentication / access control refusing an unauthorised command."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from backend.fleet import codec, keys
from backend.fleet.config import FleetConfig, FleetConfigError
from backend.links import LinkError, LinkState
from backend.points import PointSet

zenoh = pytest.importorskip("zenoh")
from backend.fleet.client import FleetClient, parse_uri  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "docs" / "fleet"
START_S = 60.0  # a gateway process imports NumPy, the backend and Zenoh: generous
LOST_WITHIN_S = 1.0  # the figure, measured from the kill


# -- encoding ------------------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 3000),
    extent=st.floats(0.01, 200.0),
    span=st.floats(0.0, 60.0),
)
def test_points_round_trip_within_the_documented_resolution(seed, n, extent, span):
    rng = np.random.default_rng(seed)
    centre = rng.uniform(-1000, 1000, 3)
    xyz = (centre + rng.uniform(-extent / 2, extent / 2, (n, 3))).astype(np.float32)
    t = 1e4 * rng.random() + np.sort(rng.uniform(0, span, n))
    sweep = (rng.integers(0, 2**31) + np.sort(rng.integers(0, 1000, n))).astype(np.uint32)
    kind = rng.integers(0, 2, n).astype(np.uint8)
    data = codec.encode_points(PointSet(xyz, t, sweep, kind))
    assert len(data) == codec.HEADER.size + n * codec.POINT_BYTES
    back, _ = codec.decode_points(data)
    scale = codec.HEADER.unpack_from(data)[6]
    assert scale <= max(0.001, extent / 65_000 * 2) * 1.0001
    if n:
        # half a count, plus float32 rounding of coordinates up to ~1100 m
        assert np.abs(back.xyz.astype(float) - xyz).max() <= scale / 2 + 2e-4
        assert np.abs(back.t - t).max() <= 0.0005 + 1e-9
        assert np.array_equal(back.sweep, sweep) and np.array_equal(back.kind, kind)


def test_points_refuses_damaged_payloads():
    n = 5
    data = codec.encode_points(
        PointSet(
            np.zeros((n, 3), np.float32),
            np.arange(n, dtype=float),
            np.zeros(n, np.uint32),
            np.zeros(n, np.uint8),
        )
    )
    for bad in (data[:-1], data[:10], b"XXXX" + data[4:], data + b"\0"):
        with pytest.raises(codec.CodecError):
            codec.decode_points(bad)


def test_points_drop_non_finite_and_keep_the_newest_65_s():
    t = np.array([0.0, 10.0, 80.0, 100.0])
    xyz = np.array([[0, 0, 0], [np.nan, 0, 0], [1, 1, 1], [2, 2, 2]], np.float32)
    back, _ = codec.decode_points(
        codec.encode_points(PointSet(xyz, t, np.zeros(4, np.uint32), np.zeros(4, np.uint8)))
    )
    assert back.t.tolist() == pytest.approx([80.0, 100.0])


@pytest.mark.parametrize(
    "command,document,problem",
    [
        ("manual_setpoint", b'{"speed_mm_s": 1e9, "turn_mrad_s": 0}', "outside"),
        ("manual_setpoint", b'{"speed_mm_s": "fast", "turn_mrad_s": 0}', "number"),
        ("manual_setpoint", b'{"speed_mm_s": NaN, "turn_mrad_s": 0}', "number"),
        ("set_config", b'{"config": {"beta_min_cdeg": 1}}', "fields"),
        ("set_speed_cap", b'{"max_speed_mm_s": 0}', "outside"),
        ("estop", b"[1]", "object"),
        ("estop", b"\xff", "JSON"),
        ("estop", b'{"reason": 5}', "text"),
        ("self_destruct", b"{}", "unknown"),
    ],
)
def test_bad_commands_are_refused_in_one_line(command, document, problem):
    with pytest.raises(codec.CodecError, match=problem) as info:
        codec.parse_command(command, document)
    assert "\n" not in str(info.value)


def test_good_commands_parse():
    assert (
        codec.parse_command("manual_setpoint", b'{"speed_mm_s": 120, "turn_mrad_s": -300}')[
            "speed_mm_s"
        ]
        == 120
    )
    assert codec.parse_command("estop", b"")["terminal"] == "a terminal"


# -- names, keys, the fleet file ------------------------------------------------------------


@pytest.mark.parametrize("name", ["", "a/b", "*", "r**", "$x", "a b", "-x", "x" * 65, "é"])
def test_names_that_are_not_one_safe_key_chunk_are_refused(name):
    with pytest.raises(keys.KeyNameError):
        keys.check_name(name)


def test_liveliness_and_command_keys_parse_back():
    assert keys.parse_liveliness("f", keys.robot_alive("f", "r-1")) == ("robot", "r-1")
    assert keys.parse_liveliness("f", keys.gateway_alive("f", "gw")) == ("gateway", "gw")
    assert keys.parse_liveliness("g", keys.robot_alive("f", "r")) is None
    assert keys.parse_command("f", keys.command_key("f", "r", "estop")) == ("r", "estop")
    assert keys.parse_command("f", keys.estop_all_key("f")) == ("*", "estop")
    assert zenoh.KeyExpr(keys.commands_of_fleet("f")).intersects(
        zenoh.KeyExpr(keys.estop_all_key("f"))
    )


@pytest.mark.parametrize(
    "text,problem",
    [
        ('fleet = "f"\n', "no \\[\\[robot\\]\\]"),
        ('fleet = "a/b"\n[[robot]]\nname="r"\nlink="sim://demo"\n', "bad fleet name"),
        (
            'fleet = "f"\nspeed = 3\n[[robot]]\nname="r"\nlink="sim://demo"\n',
            "unknown field 'speed'",
        ),
        (
            'fleet = "f"\n[[robot]]\nname="r"\nlink="sim://demo"\n[[robot]]\nname="r"\nlink="sim://demo"\n',
            "twice",
        ),
        ('fleet = "f"\n[[robot]]\nname="_r"\nlink="sim://demo"\n', "starting with a letter"),
        ('fleet = "f"\n[[robot]]\nname="r"\nlink="demo"\n', "link URI"),
        ('fleet = "f"\npublish_hz = 0\n[[robot]]\nname="r"\nlink="sim://demo"\n', "publish_hz"),
        (
            'fleet = "f"\nlisten = "tcp/0.0.0.0:1"\n[[robot]]\nname="r"\nlink="sim://demo"\n',
            "listen",
        ),
        ('fleet = "f"\n[[robot]]\nname="r"\nlink="sim://demo"\nprofile="nope.toml"\n', "nope.toml"),
        ("fleet = \n", "not TOML"),
        (
            'fleet = "f"\nperception_idle_period_s = 0\n[[robot]]\nname="r"\nlink="sim://demo"\n',
            "idle",
        ),
    ],
)
def test_fleet_file_problems_are_one_line(tmp_path, text, problem):
    path = tmp_path / "fleet.toml"
    path.write_text(text)
    with pytest.raises(FleetConfigError, match=problem) as info:
        FleetConfig.load(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_the_documented_fleet_file_binds_localhost():
    config = FleetConfig.load(EXAMPLES / "fleet.toml")
    assert config.listen == ("tcp/127.0.0.1:7447",) and [r.name for r in config.robots] == [
        "rover-1",
        "rover-2",
    ]
    bare = FleetConfig.from_dict({"fleet": "f", "robot": [{"name": "r", "link": "sim://demo"}]})
    assert bare.listen == ("tcp/127.0.0.1:7447",)


def test_fleet_uris():
    u = parse_uri("zenoh://127.0.0.1:1,127.0.0.1:2/f/r?config=x.json5")
    assert u.endpoints == ("tcp/127.0.0.1:1", "tcp/127.0.0.1:2") and (
        u.fleet,
        u.robot,
        u.config,
    ) == ("f", "r", "x.json5")
    assert parse_uri("zenoh+tls://h:7447/f").endpoints == ("tls/h:7447",)
    for bad in (
        "zenoh:///f",
        "zenoh://h/f",
        "zenoh://h:1",
        "zenoh://h:1/f/r/x",
        "zenoh://h:1/f?user=x",
        "sim://demo",
    ):
        with pytest.raises(LinkError):
            parse_uri(bad)


def test_the_gateway_command_line_refuses_a_bad_fleet_file_in_one_line(tmp_path):
    path = tmp_path / "f.toml"
    path.write_text('fleet = "f"\n')
    run = subprocess.run(
        [sys.executable, "-m", "backend.fleet.gateway", str(path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=START_S,
    )
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "no [[robot]]" in run.stderr


# -- processes on localhost -------------------------------------------------------------------


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class GatewayProcess:
    def __init__(
        self,
        directory: Path,
        name: str,
        robots: list[str],
        port: int,
        zenoh_config: Path | None = None,
        protocol: str = "tcp/127.0.0.1",
        link_options: str = "",
        key_store: Path | None = None,
    ):
        self.path = directory / f"{name}.toml"
        lines = [
            'fleet = "t"',
            f'gateway = "{name}"',
            f'listen = ["{protocol}:{port}"]',
            "publish_hz = 10",
        ]
        if zenoh_config is not None:
            lines.append(f'zenoh_config = "{zenoh_config}"')
        for i, robot in enumerate(robots):
            link = f"sim://demo?seed={i + 1}{link_options}"
            lines += ["[[robot]]", f'name = "{robot}"', f'link = "{link}"']
            if key_store is not None:
                lines.append(f'key = "{key_store}"')
        self.path.write_text("\n".join(lines) + "\n")
        self.log = directory / f"{name}.log"
        self.port = port
        self.start()

    def start(self) -> None:
        self.stderr = open(self.log, "ab")
        self.process = subprocess.Popen(
            [sys.executable, "-m", "backend.fleet.gateway", str(self.path)],
            cwd=ROOT,
            stderr=self.stderr,
            stdout=subprocess.DEVNULL,
        )

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(10)
        self.stderr.close()


@pytest.fixture
def gateways(tmp_path):
    started: list[GatewayProcess] = []

    def start(*args, **kwargs) -> GatewayProcess:
        gateway = GatewayProcess(tmp_path, *args, **kwargs)
        started.append(gateway)
        return gateway

    yield start
    for gateway in started:
        gateway.stop()


def wait_until(predicate, timeout: float, period: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period)
    return predicate()


def test_two_gateways_a_terminal_a_killed_gateway_and_its_return(gateways):
    a = gateways("gw-a", ["r1", "r2"], free_port())
    b = gateways("gw-b", ["r3"], free_port())
    uri = f"zenoh://127.0.0.1:{a.port},127.0.0.1:{b.port}/t"
    with FleetClient(uri) as client:
        up = {"gw-a": True, "gw-b": True}
        assert client.wait_for(
            lambda c: c.robots() == ["r1", "r2", "r3"] and c.gateways == up, START_S
        ), (client.alive, client.gateways)
        sessions = {s.name: s for s in (client.connect(u) for u in client.robot_uris())}
        assert sorted(sessions) == ["r1", "r2", "r3"]
        # every robot's data arrives: points, planar scan, perception, state (config applied)
        for name, session in sessions.items():
            assert wait_until(
                lambda s=session: all(
                    s.received[t] > 0 for t in ("points", "planar", "perception", "state")
                ),
                20.0,
            ), (name, session.received)
            snap = session.snapshot()
            assert snap.link_state is LinkState.CONNECTED and len(snap.points) > 0
            assert (
                snap.config.applied is not None
                and snap.perception is not None
                and snap.planar is not None
            )
            assert session.profile.name.startswith("sim")
        # kill gateway A: its robots are lost within 1 s, r3 goes on
        r3_points = sessions["r3"].received["points"]
        killed = time.monotonic()
        a.process.kill()
        assert wait_until(
            lambda: all(sessions[n].link_state is LinkState.LOST for n in ("r1", "r2")), 5.0
        )
        lost_after = time.monotonic() - killed
        print(f"robots of the killed gateway lost after {lost_after:.3f} s")  # shown with -s
        assert lost_after <= LOST_WITHIN_S, f"lost after {lost_after:.2f} s"
        # the reason follows the gateway's own token, which may go a moment after its robots'
        assert wait_until(
            lambda: "gateway gw-a is gone" in sessions["r1"].snapshot(points=False).link_detail, 5.0
        ), sessions["r1"].snapshot(points=False).link_detail
        assert sessions["r3"].link_state is LinkState.CONNECTED
        assert wait_until(lambda: sessions["r3"].received["points"] > r3_points + 3, 5.0)
        # a command to a lost robot is an error event, not silently dropped
        sessions["r1"].arbiter.engage_auto(0.0)
        assert any("not sent" in e.text for e in sessions["r1"].events.recent("error"))
        # restart A: r1, r2 come back and their data flows again
        a.process.wait(10)
        a.stderr.close()
        a.start()
        assert wait_until(
            lambda: all(sessions[n].link_state is LinkState.CONNECTED for n in ("r1", "r2")),
            START_S,
        )
        before = {n: sessions[n].received["points"] for n in ("r1", "r2")}
        assert wait_until(
            lambda: all(sessions[n].received["points"] > before[n] for n in before), 20.0
        )
        # e-stop all reaches every robot on both gateways
        client.estop_all("test: e-stop all")
        assert wait_until(
            lambda: all(s.snapshot(points=False).mode.name == "ESTOP" for s in sessions.values()),
            10.0,
        )
        # SIGTERM: a clean exit, logged on stderr
        b.process.send_signal(signal.SIGTERM)
        assert b.process.wait(20) == 0
        assert "closed: 1 robots stopped and disconnected" in b.log.read_text()
        assert wait_until(lambda: sessions["r3"].link_state is LinkState.LOST, 5.0)


def test_only_authorised_terminals_command(gateways, tmp_path):
    """The documented gateway config (user/password + access control): the operator's e-stop
    is carried out, a logged-in viewer's is refused by Zenoh, a stranger cannot even log in."""
    users = tmp_path / "users.txt"
    users.write_text("operator:op-pass\nviewer:view-pass\n")
    config = tmp_path / "zenoh-gateway.json5"
    config.write_text(
        (EXAMPLES / "zenoh-gateway.json5")
        .read_text()
        .replace("/etc/mirrorscan/fleet-users.txt", str(users))
    )
    port = free_port()
    gateways("gw-acl", ["r1", "r2"], port, zenoh_config=config)

    def terminal(user: str | None, password: str | None) -> FleetClient:
        path = tmp_path / f"terminal-{user}.json5"
        auth = (
            f'transport: {{ auth: {{ usrpwd: {{ user: "{user}", password: "{password}" }} }} }},'
            if user
            else ""
        )
        path.write_text(
            f'{{ mode: "peer", scouting: {{ multicast: {{ enabled: false }} }}, {auth} }}'
        )
        return FleetClient(
            f"zenoh://127.0.0.1:{port}/t?config={path}", terminal=f"{user}'s terminal"
        )

    with (
        terminal("operator", "op-pass") as operator,
        terminal("viewer", "view-pass") as viewer,
        terminal("viewer", "wrong") as stranger,
    ):
        assert operator.wait_for(lambda c: c.robots() == ["r1", "r2"], START_S)
        assert viewer.wait_for(lambda c: c.robots() == ["r1", "r2"], 10.0)
        watched = {
            name: operator.connect(f"zenoh://127.0.0.1:{port}/t/{name}") for name in ("r1", "r2")
        }
        seen = viewer.connect(f"zenoh://127.0.0.1:{port}/t/r1")
        assert wait_until(lambda: seen.received["state"] > 0 and seen.received["points"] > 0, 20.0)
        # the viewer watches but may not command: its e-stop never reaches the gateway
        viewer.command("r1", "estop", reason="viewer")
        viewer.estop_all("viewer, all")
        time.sleep(1.0)
        assert watched["r1"].snapshot(points=False).mode.name == "IDLE"
        # the operator may
        watched["r2"].arbiter.estop(0.0, reason="operator")
        assert wait_until(lambda: watched["r2"].snapshot(points=False).mode.name == "ESTOP", 10.0)
        assert watched["r1"].snapshot(points=False).mode.name == "IDLE"
        assert "estop from operator's terminal" in (tmp_path / "gw-acl.log").read_text()
        assert "viewer" not in (tmp_path / "gw-acl.log").read_text()
        # a wrong password: no session with the gateway at all
        assert not stranger.wait_for(lambda c: c.robots(), 1.0)


def test_a_fleet_uri_in_the_terminal_command_line_is_checked_without_the_fleet():
    from app.main import link_problem, parse_args
    from app.options import link_choice

    assert link_problem(link_choice(parse_args(["--link", "zenoh://127.0.0.1:1/f"]))) is None
    assert "endpoints" in link_problem(link_choice(parse_args(["--link", "zenoh://nohost/f"])))


def _certificates(directory: Path) -> None:
    """A throw-away CA and a certificate for localhost signed by it (pyca cryptography)."""
    import datetime

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    now = datetime.datetime.now(datetime.UTC)

    def build(subject, issuer, public_key, signer, ca: bool, san=None):
        b = (
            x509.CertificateBuilder()
            .subject_name(subject)
            .issuer_name(issuer)
            .public_key(public_key)
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(hours=1))
            .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True)
        )
        if san:
            b = b.add_extension(x509.SubjectAlternativeName(san), critical=False)
        return b.sign(signer, hashes.SHA256())

    ca_key, key = ec.generate_private_key(ec.SECP256R1()), ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "fleet test CA")])
    ca = build(ca_name, ca_name, ca_key.public_key(), ca_key, True)
    cert = build(
        x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "localhost")]),
        ca_name,
        key.public_key(),
        ca_key,
        False,
        [x509.DNSName("localhost")],
    )
    pem = serialization.Encoding.PEM
    (directory / "ca.pem").write_bytes(ca.public_bytes(pem))
    (directory / "gw.pem").write_bytes(cert.public_bytes(pem))
    (directory / "gw.key").write_bytes(
        key.private_bytes(pem, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    )


def test_tls_endpoints_with_the_fleet_ca(gateways, tmp_path):
    """zenoh+tls://: the terminal that trusts the fleet's CA sees the robot and can stop it;
    one that does not (the system's roots only) gets no session."""
    _certificates(tmp_path)
    config = tmp_path / "zenoh-gw-tls.json5"
    config.write_text(
        f'{{ transport: {{ link: {{ tls: {{ listen_certificate: "{tmp_path / "gw.pem"}", '
        f'listen_private_key: "{tmp_path / "gw.key"}" }} }} }} }}'
    )
    port = free_port()
    gateways("gw-tls", ["r1"], port, zenoh_config=config, protocol="tls/localhost")
    trusting = tmp_path / "terminal-tls.json5"
    ca = tmp_path / "ca.pem"
    trusting.write_text(f'{{ transport: {{ link: {{ tls: {{ root_ca_certificate: "{ca}" }} }} }}}}')
    with (
        FleetClient(f"zenoh+tls://localhost:{port}/t?config={trusting}") as client,
        FleetClient(f"zenoh+tls://localhost:{port}/t") as stranger,
    ):
        assert client.wait_for(lambda c: c.robots() == ["r1"], START_S)
        session = client.connect(client.robot_uris()[0])
        assert wait_until(lambda: session.received["points"] > 0, 20.0)
        session.arbiter.estop(0.0, reason="over TLS")
        assert wait_until(lambda: session.snapshot(points=False).mode.name == "ESTOP", 10.0)
        assert not stranger.robots() and not list(stranger.zenoh.info.peers_zid())


def test_a_keyed_fleet_robot_gets_the_key_store_and_is_never_served_unsecured(tmp_path):
    """`key = FILE` names a key store (as `mirrorscan pair` writes it); a store without the
    robot's key means the gateway does not serve that robot rather than serve it unsecured."""
    from backend.fleet.gateway import FleetGateway
    from backend.gateway import Gateway
    from backend.keystore import KeyStore

    store = tmp_path / "link-keys.json"
    KeyStore(store).store("other-robot", bytes(range(32)))
    path = tmp_path / "fleet.toml"
    path.write_text('fleet = "f"\nlisten = ["tcp/127.0.0.1:0"]\n'
                    f'[[robot]]\nname = "r"\nlink = "sim://demo"\nkey = "{store}"\n')
    seen = []

    class Recording(Gateway):
        def connect(self, uri, **options):
            seen.append(options)
            return super().connect(uri, **options)

    fleet = FleetGateway(FleetConfig.load(path), Recording())
    try:
        assert "r" not in fleet.served and "r" in fleet._waiting
        assert isinstance(seen[0]["keys"], KeyStore) and seen[0]["keys"].path == store
        assert seen[0]["refuse_unsecured"] is True
    finally:
        fleet.close()


@pytest.mark.parametrize("right_key", [True, False])
def test_a_keyed_sim_robot_through_a_gateway_process(gateways, tmp_path, right_key):
    """docs/security.md, docs/fleet.md: a keyed sim robot, served by a `mirrorscan-gateway`
    process with its key store, seen by a FleetClient terminal. With the robot's key: data
    arrives, the robot reports its link secured, a DRIVE from the terminal moves it. With
    another key in the store: the gateway's session opens nothing the robot sends, the robot
    opens none of its commands (it never moves), and the terminal's stats say why."""
    from backend.keystore import KeyStore, generate_key

    key = generate_key()
    store = tmp_path / "link-keys.json"
    KeyStore(store).store("k1", key if right_key else generate_key())
    gateway = gateways("gw-k", ["k1"], free_port(), link_options=f"&key={key.hex()}&epoch=4",
                       key_store=store)
    with FleetClient(f"zenoh://127.0.0.1:{gateway.port}/t") as client:
        assert client.wait_for(lambda c: c.robots() == ["k1"], START_S), gateway.log.read_text()
        session = client.connect(client.robot_uris()[0])
        assert wait_until(lambda: session.received["points"] > 0 and session.received["state"] > 0,
                          20.0), session.received
        stats = lambda: session.snapshot(points=False).stats  # noqa: E731
        assert wait_until(lambda: stats().link_secured, 20.0)
        if right_key:
            assert wait_until(lambda: stats().link_accepted > 10, 20.0), stats()
            assert session.arbiter.take_manual(0.0, "test drives")

            def moving():
                session.arbiter.manual_setpoint(200, 0, 0.0)
                telemetry = session.snapshot(points=False).telemetry
                return telemetry is not None and telemetry.motor_left > 0
            assert wait_until(moving, 20.0, period=0.1)
            assert wait_until(
                lambda: session.snapshot(points=False).pose[0] > 0.02, 20.0, period=0.1
            )
            assert sum(stats().link_refused.values()) == 0
        else:
            assert wait_until(lambda: stats().link_refused.get("bad_tag", 0) > 10, 20.0), stats()
            assert session.arbiter.take_manual(0.0, "test drives")
            for _ in range(20):
                session.arbiter.manual_setpoint(200, 0, 0.0)
                time.sleep(0.1)
            snap = session.snapshot(points=False)
            assert snap.stats.link_accepted == 0
            assert snap.telemetry is None  # nothing the robot said authenticated: no motor state
            assert snap.pose == (0.0, 0.0, 0.0)  # no odometry either
            assert wait_until(lambda: any("stored link key (another key?)" in e.text
                                          for e in session.events.recent("error")), 10.0)
