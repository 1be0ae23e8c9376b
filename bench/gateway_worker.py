"""Child process of the gateway-scale benchmark: one gateway process, N serial:// robots.

    python -m bench.gateway_worker [--ingest-only] [--switch-interval=S] PTY …

Opens one `serial://PTY` session per argument through `backend.gateway.Gateway` (each with
its own link thread, decoder, store and 10 Hz perception, as the terminal runs them), prints
``ready`` once all are connected, and waits for a line on stdin.  Then it prints one JSON
line: per robot, the perf_counter stamp at which each slice had been stored (in order) and
the decoder's loss counters; and the process's CPU time between ``ready`` and the stop line.  ``--ingest-only`` skips perception (decode, reconstruct, store
only), to show where the ceiling comes from; ``--switch-interval`` sets
`sys.setswitchinterval` (default 5 ms) to show what GIL hand-over costs the link threads.
"""
from __future__ import annotations

import json
import sys
import time


def main(argv=None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    ingest_only = "--ingest-only" in args
    switch = next((float(a.split("=", 1)[1]) for a in args if a.startswith("--switch-interval=")), None)
    if switch:
        sys.setswitchinterval(switch)  # how long a thread may hold the GIL while others wait
    ports = [a for a in args if not a.startswith("--")]

    from bench.timed import TimedGateway

    gateway = TimedGateway(perception=not ingest_only)
    try:
        sessions = [gateway.connect(f"serial://{port}") for port in ports]
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not all(s.link.state.value == "connected" for s in sessions):
            time.sleep(0.01)
        print("ready", flush=True)
        cpu_start, wall_start = time.process_time(), time.perf_counter()
        sys.stdin.readline()
        cpu_s, wall_s = time.process_time() - cpu_start, time.perf_counter() - wall_start
        out = []
        for s in sessions:
            st = s.stats()
            out.append({"port": s.link.port if hasattr(s.link, "port") else s.name,
                        "stored_at": s.stored_at, "frames": st.frames, "frames_lost": st.frames_lost,
                        "frames_corrupt": st.frames_corrupt, "discarded_bytes": st.discarded_bytes,
                        "bytes": st.bytes_received})
        print(json.dumps({"robots": out, "cpu_s": cpu_s, "wall_s": wall_s}), flush=True)
    finally:
        gateway.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
