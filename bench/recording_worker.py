"""One headless robot replaying a capture at the full link rate, with or without an MCAP
recording (bench/b_recording.py runs one of these per variant and repeat).

    python -m bench.recording_worker CAPTURE SPEED [--record FILE.mcap]

Prints one JSON line: CPU seconds of this process (all threads) from the link's start to its
end, wall seconds, bytes received, the recording's size.
"""
from __future__ import annotations

import json
import sys
import time


def main(argv: list[str]) -> int:
    capture, speed = argv[0], float(argv[1])
    record = argv[argv.index("--record") + 1] if "--record" in argv else None
    from backend.gateway import Gateway

    gateway = Gateway()
    session = gateway.connect(f"replay://{capture}", speed=speed, start=False)
    publisher = None
    if record:
        from backend.mcap_recorder import Publisher
        publisher = Publisher(record=record)
        publisher.attach(session)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    session.start()
    session.link.wait(600)
    gateway.close()
    if publisher is not None:
        publisher.close()
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    size = publisher.size_bytes() if publisher is not None else 0
    print(json.dumps({"cpu_s": cpu, "wall_s": wall, "bytes": session.stats().bytes_received,
                      "file_bytes": size, "frames": session.stats().frames}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
