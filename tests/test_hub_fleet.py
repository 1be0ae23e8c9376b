"""A fleet on one LinkHub: many pty robots through real serial:// links and RobotSessions,
every frame decoded, every slice and planar rotation stored, nothing lost (waits, no timing)."""
import numpy as np
from linksupport import Pty, wait_for

from backend import protocol as p
from backend.gateway import Gateway
from backend.links import LinkState
from backend.links.hub import LinkHub

ROBOTS = 40
ROTATIONS = 6


def robot_stream(robot: int) -> tuple[bytes, int, int]:
    """(bytes, slices, samples kept) of a short robot stream: per rotation two slices, four
    planar chunks and an odometry frame, with robot-specific distances."""
    enc = p.Encoder()
    out, slices, kept = [], 0, 0
    rng = np.random.default_rng(robot)
    for r in range(ROTATIONS):
        for step in range(2):
            dist = rng.integers(400, 5000, 30)
            dist[rng.random(30) < 0.1] = 0
            kept += int(np.count_nonzero(dist))
            beta = np.arange(-15 * 64, 15 * 64, 64)
            out.append(
                enc.encode(
                    p.ScanSlice.from_samples(
                        r, step, int(r == 0 and step == 0), 100 * step, 100 * step, beta, dist
                    )
                )
            )
            slices += 1
        for chunk in range(4):
            beta = np.arange((30 + 80 * chunk) * 64, (30 + 80 * chunk + 60) * 64, 64)
            flags = p.PlanarFlag.LAST_CHUNK if chunk == 3 else 0
            out.append(
                enc.encode(
                    p.PlanarScan.from_samples(r, chunk, flags, beta, np.full(60, 1500 + robot))
                )
            )
        out.append(enc.encode(p.Odometry(r * 133, 10 * r, 0, 0)))
    return b"".join(out), slices, kept


def test_forty_robots_on_one_hub_lose_nothing_and_the_watched_one_gets_verdicts(tmp_path):
    ptys = [Pty(tmp_path / f"robot-{i}") for i in range(ROBOTS)]
    gateway = Gateway(hub=LinkHub(tick_period_s=0.02), perception_idle_period_s=1.0)
    try:
        sessions = [gateway.connect(f"serial://{pty.link_path}") for pty in ptys]
        wait_for(
            lambda: all(s.link.state is LinkState.CONNECTED for s in sessions), what="all connected"
        )
        release = sessions[0].want_perception()
        assert sessions[0].perception_needed and not sessions[1].perception_needed
        streams = [robot_stream(i) for i in range(ROBOTS)]
        # round-robin 115-byte chunks (10 ms at 115 200 baud), as a fleet's adapters deliver them
        longest = max(len(s) for s, _, _ in streams)
        for offset in range(0, longest, 115):
            for pty, (data, _, _) in zip(ptys, streams, strict=False):
                if offset < len(data):
                    pty.write(data[offset:offset + 115])
        # every byte, not only every slice: the planar chunks and odometry after a robot's
        # last slice may still be on their way when its slices are all in
        wait_for(lambda: all(s.stats().bytes_received >= len(data) and s.stats().slices == n
                             for s, (data, n, _) in zip(sessions, streams, strict=False)),
                 timeout=20, what="every byte and slice of every robot")
        for session, (data, _slices, kept) in zip(sessions, streams, strict=False):
            st = session.stats()
            assert st.frames_lost == st.frames_corrupt == st.discarded_bytes == 0
            assert st.bytes_received == len(data)
            assert st.points == kept and len(session.points) == kept
            assert st.planar_scans == ROTATIONS and st.planar_points == 240
        wait_for(
            lambda: sessions[0].snapshot(points=False).perception is not None, what="a verdict"
        )
        assert len(gateway.hub.links) == ROBOTS
        release()
    finally:
        gateway.close()
        for pty in ptys:
            pty.close()
