"""The backend in its own process (backend/process.py): the terminal's view of a session —
points, events, commands — across the process boundary, and what happens when either side dies."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import linksupport
import pytest

from backend import realtime
from backend.control import Mode
from backend.links import LinkError, LinkState
from backend.process import BackendGone, BackendProcess
from backend.protocol import ScanConfig


def wait_for(predicate, timeout=15.0, what="condition"):
    # a child process starts and streams in seconds
    return linksupport.wait_for(predicate, timeout, what)


@pytest.fixture
def backend():
    b = BackendProcess()
    yield b
    b.close()


def test_session_streams_points_events_and_obeys_commands(backend):
    session = backend.connect("sim://demo", start=False, speed=8)
    events = []
    session.events.subscribe(events.append)  # before start, as the terminal does: nothing missed
    session.start()
    assert backend.sessions == [session] and session.name == "sim://demo"
    snap = wait_for(
        lambda: (s := session.snapshot()).points is not None and len(s.points) > 200 and s,
        what="points from the child",
    )
    assert snap.link_state is LinkState.CONNECTED and snap.perception is not None
    assert session.link.running and session.link_state is LinkState.CONNECTED
    wait_for(
        lambda: any(e.kind == "link" and e.text.startswith("connected") for e in events),
        what="connected event",
    )
    assert session.perception.params.robot_length_m > 0 and session.mount.translation is not None

    session.arbiter.take_manual(session.link.clock())
    assert session.snapshot(points=False).mode is Mode.MANUAL
    config = ScanConfig(**{**{f: getattr(ScanConfig.DEFAULT, f) for f in ScanConfig.FIELD_NAMES},
                           "alpha_max_cdeg": 1000})
    config_id = session.set_config(config)
    wait_for(
        lambda: session.snapshot(points=False).config.applied_id == config_id, what="config applied"
    )
    assert session.snapshot(points=False).config.applied.alpha_max_cdeg == 1000


def test_errors_in_the_child_arrive_as_the_same_exceptions(backend):
    with pytest.raises(LinkError, match="bogus"):
        backend.connect("bogus://nowhere")
    with pytest.raises(AttributeError, match="no command 'fly'"):
        _ = backend.connect("sim://demo", speed=8).arbiter.fly
    with pytest.raises(ValueError, match="unknown backend request"):
        backend.call("__init__")
    assert backend.alive  # a refused request does not take the backend down


def test_a_dead_backend_is_reported_commands_are_refused_and_connect_starts_a_new_one(backend):
    session = backend.connect("sim://demo", speed=8)
    wait_for(lambda: len(session.snapshot().points) > 0, what="points")
    events = []
    session.events.subscribe(events.append)
    os.kill(backend.pid, signal.SIGKILL)

    wait_for(
        lambda: any("exited (code -9)" in e.text for e in events),
        what="the exit reported as an event",
    )
    assert session.link_state is LinkState.CLOSED and not session.link.running
    last = session.snapshot()  # the last picture, marked closed with the reason
    assert last.link_state is LinkState.CLOSED and "exited (code -9)" in last.link_detail
    assert session.arbiter.estop(session.link.clock(), reason="test") is None
    assert any(e.kind == "error" and e.text.startswith("estop not sent") for e in events)
    with pytest.raises(BackendGone, match="exited"):
        session.set_config(ScanConfig.DEFAULT)

    again = backend.connect("sim://demo", speed=8)  # what auto-reconnect does
    assert backend.generation == 2 and backend.sessions == [again]
    wait_for(lambda: len(again.snapshot().points) > 0, what="points from the new backend")
    with pytest.raises(BackendGone, match="replaced"):
        session.set_config(ScanConfig.DEFAULT)  # the old proxy does not reach the new child


def test_the_backend_ends_when_its_terminal_dies(tmp_path):
    script = textwrap.dedent("""
        import os, time
        from backend.process import BackendProcess
        b = BackendProcess()
        b.connect("sim://demo")
        print(b.pid, flush=True)
        time.sleep(0.5)
        os._exit(0)   # no close(): the terminal crashed
    """)
    parent = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=os.path.dirname(os.path.dirname(__file__)),
    )
    child = int(parent.stdout.split()[0])

    def gone():
        try:
            with open(f"/proc/{child}/stat") as f:
                return f.read().split()[2] == "Z"  # a zombie has ended (its parent is gone too)
        except FileNotFoundError:
            return True
    wait_for(gone, timeout=10, what="the orphaned backend to exit")


def test_close_ends_the_child_and_later_calls_say_so():
    b = BackendProcess()
    b.connect("sim://demo", speed=8)
    b.close()
    assert b._process.poll() is not None and not b.alive
    with pytest.raises(BackendGone, match="closed"):
        b.call("link_state", "sim://demo")


def test_rt_priority_is_applied_or_refused_with_the_reason():
    b = BackendProcess(rt_priority=10)
    try:
        session = b.connect("sim://demo", start=False, speed=8)
        events = []
        session.events.subscribe(events.append)
        session.start()
        event = wait_for(lambda: next((e for e in events if "real-time priority" in e.text), None),
                         what="the priority outcome in the log")
        fifo = [int(tid) for tid in os.listdir(f"/proc/{b.pid}/task")
                if os.sched_getscheduler(int(tid)) == os.SCHED_FIFO]
        if realtime.realtime_refusal(10) is None:  # this machine allows it (root, rtprio)
            assert event.kind == "info" and len(fifo) == 1
        else:
            assert event.kind == "error" and "ulimit -r" in event.text and fifo == []
        wait_for(lambda: len(session.snapshot().points) > 0, what="points either way")
    finally:
        b.close()


def test_make_realtime_reports_refusal_and_rejects_bad_priorities(monkeypatch):
    with pytest.raises(ValueError, match="1…99"):
        realtime.make_realtime(os.getpid(), 0)
    with pytest.raises(ValueError, match="1…99"):
        BackendProcess(rt_priority=100)

    def refuse(*_):
        raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    text = realtime.make_realtime(os.getpid(), 20)
    assert "refused" in text and "CAP_SYS_NICE" in text and "normal priority" in text
    assert realtime.realtime_refusal(20) == text


def test_without_posix_it_says_so_instead_of_failing_later(monkeypatch):
    monkeypatch.setattr(os, "name", "nt")
    with pytest.raises(LinkError, match="needs Linux or macOS"):
        BackendProcess()


def test_robots_reconnecting_at_once_after_a_crash_share_one_new_backend(backend):
    import threading

    backend.connect("sim://demo", speed=8)
    os.kill(backend.pid, signal.SIGKILL)
    wait_for(lambda: not backend.alive, what="the child to be seen dead")
    sessions = []
    workers = [
        threading.Thread(
            target=lambda n=n: sessions.append(backend.connect("sim://demo", name=f"r{n}", speed=8))
        )
        for n in range(2)
    ]
    for w in workers:
        w.start()
    for w in workers:
        w.join(60)
    assert backend.generation == 2 and sorted(s.name for s in backend.sessions) == ["r0", "r1"]
    for session in sessions:
        wait_for(lambda s=session: len(s.snapshot().points) > 0, what=f"points of {session.name}")


def test_a_mode_change_is_stamped_when_the_backend_carries_it_out(backend):
    """The terminal reads the clock a round trip before its command arrives, and frames built
    in between are later than that: the transition takes the clock of its execution, so the
    window's rule "no frame older than the last transition" keeps their old mode off screen."""
    session = backend.connect("sim://demo", speed=8)
    events = []
    session.events.subscribe(events.append)
    wait_for(lambda: session.link.clock() > 1.0, what="the link clock running")
    stale = session.link.clock()
    later = wait_for(lambda: (t := session.snapshot(points=False).t) > stale + 0.2 and t,
                     what="a frame built after the stale clock reading")
    session.arbiter.take_manual(stale)
    assert session.snapshot(points=False).mode is Mode.MANUAL
    change = wait_for(lambda: next((e for e in events if e.kind == "mode"
                                    and e.data.get("to") == "MANUAL"), None), what="the event")
    assert change.t >= later  # not `stale`: that frame's IDLE would have passed the window's rule
