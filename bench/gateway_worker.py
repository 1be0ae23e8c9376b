"""Child process of the gateway-scale benchmark: one gateway process, N serial robots.

    python -m bench.gateway_worker [--ingest-only] [--selector] [--hub] [--tick=S]
                                   [--perception-period=S] [--perception-idle-period=S]
                                   [--watch=K] PTY …

Default: one `serial://PTY` session per argument through `backend.gateway.Gateway` — each
with its own link thread (pyserial, 5 ms reads, ticks every ≤ 10 ms), decoder, store and
10 Hz perception, exactly as the terminal runs them.

``--selector`` is the alternative design the bench compares it with: the *same*
`RobotSession` objects, but no link threads — one thread waits on all ports with
`selectors` (epoll), hands whatever arrives to `session.on_bytes` and ticks every session
every 10 ms.  ``--ingest-only`` skips perception (decode, reconstruct, store only).

``--hub`` is that design as the backend ships it: `Gateway(hub=LinkHub(tick_period_s=S))`
(backend/links/hub.py) — the real `serial://` links, all served by one selectors thread,
ticked every ``--tick`` seconds (default 0.01).  ``--perception-period=S`` gives every
session `perception_period_s=S` (default 0.1: perception at 10–20 Hz; 1.0 → 1–2 Hz).
``--perception-idle-period=S`` makes perception on demand (`perception_idle_period_s=S`: the
full rate only in AUTO or while watched, a floor every S seconds otherwise) and
``--watch=K`` has the first K robots watched (`session.want_perception()`), as a viewer would.

Prints ``ready`` once all robots are open and waits for a line on stdin; then prints one
JSON line: per robot, the perf_counter stamp at which each slice had been stored (in order)
and the decoder's loss counters; and the process's CPU time between ``ready`` and the stop.
"""
from __future__ import annotations

import json
import os
import selectors
import sys
import threading
import time
from typing import Any

from backend.links.base import Link

TICK_S = 0.010


class PortLink(Link):
    """A Link whose reads are the selector loop's (no thread of its own): writes and a clock."""

    def __init__(self, port: str):
        super().__init__(f"serial://{port}")
        self.port = port
        self.fd = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)

    @property
    def running(self) -> bool:  # the selector loop reads it until close()
        return not self._stop.is_set()

    def write(self, data: bytes) -> None:
        try:
            os.write(self.fd, data)
        except BlockingIOError:
            pass  # as a full UART buffer would: a heartbeat is dropped, never waited for

    def clock(self) -> float:
        return time.monotonic()

    def _close_transport(self) -> None:
        os.close(self.fd)


def selector_loop(sessions, stop: threading.Event) -> None:
    """One thread for every robot: read what is ready, tick everyone every 10 ms."""
    selector = selectors.DefaultSelector()
    for session in sessions:
        selector.register(session.link.fd, selectors.EVENT_READ, session)
    next_tick = time.monotonic()
    while not stop.is_set():
        for key, _ in selector.select(max(0.0, next_tick - time.monotonic())):
            try:
                data = os.read(key.fd, 65536)
            except BlockingIOError:
                continue
            if data:
                key.data.on_bytes(data, time.monotonic())
        now = time.monotonic()
        if now >= next_tick:
            for session in sessions:
                session.on_tick(now)
            next_tick = max(next_tick + TICK_S, now)
    selector.close()


def main(argv=None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    ingest_only = "--ingest-only" in args
    use_selector = "--selector" in args
    ports = [a for a in args if not a.startswith("--")]
    values = dict(a[2:].split("=", 1) for a in args if a.startswith("--") and "=" in a)

    from backend.links import LinkState
    from bench.timed import TimedGateway, instrument

    gateway_options: dict[str, Any] = {}
    if "--hub" in args:
        from backend.links.hub import LinkHub

        gateway_options["hub"] = LinkHub(tick_period_s=float(values.get("tick", TICK_S)))
    if "perception-period" in values:
        gateway_options["perception_period_s"] = float(values["perception-period"])
    if "perception-idle-period" in values:  # perception on demand, this floor otherwise
        gateway_options["perception_idle_period_s"] = float(values["perception-idle-period"])
    gateway = TimedGateway(perception=not ingest_only, **gateway_options)
    stop = threading.Event()
    loop = None
    try:
        if use_selector:
            from backend.session import RobotSession

            sessions = []
            for port in ports:
                session = instrument(RobotSession(PortLink(port), name=port))
                session.perception_enabled = not ingest_only
                session.on_link_state(LinkState.CONNECTED, port)
                sessions.append(session)
            loop = threading.Thread(target=selector_loop, args=(sessions, stop), daemon=True)
            loop.start()
        else:
            sessions = [gateway.connect(f"serial://{port}") for port in ports]
            for s in sessions[:int(values.get("watch", 0))]:
                s.want_perception()  # as a viewer showing these robots' obstacles would
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and not all(
                s.link.state is LinkState.CONNECTED for s in sessions
            ):
                time.sleep(0.01)
        print("ready", flush=True)
        cpu_start, wall_start = time.process_time(), time.perf_counter()
        sys.stdin.readline()
        cpu_s, wall_s = time.process_time() - cpu_start, time.perf_counter() - wall_start
        out = []
        for s in sessions:
            st = s.stats()
            out.append(
                {
                    "port": getattr(s.link, "port", s.name),
                    "stored_at": s.stored_at,
                    "frames": st.frames,
                    "frames_lost": st.frames_lost,
                    "frames_corrupt": st.frames_corrupt,
                    "discarded_bytes": st.discarded_bytes,
                    "bytes": st.bytes_received,
                    "perception_updates": st.perception_updates,
                }
            )
        print(json.dumps({"robots": out, "cpu_s": cpu_s, "wall_s": wall_s}), flush=True)
    finally:
        stop.set()
        if loop is not None:
            loop.join(2)
            for s in sessions:
                s.link.close()
        gateway.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
