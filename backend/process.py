"""The backend in its own process: a `Gateway` in a child process, driven through proxies.

Why: in one process the terminal's drawing and the link threads share one interpreter lock,
and the link thread waits for it in the middle of a perception update — the verdict's p99
with the window open was 4–5 ms against ≤ 2 ms without it (docs/performance.md, "Latency").
In a child process the link, store, perception and arbiter have an interpreter of their own;
with `rt_priority` their I/O threads also go ahead of the software GL rasteriser for a core
(backend/realtime.py). `mirrorscan --backend-process` runs the terminal this way.

`BackendProcess` has the `Gateway` interface (connect, disconnect, sessions, close) and
returns `RemoteSession`s with the parts of `RobotSession` a terminal uses — the
`backend.session.Session` protocol: name, mount, profile, events, start/stop, snapshot,
set_config, set_mount, set_profile, link_state, link.clock()/running/state and the arbiter's
commands — and perception.params. Everything else stays in the child.

Between the processes (`multiprocessing.connection` over socket pairs, pickled):

* requests, parent → child, one at a time under a lock: ``(op, args, kwargs)``, answered
  ``("ok", value)`` or ``("error", exception)``;
* events, child → parent: lists of ``(session name, Event)``, sent by a thread of the child's
  own so a slow reader never blocks a link thread (beyond EVENT_BACKLOG the oldest are
  dropped and counted).

If the terminal goes away the child sees the request pipe close, closes its links and exits
(the robots stop on their command watchdog). If the child dies, its sessions report CLOSED
with the exit code, commands are refused with that reason, and the next `connect` starts a
new child — so the terminal's auto-reconnect brings the robots back.
"""
from __future__ import annotations

import collections
import importlib
import os
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, replace
from multiprocessing.connection import Connection
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

from backend.links import LinkError, LinkState
from backend.realtime import check_priority, make_realtime
from backend.session import Event, EventBus, Session, SessionSnapshot

if TYPE_CHECKING:
    from backend.geometry import Mount
    from backend.perception import PerceptionParams
    from backend.profile import RobotProfile
    from backend.protocol import ScanConfig

EVENT_BACKLOG = 10_000      # events queued in the child for a parent that does not read
START_TIMEOUT_S = 60.0      # the child imports NumPy and the backend before it answers
CALL_TIMEOUT_S = 30.0       # no request should take this long; if one does, the child is hung
DEFAULT_GATEWAY = "backend.gateway:Gateway"
_PACKAGE_ROOT = str(Path(__file__).resolve().parent.parent)  # so the child imports this backend
ARBITER_COMMANDS = frozenset({"take_manual", "stop", "engage_auto", "manual_setpoint",
                              "set_limits", "set_speed_cap", "estop", "reset_estop"})
# where each timed command takes its `now` (backend.control.Arbiter's signatures)
_NOW_ARGUMENT = {"take_manual": 0, "stop": 0, "engage_auto": 0, "estop": 0, "reset_estop": 0,
                 "manual_setpoint": 2}


class BackendGone(LinkError):
    """The backend process has exited (or stopped answering); the message says how."""


@dataclass(frozen=True)
class SessionInfo:
    """What the child tells about a session it opened."""

    name: str
    uri: str
    mount: Mount
    perception_params: PerceptionParams
    profile: RobotProfile


# ---------------------------------------------------------------------------------------------
# Parent side
# ---------------------------------------------------------------------------------------------

class BackendProcess:
    """A gateway in a child process. `gateway_factory`: "module:callable" building it there
    from `gateway_options` (a tool may put an instrumented gateway in the child);
    `rt_priority`: SCHED_FIFO priority (1…99) for every session's I/O thread, or None."""

    def __init__(self, *, rt_priority: int | None = None, gateway_factory: str = DEFAULT_GATEWAY,
                 **gateway_options):
        self.rt_priority = None if rt_priority is None else check_priority(rt_priority)
        self.gateway_factory = gateway_factory
        self.gateway_options = gateway_options
        self._lock = threading.Lock()          # one request in flight; guards the fields below
        # one restart, however many connects find the child dead
        self._start_lock = threading.Lock()
        self._sessions: dict[str, RemoteSession] = {}
        self.generation = 0                    # children started so far (a session names its own)
        self._gone: str | None = None          # why the current child is gone, or None
        self._start_child()

    # -- the child's life ----------------------------------------------------------------
    def _start_child(self) -> None:
        if os.name != "posix":  # socket descriptors cannot be passed to a child on Windows
            raise LinkError(
                "the backend process needs Linux or macOS; "
                "run the terminal without --backend-process"
            )
        # A plain `python -m backend.process` with two socket pairs, not multiprocessing's
        # spawn: spawn re-imports the parent's __main__ (a Qt program, pytest, a bench worker).
        requests, child_requests = socket.socketpair()
        events_in, events_out = socket.socketpair()
        fds = (child_requests.fileno(), events_out.fileno())
        self._process = subprocess.Popen([sys.executable, "-m", "backend.process", *map(str, fds)],
                                         pass_fds=fds, cwd=_PACKAGE_ROOT)
        child_requests.close()
        events_out.close()
        self._requests = Connection(requests.detach())
        self.generation += 1
        self._gone = None
        self._sessions = {}
        threading.Thread(
            target=self._read_events,
            args=(Connection(events_in.detach()), self.generation),
            name="backend events",
            daemon=True,
        ).start()
        self.call(
            "init",
            self.gateway_factory,
            self.gateway_options,
            self.rt_priority,
            timeout=START_TIMEOUT_S,
        )

    @property
    def pid(self) -> int:
        return self._process.pid

    @property
    def alive(self) -> bool:
        return self._gone is None and self._process.poll() is None

    def _why_gone(self) -> str:
        try:
            code = self._process.wait(0.5)
        except subprocess.TimeoutExpired:
            return "the backend process stopped answering"
        return f"the backend process exited (code {code})"

    def call(self, op: str, *args, timeout: float = CALL_TIMEOUT_S, **kwargs):
        """One request to the child; its exception re-raised here, BackendGone if it is gone."""
        with self._lock:
            if self._gone is not None:
                raise BackendGone(self._gone)
            try:
                self._requests.send((op, args, kwargs))
                if not self._requests.poll(timeout):
                    raise TimeoutError
                status, value = self._requests.recv()
            except (EOFError, OSError, TimeoutError):
                self._gone = self._why_gone()
                if self._process.poll() is None:
                    self._process.kill()  # hung: a half-alive backend is worse than none
                raise BackendGone(self._gone) from None
        if status == "error":
            raise value
        return value

    def _read_events(self, events_in, generation: int) -> None:
        while True:
            try:
                batch = events_in.recv()
            except (EOFError, OSError):
                break
            for name, event in batch:
                session = self._sessions.get(name)
                if session is not None and session.generation == generation:
                    session.events.publish(event)
        events_in.close()
        if generation == self.generation:
            with self._lock:
                if self._gone is None:
                    self._gone = self._why_gone()
                why, sessions = self._gone, list(self._sessions.values())
            for session in sessions:
                session.events.publish(Event(session.link.last_clock, "link", why))

    # -- the Gateway interface -------------------------------------------------------------
    def connect(self, uri: str, *, name: str | None = None, mount=None, start: bool = True,
                **options) -> RemoteSession:
        with self._start_lock:  # the terminal connects from worker threads, robots at once
            if not self.alive:
                self._start_child()  # the previous child died: this is the way back
        info = self.call("connect", uri, name=name, mount=mount, **options)
        session = RemoteSession(self, info, self.generation)
        with self._lock:
            self._sessions[info.name] = session
        if start:
            session.start()
        return session

    def disconnect(self, session: Session) -> None:
        """Stop a session and forget it (no-op if it is not ours)."""
        with self._lock:
            remote = self._sessions.get(session.name)
            if remote is None or remote is not session:
                return
            del self._sessions[remote.name]
        if remote.generation == self.generation and self._gone is None:
            try:
                self.call("disconnect", remote.name)
            except BackendGone:
                pass

    @property
    def sessions(self) -> list[RemoteSession]:
        with self._lock:
            return list(self._sessions.values())

    def open_publisher(self, serve: tuple[str, int] | None = None) -> RemotePublisher:
        """MCAP recording / the live Foxglove server for every robot, run in the child next to
        its sessions (CaptureError, one line, if the server cannot start)."""
        return RemotePublisher(self, serve)

    def close(self, timeout: float = 5.0) -> None:
        """Close every link in the child and end it."""
        with self._lock:
            self._sessions = {}
            if self._gone is None:
                try:
                    self._requests.send(("close", (), {}))
                    if self._requests.poll(timeout):
                        self._requests.recv()
                except (EOFError, OSError):
                    pass
                self._gone = "the backend process was closed"
            self._requests.close()
        try:
            self._process.wait(timeout)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait(1.0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class RemoteSession:
    """A session living in the backend process, with the `RobotSession` parts a terminal uses
    (it implements `backend.session.Session`)."""

    name: str
    mount: Mount
    profile: RobotProfile
    events: EventBus
    link: RemoteLink
    arbiter: RemoteArbiter

    def __init__(self, backend: BackendProcess, info: SessionInfo, generation: int):
        self._backend = backend
        self.generation = generation
        self.name = info.name
        self.mount = info.mount                 # refreshed by every snapshot
        self.perception = SimpleNamespace(params=info.perception_params)
        self.profile = info.profile
        self.events = EventBus()                # fed by the backend's event reader
        self.link = RemoteLink(self, info.uri)
        self.arbiter = RemoteArbiter(self)
        self._last_snapshot = None

    def call(self, op: str, *args, **kwargs):
        if self.generation != self._backend.generation:
            raise BackendGone(self.gone)
        return self._backend.call(op, self.name, *args, **kwargs)

    @property
    def gone(self) -> str | None:
        """Why this session's backend is gone, or None while it runs."""
        if self.generation != self._backend.generation:
            return "this robot's backend process has been replaced; connect it again"
        return self._backend._gone

    def start(self) -> None:
        self.call("start")

    def stop(self) -> None:
        if self.gone is None:
            self.call("stop")

    def snapshot(self, points: bool = True, max_age: float | None = None,
                 max_points: int | None = None) -> SessionSnapshot:
        """The child's `RobotSession.snapshot`; once the backend is gone, the last one taken,
        CLOSED, with the reason (BackendGone if there was none)."""
        try:
            snapshot, self.mount = self.call(
                "snapshot", points=points, max_age=max_age, max_points=max_points
            )
        except BackendGone as exc:
            if self._last_snapshot is None:
                raise
            return replace(self._last_snapshot, link_state=LinkState.CLOSED, link_detail=str(exc))
        self._last_snapshot = snapshot
        self.link.last_clock = snapshot.t
        return snapshot

    def set_config(self, config: ScanConfig) -> int:
        return self.call("set_config", config)

    def set_mount(self, mount: Mount) -> None:
        self.call("set_mount", mount)
        self.mount = mount

    def rekey(self) -> None:
        self.call("rekey")

    def set_profile(self, profile: RobotProfile) -> None:
        self.call("set_profile", profile)
        self.profile = profile
        self.perception = SimpleNamespace(params=profile.perception_params(self.perception.params))

    @property
    def link_state(self) -> LinkState:
        try:
            return self.call("link_state")
        except BackendGone:
            return LinkState.CLOSED

    def fetch(self, attribute: str):
        """A (picklable) attribute of the session in the backend process — for tools and
        benchmarks that instrument it (bench/timed.py)."""
        return self.call("fetch", attribute)


class RemoteLink:
    """The session's link, seen from the parent: uri, clock(), running, state."""

    def __init__(self, session: RemoteSession, uri: str):
        self._session = session
        self.uri = uri
        self.last_clock = 0.0   # the link clock of the newest snapshot (stamps events when gone)

    def clock(self) -> float:
        try:
            self.last_clock = self._session.call("link", "clock")
        except BackendGone:
            pass
        return self.last_clock

    @property
    def running(self) -> bool:
        try:
            return bool(self._session.call("link", "running"))
        except BackendGone:
            return False

    @property
    def state(self) -> LinkState:
        try:
            return self._session.call("link", "state")
        except BackendGone:
            return LinkState.CLOSED


class RemoteArbiter:
    """The arbiter's commands, carried out in the backend process. A command that cannot be
    carried out because the backend is gone is not silently lost: it becomes an error event."""

    def __init__(self, session: RemoteSession):
        self._session = session

    def __getattr__(self, command: str):
        if command not in ARBITER_COMMANDS:
            raise AttributeError(
                f"the arbiter has no command {command!r} (remote: {sorted(ARBITER_COMMANDS)})"
            )

        def send(*args, **kwargs):
            session = self._session
            try:
                return session.call("arbiter", command, *args, **kwargs)
            except BackendGone as exc:
                session.events.publish(Event(session.link.last_clock, "error",
                                             f"{command.replace('_', ' ')} not sent: {exc}"))
                return None
        return send


# ---------------------------------------------------------------------------------------------
# Child side
# ---------------------------------------------------------------------------------------------

class RemotePublisher:
    """The terminal's handle on a `backend.mcap_recorder.Publisher` that lives in the backend
    process with the sessions it records, so recording costs the terminal nothing: what
    app/recording_control.py reads of a Publisher, each a request to the child. The child
    gives every session (and every robot connected later) its channels itself. The status
    reads of one status-bar update share one request (`STATUS_TTL_S`)."""

    STATUS_TTL_S = 0.1

    def __init__(self, backend: BackendProcess, serve: tuple[str, int] | None = None):
        self._backend = backend
        self.port: int | None = backend.call("publisher_open", serve)
        self.server = self.port    # truthy while the live server runs (as Publisher.server)
        self._cached: tuple[float, dict] | None = None   # (time.monotonic(), status)

    def _status(self) -> dict:
        now = time.monotonic()
        if self._cached is None or now - self._cached[0] > self.STATUS_TTL_S:
            self._cached = (now, self._backend.call("publisher_status"))
        return self._cached[1]

    @property
    def recording(self) -> bool:
        return bool(self._status()["recording"])

    @property
    def path(self) -> Path | None:
        path = self._status()["path"]
        return None if path is None else Path(path)

    @property
    def recording_started(self) -> float | None:
        return self._status()["started"]   # time.monotonic() is one clock for both processes

    @property
    def error(self) -> str | None:
        return self._status()["error"]

    def size_bytes(self) -> int:
        return int(self._status()["size"])

    def start_recording(self, path) -> None:
        self._cached = None
        self._backend.call("publisher_start_recording", str(path))

    def stop_recording(self) -> None:
        self._cached = None
        self._backend.call("publisher_stop_recording")

    def attach(self, session, meta: dict | None = None) -> None:
        """Nothing to do here: the child attaches each session it opens."""

    def close(self) -> None:
        self._cached = None
        try:
            self._backend.call("publisher_close")
        except BackendGone:
            pass


class _EventOutbox:
    """Events from link threads, sent to the parent by one thread of their own."""

    def __init__(self, connection):
        self._connection = connection
        self._queue: collections.deque = collections.deque()
        self._ready = threading.Condition()
        self._closed = False
        self.dropped = 0
        self._thread = threading.Thread(target=self._run, name="event outbox", daemon=True)
        self._thread.start()

    def put(self, name: str, event: Event) -> None:
        with self._ready:
            if len(self._queue) >= EVENT_BACKLOG:
                self._queue.popleft()
                self.dropped += 1
            self._queue.append((name, event))
            self._ready.notify()

    def _run(self) -> None:
        while True:
            with self._ready:
                while not self._queue and not self._closed:
                    self._ready.wait()
                if not self._queue:
                    return
                batch = list(self._queue)
                self._queue.clear()
            try:
                self._connection.send(batch)
            except (OSError, EOFError):
                return  # the parent is gone; the request loop will see it too

    def close(self) -> None:
        with self._ready:
            self._closed = True
            self._ready.notify()
        self._thread.join(2.0)
        self._connection.close()


class _Backend:
    """The child's request handlers: one method per op, the session named first."""

    def __init__(self, gateway, outbox: _EventOutbox, rt_priority: int | None):
        self.gateway = gateway
        self.outbox = outbox
        self.rt_priority = rt_priority
        self.sessions: dict = {}
        self.publisher: Any = None   # backend.mcap_recorder.Publisher, once the terminal asks

    def connect(self, uri: str, **kwargs) -> SessionInfo:
        session = self.gateway.connect(uri, start=False, **kwargs)
        self.sessions[session.name] = session
        session.events.subscribe(lambda event, name=session.name: self.outbox.put(name, event))
        if self.publisher is not None:
            self.publisher.attach(session)
        return SessionInfo(
            session.name,
            session.link.uri,
            session.mount,
            session.perception.params,
            session.profile,
        )

    def start(self, name: str) -> None:
        session = self.sessions[name]
        session.start()
        if self.rt_priority is None:
            return
        thread_id = session.link.io_thread_id
        problem = ("the link has no I/O thread to prioritise" if thread_id is None
                   else make_realtime(thread_id, self.rt_priority))
        text = problem or f"link I/O thread at real-time priority {self.rt_priority} (SCHED_FIFO)"
        session.events.publish(Event(session.link.clock(), "error" if problem else "info", text))

    def stop(self, name: str) -> None:
        self.sessions[name].stop()

    def disconnect(self, name: str) -> None:
        self.gateway.disconnect(self.sessions.pop(name))

    def snapshot(self, name: str, **kwargs):
        session = self.sessions[name]
        return session.snapshot(**kwargs), session.mount

    def set_config(self, name: str, config) -> int:
        return self.sessions[name].set_config(config)

    def set_mount(self, name: str, mount) -> None:
        self.sessions[name].set_mount(mount)

    def set_profile(self, name: str, profile) -> None:
        self.sessions[name].set_profile(profile)

    def rekey(self, name: str) -> None:
        self.sessions[name].rekey()

    def link_state(self, name: str) -> LinkState:
        return self.sessions[name].link_state

    def link(self, name: str, what: str):
        link = self.sessions[name].link
        if what == "clock":
            return link.clock()
        if what in ("running", "state"):
            return getattr(link, what)
        raise ValueError(f"unknown link query {what!r}")

    def arbiter(self, name: str, command: str, *args, **kwargs):
        if command not in ARBITER_COMMANDS:
            raise ValueError(f"unknown arbiter command {command!r}")
        session = self.sessions[name]
        at = _NOW_ARGUMENT.get(command)
        if at is not None:
            # The terminal read `now` one round trip earlier, and frames it got in between were
            # built later than that: a mode change stamped with it would not keep those frames'
            # older mode off the screen (the window's _mode_event_t). Stamp it when it happens.
            live = session.link.clock()
            if "now" in kwargs:
                kwargs["now"] = max(kwargs["now"], live)
            elif len(args) > at:
                args = (*args[:at], max(args[at], live), *args[at + 1:])
        return getattr(session.arbiter, command)(*args, **kwargs)

    def fetch(self, name: str, attribute: str):
        return getattr(self.sessions[name], attribute)

    # -- the RemotePublisher's requests ------------------------------------------------------
    def publisher_open(self, serve) -> int | None:
        if self.publisher is None:
            from backend.mcap_recorder import Publisher
            self.publisher = Publisher(serve=serve)
            for session in self.sessions.values():
                self.publisher.attach(session)
        elif serve is not None and self.publisher.server is None:
            from backend.recording import CaptureError
            raise CaptureError("start the Foxglove server before recording (--foxglove)")
        return self.publisher.port

    def publisher_status(self) -> dict:
        pub = self.publisher
        if pub is None:
            return {"recording": False, "path": None, "started": None, "size": 0, "error": None}
        return {"recording": pub.recording, "path": None if pub.path is None else str(pub.path),
                "started": pub.recording_started, "size": pub.size_bytes(), "error": pub.error}

    def publisher_start_recording(self, path: str) -> None:
        self.publisher_open(None)   # one without a live server, if none is open yet
        self.publisher.start_recording(path)

    def publisher_stop_recording(self) -> None:
        if self.publisher is not None:
            self.publisher.stop_recording()

    def publisher_close(self) -> None:
        publisher, self.publisher = self.publisher, None
        if publisher is not None:
            publisher.close()


def _load(factory: str):
    module, _, attribute = factory.partition(":")
    return getattr(importlib.import_module(module), attribute)


def _picklable(exc: Exception) -> Exception:
    import pickle
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return RuntimeError(f"{type(exc).__name__}: {exc}")


def serve(requests: Connection, events: Connection) -> None:
    """The child's main loop: `init` first, then answer requests until `close` or until the
    parent is gone."""
    op, args, _ = requests.recv()
    if op != "init":
        raise SystemExit(f"backend process: expected init, got {op!r}")
    gateway_factory, gateway_options, rt_priority = args
    outbox = _EventOutbox(events)
    try:
        gateway = _load(gateway_factory)(**gateway_options)
    except Exception as exc:
        requests.send(("error", _picklable(exc)))
        return
    requests.send(("ok", os.getpid()))
    backend = _Backend(gateway, outbox, rt_priority)
    try:
        while True:
            try:
                op, args, kwargs = requests.recv()
            except (EOFError, OSError):
                break  # the terminal is gone: close the links (robots stop on their watchdog)
            if op == "close":
                break
            try:
                handler = getattr(backend, op, None)
                if handler is None or op.startswith("_"):
                    raise ValueError(f"unknown backend request {op!r}")
                reply = ("ok", handler(*args, **kwargs))
            except Exception as exc:
                reply = ("error", _picklable(exc))
            try:
                requests.send(reply)
            except (OSError, EOFError):
                break
    finally:
        backend.publisher_close()   # the file's footer before the links go
        gateway.close()
        outbox.close()
        try:
            requests.send(("ok", None))  # answers a `close`; harmless when the parent is gone
        except (OSError, EOFError):
            pass


if __name__ == "__main__":
    # Ctrl+C in a shell reaches the whole process group, this child too: the terminal decides
    # (it e-stops the robots through us, then sends `close`), so the child does not die first.
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # Through the imported module, so that what the child pickles is named backend.process.…
    # (the parent cannot unpickle __main__.SessionInfo).
    from backend.process import serve as serve_imported
    serve_imported(Connection(int(sys.argv[1])), Connection(int(sys.argv[2])))
