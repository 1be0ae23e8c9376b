"""LinkHub: many serial:// (real pyserial on ptys) and tcp:// (127.0.0.1) links on one thread."""
import socket
import threading
import time

import numpy as np
import pytest
from linksupport import CollectingSink, Pty, read_available, wait_for

from backend.gateway import Gateway
from backend.links import Backoff, LinkError, LinkState, open_link
from backend.links.hub import LinkHub


@pytest.fixture
def hub():
    h = LinkHub()
    yield h
    h.close()


def _hub_threads():
    return [t for t in threading.enumerate() if t.name == "link hub" or t.name.startswith("link ")]


def _serial_on_hub(pty, hub, sink=None):
    link = open_link(f"serial://{pty.link_path}")
    link.backoff = Backoff(first=0.02, cap=0.05)
    sink = sink or CollectingSink()
    link.start(sink, hub=hub)
    return link, sink


def test_twenty_robots_in_order_downlink_and_one_lost_port(tmp_path, hub):
    ptys = [Pty(tmp_path / f"robot-{i}") for i in range(20)]
    links = []
    try:
        links = [_serial_on_hub(p, hub) for p in ptys]
        threads_before = len(_hub_threads())
        wait_for(
            lambda: all(link.state is LinkState.CONNECTED for link, _ in links),
            what="all connected",
        )
        assert len(_hub_threads()) == threads_before == 1  # one thread for twenty links
        expected = [bytearray() for _ in ptys]

        def send_round(k):
            for i, p in enumerate(ptys):
                if p.master is None:
                    continue
                chunk = bytes([i, k & 0xFF]) * 30 + bytes(range(k % 7, 40))
                p.write(chunk)
                expected[i] += chunk

        for k in range(5):
            send_round(k)
        wait_for(
            lambda: all(
                bytes(s.data) == bytes(e) for (_, s), e in zip(links, expected, strict=False)
            ),
            what="every robot's bytes, in order",
        )
        for i, (link, _) in enumerate(links):
            link.write(b"down %02d" % i)
        for i, p in enumerate(ptys):
            assert read_available(p.master, want=7) == b"down %02d" % i

        ptys[7].vanish()  # one USB adapter unplugged
        victim, victim_sink = links[7]
        for k in range(5, 10):
            send_round(k)
        wait_for(lambda: "lost" in victim_sink.state_names(), what="LOST")
        lost_detail = [d for s, d in victim_sink.states if s is LinkState.LOST][0]
        assert "device disconnected" in lost_detail and "\n" not in lost_detail
        victim.write(b"dropped while down")
        ptys[7].open_new()
        wait_for(lambda: victim_sink.state_names()[-1] == "connected", what="reconnected")
        assert victim_sink.state_names()[-4:] == ["connected", "lost", "reconnecting", "connected"]
        assert victim.reconnects == 1
        # the write while down was dropped
        assert read_available(ptys[7].master, timeout=0.2) == b""
        expected[7] = bytearray(victim_sink.data)  # it missed what came while it was gone
        for k in range(10, 13):
            send_round(k)
        wait_for(
            lambda: all(
                bytes(s.data) == bytes(e) for (_, s), e in zip(links, expected, strict=False)
            ),
            what="every robot's bytes after the loss",
        )
        for i, (_, sink) in enumerate(links):
            if i != 7:
                assert sink.state_names() == ["connecting", "connected"], (i, sink.state_names())
    finally:
        for link, _ in links:
            link.close()
        for p in ptys:
            p.close()
    assert all(link.state is LinkState.CLOSED for link, _ in links)
    assert hub.links == []


@pytest.mark.parametrize("period, typical_gap", [
    (0.04, (0.036, 0.06)),
    (None, (0.009, 0.02)),   # the default keeps the link contract's 10 ms ticks
])
def test_ticks_come_at_the_configured_period(tmp_path, period, typical_gap):
    pty = Pty(tmp_path / "robot")
    hub = LinkHub() if period is None else LinkHub(tick_period_s=period)
    try:
        link, sink = _serial_on_hub(pty, hub)
        wait_for(lambda: len(sink.ticks) >= 20, what="ticks")
        gaps = sorted(b - a for a, b in zip(sink.ticks, sink.ticks[1:], strict=False))
        # on a fixed schedule: the typical gap is the period (a late tick is followed by a
        # shorter gap that catches up, never by a burst)
        lo, hi = typical_gap
        assert lo < gaps[len(gaps) // 2] < hi, gaps
        link.close()
    finally:
        hub.close()
        pty.close()


def test_stop_at_ends_the_link_by_itself(tmp_path, hub):
    pty = Pty(tmp_path / "robot")
    try:
        link = open_link(f"serial://{pty.link_path}")
        link.stop_at = link.clock() + 0.1
        sink = CollectingSink()
        link.start(sink, hub=hub)
        assert link.wait(3.0)
        assert not link.running
        assert sink.states[-1] == (LinkState.CLOSED, "end time reached")
        assert hub.links == []
    finally:
        pty.close()


def test_tcp_on_the_hub_loses_and_reconnects(hub):
    srv = socket.socket()
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # the robot reads slowly
    srv.bind(("127.0.0.1", 0))
    srv.listen(2)
    srv.settimeout(3.0)
    link = open_link(f"tcp://127.0.0.1:{srv.getsockname()[1]}")
    link.backoff = Backoff(first=0.02, cap=0.05)
    sink = CollectingSink()
    try:
        link.start(sink, hub=hub)
        conn, _ = srv.accept()
        wait_for(lambda: link.state is LinkState.CONNECTED, what="connected")
        conn.sendall(b"robot says hi")
        wait_for(lambda: bytes(sink.data) == b"robot says hi", what="uplink")
        # 4 MiB, far more than the socket buffers hold unread: partial sends must resume in order
        big = bytes(range(256)) * 16384
        for i in range(0, len(big), 32768):
            wait_for(lambda: len(link._out) == 0, what="the write queue taken")  # never overflow it
            link.write(big[i:i + 32768])
        assert read_available(conn.fileno(), timeout=10.0, want=len(big)) == big
        conn.close()
        wait_for(lambda: "lost" in sink.state_names(), what="LOST")
        assert "closed by the robot" in [d for s, d in sink.states if s is LinkState.LOST][0]
        conn2, _ = srv.accept()  # the hub's non-blocking reconnect
        wait_for(lambda: sink.state_names().count("connected") == 2, what="reconnected")
        conn2.sendall(b" again")
        wait_for(lambda: bytes(sink.data) == b"robot says hi again", what="uplink after reconnect")
        link.write(b"and back")
        assert read_available(conn2.fileno(), want=8) == b"and back"
        conn2.close()
    finally:
        link.close()
        srv.close()


def test_tcp_refused_reconnects_retry_without_blocking_others(tmp_path, hub):
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    srv.settimeout(3.0)
    port = srv.getsockname()[1]
    pty = Pty(tmp_path / "robot")
    link = open_link(f"tcp://127.0.0.1:{port}")
    link.backoff = Backoff(first=0.01, cap=0.02)
    sink = CollectingSink()
    try:
        serial_link, serial_sink = _serial_on_hub(pty, hub)
        link.start(sink, hub=hub)
        conn, _ = srv.accept()
        wait_for(lambda: link.state is LinkState.CONNECTED, what="connected")
        srv.close()  # nobody listens any more: every attempt is refused
        conn.close()
        wait_for(lambda: link.state is LinkState.RECONNECTING, what="reconnecting")
        time.sleep(0.1)  # several refused attempts
        assert "refused" in link.detail.lower()
        pty.write(b"still flowing")
        wait_for(
            lambda: bytes(serial_sink.data) == b"still flowing", what="the other robot's bytes"
        )
        serial_link.close()
    finally:
        link.close()
        pty.close()


def test_a_sink_that_raises_takes_down_only_its_link(tmp_path, hub, capsys):
    class Broken(CollectingSink):
        def on_bytes(self, data, t):
            raise ValueError("bug in a session")

    bad_pty, good_pty = Pty(tmp_path / "bad"), Pty(tmp_path / "good")
    try:
        bad, bad_sink = _serial_on_hub(bad_pty, hub, Broken())
        good, good_sink = _serial_on_hub(good_pty, hub)
        bad_pty.write(b"x")
        wait_for(lambda: bad.state is LinkState.CLOSED, what="the broken link closed")
        assert "link thread failed: ValueError: bug in a session" in bad.detail
        good_pty.write(b"fine")
        wait_for(lambda: bytes(good_sink.data) == b"fine", what="the other link still served")
        assert hub.running
        good.close()
        bad.close()
    finally:
        bad_pty.close()
        good_pty.close()


def test_closing_the_hub_closes_everything_and_leaks_no_thread(tmp_path):
    before = set(threading.enumerate())
    ptys = [Pty(tmp_path / f"robot-{i}") for i in range(3)]
    hub = LinkHub()
    links = [_serial_on_hub(p, hub) for p in ptys]
    wait_for(lambda: all(link.state is LinkState.CONNECTED for link, _ in links), what="connected")
    hub.close()
    assert not hub.running
    assert all(link.state is LinkState.CLOSED and link._handle is None for link, _ in links)
    assert set(threading.enumerate()) - before == set()
    with pytest.raises(LinkError, match="hub is closed"):
        _serial_on_hub(ptys[0], hub)
    for link, _ in links:
        link.close()  # still fine after the hub went
    for p in ptys:
        p.close()


def test_links_without_hub_support_say_so_in_one_line(hub):
    link = open_link("sim://demo")
    with pytest.raises(LinkError, match="own thread"):
        link.start(CollectingSink(), hub=hub)


def test_gateway_runs_stream_links_on_its_hub_and_others_on_their_own(tmp_path):
    pty = Pty(tmp_path / "robot")
    before = set(threading.enumerate())
    gateway = Gateway(hub=LinkHub(tick_period_s=0.02), perception_period_s=1.0)
    try:
        serial_robot = gateway.connect(f"serial://{pty.link_path}")
        sim_robot = gateway.connect("sim://demo?speed=max")
        assert serial_robot.perception_period_s == 1.0
        wait_for(lambda: serial_robot.link.state is LinkState.CONNECTED, what="connected")
        names = sorted(t.name for t in set(threading.enumerate()) - before)
        assert names == ["link hub", "link sim://demo?speed=max"]
        assert read_available(pty.master, want=1)  # the session's heartbeat came through the hub
        wait_for(lambda: sim_robot.stats().frames > 0, what="sim frames")
    finally:
        gateway.close()
        pty.close()
    assert set(threading.enumerate()) - before == set()


class _HandLink:
    """Just enough of a Link for a session driven by hand on a simulated clock."""

    uri = "test://hand"
    mount = None
    hub_capable = False

    def write(self, data):
        pass

    def clock(self):
        return 0.0


@pytest.mark.parametrize("period, expected", [(None, 30), (1.0, 3)])
def test_perception_period_sets_the_floor_rate(period, expected):
    from backend.session import RobotSession

    options = {} if period is None else {"perception_period_s": period}
    session = RobotSession(_HandLink(), **options)
    runs = []
    original = session.update_perception
    session.update_perception = lambda t: runs.append(t) or original(t)
    for k in range(1, 301):  # 3 s of link clock in 10 ms ticks, no data
        session.on_tick(k * 0.01)
    assert abs(len(runs) - expected) <= 1, runs


class DueSink(CollectingSink):
    """A sink whose on_tick says when it next has something due (as RobotSession's does)."""

    def __init__(self, period):
        super().__init__()
        self.period = period
        self.threads = set()

    def on_tick(self, t):
        super().on_tick(t)
        self.threads.add(threading.current_thread().name)
        return t + self.period


def test_hub_ticks_a_sink_when_it_says_and_request_tick_brings_it_forward(tmp_path):
    hub = LinkHub(tick_period_s=0.01)
    ptys = [Pty(tmp_path / f"r{i}") for i in range(3)]
    try:
        sinks = [DueSink(0.08), DueSink(0.03), DueSink(30.0)]
        links = [_serial_on_hub(pty, hub, sink)[0] for pty, sink in zip(ptys, sinks, strict=False)]
        wait_for(lambda: len(sinks[0].ticks) >= 6, what="six ticks of the 80 ms sink")
        for sink in sinks[:2]:
            gaps = np.diff(sink.ticks)
            assert gaps.min() >= sink.period - 1e-6   # never before the time the sink asked for
        assert len(sinks[1].ticks) > len(sinks[0].ticks)  # the 30 ms sink more often, in order
        assert sinks[0].threads == {"link hub"}
        far = len(sinks[2].ticks)
        assert far <= 2                                  # asked for 30 s: not ticked every period
        hub.request_tick(links[2])
        wait_for(lambda: len(sinks[2].ticks) > far, what="the requested tick")
    finally:
        hub.close()
        for pty in ptys:
            pty.close()


def test_when_idle_jobs_run_on_the_hub_thread_after_the_bytes_that_are_ready(tmp_path):
    hub = LinkHub()
    pty = Pty(tmp_path / "r")
    try:
        link, sink = _serial_on_hub(pty, hub)
        wait_for(lambda: link.state is LinkState.CONNECTED, what="connected")
        ran = []

        def job():
            ran.append((threading.current_thread().name, bytes(sink.data)))

        def on_bytes(data, t, inner=sink.on_bytes):
            inner(data, t)
            if len(sink.data) == len(data):      # the first chunk queues a job …
                hub.when_idle(link, job)
        sink.on_bytes = on_bytes
        pty.write(b"first")
        wait_for(lambda: ran, what="the idle job")
        assert ran == [("link hub", b"first")]
        hub.when_idle(link, lambda: 1 / 0)       # a job that raises closes its link only
        wait_for(lambda: link.state is LinkState.CLOSED, what="closed")
        assert hub.running
    finally:
        hub.close()
        pty.close()
