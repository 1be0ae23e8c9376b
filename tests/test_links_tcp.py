"""tcp:// against a local server on 127.0.0.1: bytes both ways, peer hang-up, reconnect."""
import socket

import pytest
from linksupport import CollectingSink, read_available, wait_for

from backend.links import Backoff, LinkError, LinkState, open_link


@pytest.fixture
def server():
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(2)
    srv.settimeout(3.0)
    yield srv
    srv.close()


def test_bytes_both_ways_and_reconnect(server):
    port = server.getsockname()[1]
    link = open_link(f"tcp://127.0.0.1:{port}")
    link.backoff = Backoff(first=0.02, cap=0.05)
    sink = CollectingSink()
    link.start(sink)
    try:
        conn, _ = server.accept()
        wait_for(lambda: link.state is LinkState.CONNECTED, what="connected")
        conn.sendall(b"robot says hi")
        wait_for(lambda: bytes(sink.data) == b"robot says hi", what="uplink")
        link.write(b"gateway answers")
        assert read_available(conn.fileno(), want=15) == b"gateway answers"

        conn.close()  # the robot / bridge hangs up
        wait_for(lambda: "lost" in sink.state_names(), what="LOST")
        assert "closed by the robot" in [d for s, d in sink.states if s is LinkState.LOST][0]
        conn2, _ = server.accept()
        wait_for(lambda: sink.state_names().count("connected") == 2, what="reconnected")
        conn2.sendall(b" again")
        wait_for(lambda: bytes(sink.data) == b"robot says hi again", what="uplink after reconnect")
        conn2.close()
    finally:
        link.close()
    assert sink.state_names()[-1] == "closed"


def test_refused_is_one_line_error(server):
    port = server.getsockname()[1]
    server.close()  # nothing listens there any more
    with pytest.raises(LinkError) as err:
        open_link(f"tcp://127.0.0.1:{port}").start(CollectingSink())
    assert "cannot connect to 127.0.0.1" in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("uri", ["tcp://", "tcp://host-without-port", "tcp://h:notaport"])
def test_bad_tcp_uris(uri):
    with pytest.raises(LinkError):
        open_link(uri)


class LateSink(CollectingSink):
    """Says its next tick is due only in 10 s (as a session of a silent robot says ~50 ms)."""

    def on_tick(self, t):
        super().on_tick(t)
        return t + 10.0


class WholeSecondSink(CollectingSink):
    """Says its next tick is due at a whole second 10 s on: an int is a time like a float."""

    def on_tick(self, t):
        super().on_tick(t)
        return int(t) + 10


def test_the_link_sleeps_until_the_time_on_tick_returns_whatever_its_number_type(server):
    import time

    from backend.links.base import TICK_S

    port = server.getsockname()[1]
    link = open_link(f"tcp://127.0.0.1:{port}")
    sink = WholeSecondSink()
    link.start(sink)
    conn = None
    try:
        conn, _ = server.accept()   # kept open: a closed peer makes the link reconnect
        wait_for(lambda: link.state is LinkState.CONNECTED, what="connected")
        before, t0 = len(sink.ticks), time.monotonic()
        time.sleep(0.5)
        ticks, elapsed = len(sink.ticks) - before, time.monotonic() - t0
        assert link.state is LinkState.CONNECTED
        assert ticks < elapsed / TICK_S / 10, ticks   # not ticked every TICK_S
    finally:
        link.close()
        if conn is not None:
            conn.close()


def test_a_silent_link_sleeps_until_due_and_wakes_for_writes_and_tick_requests(server):
    import time

    from backend.links.base import IDLE_WAIT_S

    port = server.getsockname()[1]
    link = open_link(f"tcp://127.0.0.1:{port}")
    sink = LateSink()
    link.start(sink)
    try:
        conn, _ = server.accept()
        wait_for(lambda: link.state is LinkState.CONNECTED, what="connected")
        before, t0 = len(sink.ticks), time.monotonic()
        time.sleep(0.5)
        ticks, elapsed = len(sink.ticks) - before, time.monotonic() - t0
        # at most one wake-up per IDLE_WAIT_S (a 5 ms read loop ticked ~100 times here)
        assert ticks <= elapsed / IDLE_WAIT_S + 2, ticks
        link.write(b"a stop")          # from this thread: the sleeping I/O thread sends it
        assert read_available(conn.fileno(), want=6) == b"a stop"
        before = len(sink.ticks)
        link.request_tick()
        wait_for(lambda: len(sink.ticks) > before, what="a tick on request")
        conn.sendall(b"data")
        wait_for(lambda: bytes(sink.data) == b"data", what="uplink while sleeping")
        conn.close()
    finally:
        link.close()
    assert sink.state_names()[-1] == "closed"
