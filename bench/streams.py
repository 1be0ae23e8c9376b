"""Byte streams to benchmark with: a capture from the virtual robot, or one built from slices.

`robot_stream` runs the virtual robot in the demo scene (its default config: ±20° window,
α 0…20° in 1° steps, interlaced, a planar scan every rotation) and keeps its uplink bytes —
exactly what a gateway reads from a real robot.  `synthetic_stream` builds the same mix of
messages from encoded frames when the simulator is not there.  `frame_spans` finds the frame
boundaries of a clean stream, so corruption tests know which frames were hit.
"""
from __future__ import annotations

import numpy as np

ROTATION_HZ = 7.5
SAMPLES_PER_ROTATION = 267          # A1 in SCAN mode at 7.5 Hz (docs/rplidar.md)
WINDOW_SAMPLES = 30                 # the default ±20° window


def robot_stream(seconds: float, seed: int = 0) -> tuple[bytes, str]:
    """(uplink bytes of the virtual robot over `seconds` of simulated time, a description)."""
    from backend.sim import VirtualRobot, load_scene

    robot = VirtualRobot(load_scene("demo"), seed=seed)
    parts = []
    for _ in range(int(round(seconds / 0.01))):
        parts.append(robot.step(0.01))
    return b"".join(parts), f"virtual robot, demo scene, seed {seed}, {seconds:g} s simulated"


def write_capture(path, seconds: float, seed: int = 0) -> str:
    """A `replay://` capture of the virtual robot's uplink (demo scene); returns a description.

    Lets a GUI benchmark watch a live-paced robot without running the simulation in its own
    process — as with a real robot, whose physics are not the terminal's CPU.
    """
    from dataclasses import fields

    from backend.recording import RX, CaptureWriter
    from backend.sim import VirtualRobot, load_scene

    robot = VirtualRobot(load_scene("demo"), seed=seed)
    mount = {f.name: getattr(robot.mount, f.name) for f in fields(robot.mount) if f.init}
    writer = CaptureWriter(path, {"uri": "sim://demo", "name": "bench", "mount": mount})
    try:
        for _ in range(int(round(seconds / 0.01))):
            data = robot.step(0.01)
            if data:
                writer.write(RX, robot.time, data)
    finally:
        writer.close()
    return f"capture of the virtual robot, demo scene, seed {seed}, {seconds:g} s"


def synthetic_slices(n_rotations: int, seed: int = 0, window_samples: int = WINDOW_SAMPLES):
    """ScanSlice messages of a default interlaced sweep with scene-like distances."""
    from backend import protocol as p
    from backend.sim.sweep import INTERLACED, sweep_sequence

    rng = np.random.default_rng(seed)
    sequence = sweep_sequence(21, INTERLACED)
    half = 20.0  # degrees: the default ±20° window
    beta = np.linspace(-half, half, window_samples)
    out = []
    for rotation in range(n_rotations):
        step, first = sequence[rotation % len(sequence)]
        distance = rng.uniform(300, 6000, window_samples).astype(np.int64)
        distance[rng.random(window_samples) < 0.015] = 0  # no-returns, as the A1 drops them
        beta_q6 = np.round((beta + rng.normal(0, 0.05, window_samples)) * 64).astype(np.int64)
        out.append(
            p.ScanSlice.from_samples(
                rotation & 0xFFFF,
                step,
                int(first),
                step * 100,
                step * 100,
                np.sort(beta_q6),
                distance,
            )
        )
    return out


def synthetic_stream(seconds: float, seed: int = 0) -> tuple[bytes, str]:
    """The default robot's message mix built from encoded frames (no simulator needed)."""
    from backend import protocol as p

    rng = np.random.default_rng(seed + 1)
    encoder = p.Encoder()
    n_rotations = int(seconds * ROTATION_HZ)
    planar_n = SAMPLES_PER_ROTATION - WINDOW_SAMPLES
    planar_beta = np.linspace(20.5, 339.5, planar_n)
    frames = []
    for k, sl in enumerate(synthetic_slices(n_rotations, seed)):
        frames.append(encoder.encode(sl))
        chunks = np.array_split(np.arange(planar_n), 3)  # ≤ 83 samples and < 127° each
        for c, idx in enumerate(chunks):
            beta_q6 = np.round(planar_beta[idx] * 64).astype(np.int64)
            distance = rng.uniform(300, 8000, idx.size).astype(np.int64)
            frames.append(encoder.encode(p.PlanarScan.from_samples(
                sl.rotation, c, int(c == len(chunks) - 1), beta_q6, distance)))
        t_ms = int(k / ROTATION_HZ * 1000)
        if k % 2 == 0:
            frames.append(encoder.encode(p.Heartbeat(t_ms, 0b1000)))
        if k % 4 == 0:
            frames.append(encoder.encode(p.Telemetry(t_ms, 7400, 900, k, 0, 0, 0, 0, 0, 0, 0b1000)))
        frames.append(encoder.encode(p.Odometry(t_ms, 0, 0, 0)))
    return b"".join(frames), f"synthetic frames of the default config, {n_rotations} rotations"


def capture(seconds: float, seed: int = 0) -> tuple[bytes, str]:
    """A robot stream if the simulator is there, else a synthetic one."""
    try:
        return robot_stream(seconds, seed)
    except ImportError:
        return synthetic_stream(seconds, seed)


def frame_spans(stream: bytes) -> list[tuple[int, int]]:
    """(start, end) of each frame of a clean stream (frames back to back, no garbage)."""
    from backend.protocol import FLAG_SECURE, PLAIN_OVERHEAD, SECURE_OVERHEAD

    spans, pos = [], 0
    while pos + 6 <= len(stream):
        if stream[pos:pos + 2] != b"MS":
            raise ValueError(f"not a clean stream: no frame start at byte {pos}")
        overhead = SECURE_OVERHEAD if stream[pos + 2] & FLAG_SECURE else PLAIN_OVERHEAD
        end = pos + stream[pos + 5] + overhead
        spans.append((pos, end))
        pos = end
    return spans


def corrupt(stream: bytes, fraction: float, seed: int = 0) -> tuple[bytes, np.ndarray]:
    """A copy with `fraction` of the bytes replaced by different random values; (copy,
    positions)."""
    rng = np.random.default_rng(seed)
    data = np.frombuffer(stream, np.uint8).copy()
    positions = np.sort(rng.choice(data.size, int(round(data.size * fraction)), replace=False))
    data[positions] ^= rng.integers(1, 256, positions.size, dtype=np.uint8)  # never the same byte
    return data.tobytes(), positions
