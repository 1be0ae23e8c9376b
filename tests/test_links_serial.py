"""serial:// on real pseudo-terminals with real pyserial: bytes both ways, loss, reconnect."""

import pytest

from backend.links import Backoff, LinkError, LinkState, open_link
from backend.links.discovery import list_ports
from linksupport import CollectingSink, Pty, read_available, wait_for


@pytest.fixture
def pty(tmp_path):
    p = Pty(tmp_path / "robot-port")
    yield p
    p.close()


def _started(pty, query: str = "", backoff: Backoff | None = None):
    """A serial:// link on the pty, started with a collecting sink and connected."""
    link = open_link(f"serial://{pty.link_path}{query}")
    if backoff is not None:
        link.backoff = backoff
    sink = CollectingSink()
    link.start(sink)
    return link, sink


def test_bytes_flow_both_ways(pty):
    link, sink = _started(pty, "?baud=115200")
    try:
        wait_for(lambda: link.state is LinkState.CONNECTED, what="connected")
        payload = bytes(range(256)) * 4  # binary-clean: raw mode, no echo, no CR/LF mangling
        pty.write(payload)
        wait_for(lambda: len(sink.data) >= len(payload), what="bytes at the link")
        assert bytes(sink.data) == payload
        link.write(b"\x4d\x53 downlink \x00\xff")
        assert read_available(pty.master, want=14) == b"\x4d\x53 downlink \x00\xff"
        wait_for(lambda: len(sink.ticks) > 5, what="ticks")
    finally:
        link.close()
    assert link.state is LinkState.CLOSED


def test_a_chunk_written_at_once_reaches_the_session_in_one_call(pty):
    """The link waits for a byte, then takes what came with it: one frame, one on_bytes."""
    link, sink = _started(pty)
    try:
        wait_for(lambda: link.state is LinkState.CONNECTED, what="connected")
        for i in range(20):
            wait_for(lambda: len(sink.ticks) > 2 * i + 2, what="the link idle again")
            pty.write(bytes([i]) * 120)
            wait_for(lambda: len(sink.data) == 120 * (i + 1), what="the chunk")
        sizes = [len(c) for _, c in sink.chunks]
        assert sizes.count(120) >= 18, sizes  # nearly every chunk whole (a rare split under load)
    finally:
        link.close()


def test_port_vanishes_then_reconnects(pty):
    link, sink = _started(pty, backoff=Backoff(first=0.02, cap=0.05))
    try:
        wait_for(lambda: link.state is LinkState.CONNECTED, what="connected")
        pty.write(b"before")
        wait_for(lambda: bytes(sink.data) == b"before", what="first bytes")
        pty.vanish()
        wait_for(lambda: "lost" in sink.state_names(), what="LOST")
        lost_detail = [d for s, d in sink.states if s is LinkState.LOST][0]
        assert pty.link_path in lost_detail and "\n" not in lost_detail
        wait_for(lambda: link.state is LinkState.RECONNECTING, what="reconnecting")
        link.write(b"dropped while down")  # must not reach the new port later
        pty.open_new()
        wait_for(lambda: sink.state_names().count("connected") == 2, what="reconnected")
        assert link.reconnects == 1
        pty.write(b"after")
        wait_for(lambda: bytes(sink.data) == b"beforeafter", what="bytes after reconnect")
        link.write(b"hello again")
        assert read_available(pty.master, want=11) == b"hello again"
    finally:
        link.close()
    names = sink.state_names()
    assert names[:2] == ["connecting", "connected"]
    assert names.index("lost") < names.index("reconnecting") < len(names) - 2
    assert names[-1] == "closed"


def test_missing_port_is_one_line_error(tmp_path):
    link = open_link(f"serial://{tmp_path}/no-such-port")
    with pytest.raises(LinkError) as err:
        link.start(CollectingSink())
    assert "does not exist" in str(err.value) and "\n" not in str(err.value)
    assert not link.running


def test_a_port_in_use_is_refused(pty):
    first = open_link(f"serial://{pty.link_path}")
    first.start(CollectingSink())
    try:
        with pytest.raises(LinkError) as err:
            open_link(f"serial://{pty.link_path}").start(CollectingSink())
        assert str(err.value) == f"cannot open serial port {pty.link_path}: the port is in use by another program"
        assert first.state is LinkState.CONNECTED
    finally:
        first.close()


def test_not_a_serial_device_is_one_line_error(tmp_path):
    plain = tmp_path / "plain-file"
    plain.write_bytes(b"")
    with pytest.raises(LinkError) as err:
        open_link(f"serial://{plain}").start(CollectingSink())
    assert "cannot open serial port" in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("uri,port", [
    ("serial:///dev/ttyUSB0?baud=57600", "/dev/ttyUSB0"),
    ("serial://COM5", "COM5"),
    ("COM7", "COM7"),
    ("/dev/rfcomm0", "/dev/rfcomm0"),
    ("serial://dev/ttyACM1", "/dev/ttyACM1"),
])
def test_uri_forms(uri, port):
    link = open_link(uri)
    assert link.port == port
    assert link.baud == (57600 if "57600" in uri else 115200)


@pytest.mark.parametrize("uri", ["serial://", "serial:///dev/ttyUSB0?baud=fast", "bogus://x", "hello"])
def test_bad_uris(uri):
    with pytest.raises(LinkError) as err:
        open_link(uri)
    assert "\n" not in str(err.value)


def test_discovery_lists_sim_and_ports(monkeypatch):
    ports = list_ports()
    assert ports[0].uri == "sim://demo" and ports[0].kind == "sim"
    for p in ports[1:]:
        assert p.uri == f"serial://{p.device}" and p.device in p.description
    assert all(open_link(p.uri) for p in ports[1:])  # every listed URI parses


def test_discovery_finds_rfcomm(monkeypatch):
    import glob as glob_module

    real_glob = glob_module.glob
    monkeypatch.setattr("backend.links.discovery.glob.glob",
                        lambda pattern: ["/dev/rfcomm0"] if "rfcomm" in pattern else real_glob(pattern))
    bt = [p for p in list_ports(include_sim=False) if p.device == "/dev/rfcomm0"]
    assert len(bt) == 1 and bt[0].kind == "bluetooth" and bt[0].uri == "serial:///dev/rfcomm0"
