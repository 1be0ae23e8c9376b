"""One headless robot replaying a capture at the full link rate, with or without an MCAP
recording (bench/b_recording.py runs one of these per variant and repeat).

    python -m bench.recording_worker CAPTURE SPEED [--record FILE.mcap] [--serve] [--prefill N]

`--prefill N`: N points in the store before the replay starts (older than perception's age: a
terminal that has been streaming for a while). `--serve`: the live Foxglove server instead, with a
viewer (bench/foxglove_client.py, a process of its own) subscribed to every channel before the
replay starts.

Prints one JSON line: CPU seconds of this process (all threads) from the link's start to its
end, wall seconds, bytes received, the recording's size, the points the store held at the end
and within perception's age, and what the viewer received.
"""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time


def main(argv: list[str]) -> int:
    capture, speed = argv[0], float(argv[1])
    record = argv[argv.index("--record") + 1] if "--record" in argv else None
    from backend.gateway import Gateway

    gateway = Gateway()
    session = gateway.connect(f"replay://{capture}", speed=speed, start=False)
    publisher = viewer = None
    if record or "--serve" in argv:
        from backend.mcap_recorder import Publisher
        publisher = Publisher(record=record, serve=("127.0.0.1", 0) if "--serve" in argv else None)
        publisher.attach(session)
    if publisher is not None and publisher.port is not None:
        viewer = subprocess.Popen(
            [sys.executable, "-m", "bench.foxglove_client", str(publisher.port)],
            stdout=subprocess.PIPE,
            text=True,
        )
        assert viewer.stdout is not None  # PIPE
        line = viewer.stdout.readline()
        if not line.startswith("subscribed"):
            raise SystemExit(f"the Foxglove viewer did not subscribe: {line!r}")
    cpu0, wall0 = time.process_time(), time.perf_counter()
    session.start()
    if "--prefill" in argv:
        # after the robot's boot (which starts the map afresh): N old points, outside
        # perception's age, as in a terminal that has streamed for minutes
        import numpy as np
        deadline = time.monotonic() + 60
        while len(session.points) == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        n = int(argv[argv.index("--prefill") + 1])
        session.points.append(np.random.default_rng(0).uniform(-5, 5, (n, 3)), -1000.0)
    session.link.wait(600)
    t_end = session.link.clock()
    held = len(session.points)
    recent = len(session.points.snapshot(max_age=session.perception.params.max_age_s, now=t_end))
    gateway.close()
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    seen = {}
    if viewer is not None:
        time.sleep(0.5)   # what the server still sends
        viewer.send_signal(signal.SIGTERM)
        out, _ = viewer.communicate(timeout=30)
        seen = json.loads(out.strip().splitlines()[-1])
    if publisher is not None:
        publisher.close()
    size = publisher.size_bytes() if publisher is not None and record else 0
    print(json.dumps({"cpu_s": cpu, "wall_s": wall, "bytes": session.stats().bytes_received,
                      "file_bytes": size, "frames": session.stats().frames, "points_held": held,
                      "points_recent": recent, "viewer_messages": seen.get("messages", 0),
                      "viewer_bytes": seen.get("bytes", 0)}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
