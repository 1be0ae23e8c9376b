"""serial:// on real pseudo-terminals with real pyserial: bytes both ways, loss, reconnect,
an exclusive port, and the warning when a second reader steals frames."""

import array
import errno
import logging
import os
import random
import select
import shutil
import subprocess
import sys
import threading
import time

import pytest
import serial
from linksupport import CollectingSink, Pty, read_available, wait_for

from backend import protocol as p
from backend.links import Backoff, LinkError, LinkState, open_link
from backend.links.discovery import list_ports
from backend.links.serial_link import serial_port_reason
from backend.session import RobotSession

if os.name == "posix":
    import fcntl
    import termios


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
            wait_for(lambda i=i: len(sink.ticks) > 2 * i + 2, what="the link idle again")
            pty.write(bytes([i]) * 120)
            wait_for(lambda i=i: len(sink.data) == 120 * (i + 1), what="the chunk")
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
        assert (
            str(err.value)
            == f"cannot open serial port {pty.link_path}: the port is in use by another program"
        )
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


@pytest.mark.parametrize(
    "uri", ["serial://", "serial:///dev/ttyUSB0?baud=fast", "bogus://x", "hello"]
)
def test_bad_uris(uri):
    with pytest.raises(LinkError) as err:
        open_link(uri)
    assert "\n" not in str(err.value)


def test_discovery_lists_sim_and_ports(monkeypatch):
    ports = list_ports()
    assert ports[0].uri == "sim://demo" and ports[0].kind == "sim"
    for port in ports[1:]:
        assert port.uri == f"serial://{port.device}" and port.device in port.description
    assert all(open_link(port.uri) for port in ports[1:])  # every listed URI parses


def test_discovery_finds_rfcomm(monkeypatch):
    import glob as glob_module

    real_glob = glob_module.glob
    monkeypatch.setattr(
        "backend.links.discovery.glob.glob",
        lambda pattern: ["/dev/rfcomm0"] if "rfcomm" in pattern else real_glob(pattern),
    )
    bt = [p for p in list_ports(include_sim=False) if p.device == "/dev/rfcomm0"]
    assert len(bt) == 1 and bt[0].kind == "bluetooth" and bt[0].uri == "serial:///dev/rfcomm0"


# -- the port is really exclusive: TIOCEXCL besides the lock (POSIX) ----------------------------

TIOCGEXCL = 0x80045440  # Linux: read the tty's exclusive flag (termios does not name it)
linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="TIOCGEXCL is Linux's")


def _exclusive_flag(fd) -> int:
    value = array.array("i", [0])
    fcntl.ioctl(fd, TIOCGEXCL, value, True)
    return value[0]


def _open_as_nobody(device) -> str:
    """open() the device from a process with uid/gid 65534 and no groups: 'ok' or the errno.
    Non-root, that process is bound by TIOCEXCL as any other program would be."""
    code = (
        f"import os\ntry:\n    os.close(os.open({device!r}, os.O_RDWR | os.O_NOCTTY | "
        "os.O_NONBLOCK))\n"
        f"    print('ok')\nexcept OSError as e:\n    print(e.errno)"
    )
    if os.geteuid() != 0:  # we are not root: no need to drop anything
        command = [sys.executable, "-I", "-c", code]
    else:
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.skip("root, and no setpriv to open the port as a non-root user")
        drop = [setpriv, "--reuid=65534", "--regid=65534", "--clear-groups"]
        # our interpreter may sit where uid 65534 cannot reach (/root/…): any python will do
        pythons = [p for p in (sys.executable, shutil.which("python3"), "/usr/bin/python3") if p]
        runnable = [p for p in pythons if subprocess.run(drop + [p, "-I", "-c", "pass"],
                                                         capture_output=True).returncode == 0]
        if not runnable:
            pytest.skip("no python interpreter a non-root user can run")
        command = drop + [runnable[0], "-I", "-c", code]
    result = subprocess.run(command, capture_output=True, text=True, timeout=20)
    assert result.returncode == 0, result.stderr
    return result.stdout.strip()


@linux_only
def test_the_link_sets_tiocexcl_on_the_port_and_clears_it_on_close(pty):
    link, sink = _started(pty)
    wait_for(lambda: link.state is LinkState.CONNECTED, what="connected")
    assert _exclusive_flag(link._handle.fileno()) == 1
    link.close()
    fd = os.open(pty.link_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)  # the flag is the tty's
    try:
        assert _exclusive_flag(fd) == 0
    finally:
        os.close(fd)


@linux_only
def test_a_non_root_program_cannot_open_the_port_the_link_holds(pty):
    device = os.path.realpath(pty.link_path)
    os.chmod(device, 0o666)  # so only TIOCEXCL can stand in the other user's way
    assert _open_as_nobody(device) == "ok"
    link, sink = _started(pty)
    try:
        wait_for(lambda: link.state is LinkState.CONNECTED, what="connected")
        assert _open_as_nobody(device) == str(errno.EBUSY)
    finally:
        link.close()
    # cleared on close: the pty outlives our fd, and the flag would outlive it too
    assert _open_as_nobody(device) == "ok"


def test_a_port_the_kernel_refuses_as_busy_is_reported_as_in_use(monkeypatch, tmp_path):
    """What our second terminal sees without root: open() fails with EBUSY (TIOCEXCL)."""
    port = tmp_path / "ttyBUSY"
    port.write_bytes(b"")

    def busy(name, *args, **kwargs):
        raise serial.SerialException(
            errno.EBUSY, f"could not open port {name}: [Errno 16] Device or resource busy"
        )

    monkeypatch.setattr("backend.links.serial_link.serial.Serial", busy)
    with pytest.raises(LinkError) as err:
        open_link(f"serial://{port}").start(CollectingSink())
    assert (
        str(err.value) == f"cannot open serial port {port}: the port is in use by another program"
    )


@pytest.mark.parametrize(
    "exc",
    [
        serial.SerialException(
            "Could not exclusively lock port /dev/ttyUSB0: [Errno 11] Resource temporarily "
            "unavailable"
        ),
        serial.SerialException(
            errno.EBUSY, "could not open port /dev/ttyUSB0: [Errno 16] Device or resource busy"
        ),
        serial.SerialException(
            "could not open port 'COM5': PermissionError(13, 'Access is denied.', None, 5)"
        ),
    ],
)
def test_every_way_of_saying_busy_reads_the_same(exc):
    assert serial_port_reason(exc) == "the port is in use by another program"


@pytest.mark.skipif(os.name != "posix", reason="TIOCEXCL is POSIX")
def test_a_driver_refusing_tiocexcl_is_one_warning_and_the_port_still_works(
    pty, monkeypatch, caplog
):
    import backend.links.serial_link as serial_link

    real_ioctl = fcntl.ioctl

    def no_tiocexcl(fd, request, *args):
        if request == termios.TIOCEXCL:
            raise OSError(errno.ENOTTY, "Inappropriate ioctl for device")
        return real_ioctl(fd, request, *args)

    monkeypatch.setattr(serial_link.fcntl, "ioctl", no_tiocexcl)
    link, sink = _started(pty, backoff=Backoff(first=0.02, cap=0.05))
    try:
        wait_for(lambda: link.state is LinkState.CONNECTED, what="connected")
        pty.write(b"still flows")
        wait_for(lambda: bytes(sink.data) == b"still flows", what="bytes")
        pty.vanish()  # a reconnect does not repeat the warning
        pty.open_new()
        wait_for(
            lambda: link.reconnects == 1 and link.state is LinkState.CONNECTED, what="reconnected"
        )
    finally:
        link.close()
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1
    text = warnings[0].getMessage()
    assert pty.link_path in text and "TIOCEXCL" in text and "\n" not in text


# -- frames vanishing in bursts: a second reader on the port -------------------------------------

def _uplink_chunks(n_frames: int, seed: int) -> list[bytes]:
    """A robot's uplink as it leaves the UART: slices, odometry, heartbeats, in chunks of 1–3
    frames (what one read by the gateway picks up)."""
    rng = random.Random(seed)
    enc = p.Encoder()
    frames = []
    for i in range(n_frames):
        kind = i % 5
        if kind == 4:
            frames.append(enc.encode(p.Odometry(i, 10 * i, 0, 0)))
        elif kind == 3 and i % 10 == 3:
            frames.append(enc.encode(p.Heartbeat(i, 0)))
        else:
            samples = bytes(rng.randrange(256) for _ in range(3 * rng.randrange(10, 40)))
            frames.append(enc.encode(p.ScanSlice(i // 40, i % 40, 0, 0, 0, 0, samples)))
    chunks, k = [], 0
    while k < len(frames):
        take = rng.randrange(1, 4)
        chunks.append(b"".join(frames[k:k + take]))
        k += take
    return chunks


class _Feeder(threading.Thread):
    """Writes the chunks into the pty's master every `period` s, and drains what the session
    sends back."""

    def __init__(self, master, chunks, period=0.002):
        super().__init__(daemon=True)
        self.master, self.chunks, self.period = master, chunks, period
        self.done = threading.Event()

    def run(self):
        for chunk in self.chunks:
            os.write(self.master, chunk)
            ready, _, _ = select.select([self.master], [], [], self.period)
            if ready:
                os.read(self.master, 4096)
        self.done.set()


class _Thief(threading.Thread):
    """A second program on the robot's port: every `every` s it reads whatever arrives for
    `steal` s, then leaves the port alone. Its fd was opened before the terminal's."""

    def __init__(self, fd, steal=0.05, every=0.2):
        super().__init__(daemon=True)
        self.fd, self.steal, self.every = fd, steal, every
        self.stop = threading.Event()
        self.stolen = 0

    def run(self):
        while not self.stop.is_set():
            end = time.monotonic() + self.steal
            while time.monotonic() < end:
                ready, _, _ = select.select([self.fd], [], [], 0.001)
                if ready:
                    try:
                        self.stolen += len(os.read(self.fd, 4096))
                    except BlockingIOError:
                        pass
            self.stop.wait(self.every - self.steal)


def _session_on(pty):
    session = RobotSession(open_link(f"serial://{pty.link_path}"))
    session.start()
    wait_for(lambda: session.link_state is LinkState.CONNECTED, what="connected")
    return session


def _burst_warnings(session):
    return [e for e in session.events.recent("error") if "vanishing in bursts" in e.text]


def test_a_second_reader_stealing_bytes_in_bursts_raises_one_warning(pty):
    thief_fd = os.open(pty.link_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)  # before ours
    session = _session_on(pty)
    thief = _Thief(thief_fd)
    feeder = _Feeder(pty.master, _uplink_chunks(3000, seed=1))
    try:
        thief.start()
        feeder.start()
        wait_for(lambda: _burst_warnings(session), timeout=15.0, what="the burst warning")
        feeder.join(20)
    finally:
        thief.stop.set()
        thief.join(2)
        session.stop()
        os.close(thief_fd)
    warnings = _burst_warnings(session)
    assert thief.stolen > 0
    assert len(warnings) == 1  # rate-limited: once per 30 s, though the thief kept stealing
    text = warnings[0].text
    assert text.startswith("frames are vanishing in bursts (") and text.endswith(
        f"another program may be reading {pty.link_path}")
    assert "\n" not in text and warnings[0].data["missing"] >= 6
    stats = session.stats()
    assert stats.loss_bursts >= 3 and stats.frames_lost > stats.loss_bursts


@pytest.mark.parametrize("seed", [2, 3])
def test_random_single_bit_noise_does_not_cry_wolf(pty, seed):
    rng = random.Random(seed)
    chunks = _uplink_chunks(2000, seed=seed)
    noisy = []
    for chunk in chunks:  # one flipped bit in ~6 % of the chunks, anywhere in them
        if rng.random() < 0.06:
            chunk = bytearray(chunk)
            chunk[rng.randrange(len(chunk))] ^= 1 << rng.randrange(8)
        noisy.append(bytes(chunk))
    session = _session_on(pty)
    feeder = _Feeder(pty.master, noisy)
    try:
        feeder.start()
        feeder.join(30)
        wait_for(lambda: session.stats().bytes_received == sum(map(len, noisy)), what="every byte")
    finally:
        session.stop()
    stats = session.stats()
    assert stats.frames_corrupt >= 50 and stats.frames_lost >= 50  # the noise was real
    assert not _burst_warnings(session)
    assert stats.loss_bursts <= 3


@pytest.mark.parametrize("stopped_s, lost", [(3.0, False), (0.5, True)])
def test_a_write_timeout_after_a_stopped_process_is_not_a_lost_port(monkeypatch, stopped_s, lost):
    """pyserial checks its write deadline after os.write(): a process stopped inside the call
    (SIGSTOP) comes back "Write timeout" seconds late with the bytes written — not a stuck
    port, which raises at the 0.5 s deadline."""
    from backend.links import serial_link

    clock = [100.0]
    monkeypatch.setattr(serial_link.time, "monotonic", lambda: clock[0])

    class StoppedMidWrite:
        def write(self, data):
            clock[0] += stopped_s
            raise serial.SerialTimeoutException("Write timeout")

    link = open_link("serial:///dev/null-mirrorscan-test")
    if lost:
        with pytest.raises(serial.SerialTimeoutException):
            link._send(StoppedMidWrite(), b"frame")
    else:
        link._send(StoppedMidWrite(), b"frame")
