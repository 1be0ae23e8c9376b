"""Gateway scale: how many robots at full link rate one gateway process ingests.

Set-up: this process plays N robots, the gateway runs in a child process
(bench/gateway_worker.py: `backend.gateway.Gateway`, one `serial://` session per robot,
each with its link thread, decoder, reconstruction, store and 10 Hz perception — exactly as
the terminal runs them).  Each robot is a pseudo-terminal: the child opens the slave side
with pyserial, this process writes the master side.

Streams: the virtual robot's uplink (demo scene, default config), re-stamped per robot with
its own continuous frame counter and started at a different frame so robots are not in
lock-step.  Each is paced at the full link rate, 11 520 B/s (115 200 baud), in 10 ms
chunks — a USB-serial adapter delivers in chunks like that (its latency timer) — and the
robots' timers are spread over 10 phases 1 ms apart, as independent adapters are (`Fleet`);
one lock-step run (all chunks in the same instant) at the hub's best N is reported too.  At that
rate the default stream (58 % of the link) plays 1.7× faster than real time: more slices
per second than a real robot sends, so this is a worst case per robot.

Criteria for N robots, over a run of a few seconds:
* zero frame loss — no sequence gap, no corrupt frame, every slice written was stored, and
  no robot's unread backlog ever exceeded 4096 bytes (a real UART driver's receive buffer
  would have overrun; a pty only blocks the writer, so this is checked here);
* p99 latency ≤ 5 ms — from the write of a slice frame's last byte to its points stored,
  pooled over all robots (perf_counter is CLOCK_MONOTONIC in both processes);
* perception kept — every robot got at least 80 % of the verdicts per second its set-up
  promises (10 Hz at the full rate, 1 Hz for a 1 s floor; the watched robots of the
  on-demand mode the full rate): a gateway that stays in time by starving perception fails.
N is stepped up until a criterion fails; the largest N that met all three is the figure.  The
same steps are run with perception off (`--ingest-only`) to show where the ceiling is, and
both again with the alternative design the bench compares against: the same sessions driven
by one `selectors` thread for all ports instead of one link thread each (`--selector`).
This process's own writing costs CPU on the same 2 cores; it is part of the measurement: the
feeder (one process, all N ptys) and the gateway are not pinned, the kernel places both on
the 2 cores.  Modes ``hub_*`` run the shipped `Gateway(hub=LinkHub(tick_period_s=0.02))`:
ingest only, perception at 1–2 Hz, at 10–20 Hz, and on demand (full rate for 5 watched
robots, a 1 s floor for the others).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import tty
from typing import Any

import numpy as np

from backend.links.base import Link

from .measure import Context, NotAvailable, percentiles
from .streams import capture, frame_spans

LINK_BYTES_PER_S = 11_520
TICK_S = 0.010
BACKLOG_LIMIT = 4096
HUB_OPTIONS = ("--hub", "--tick=0.02")  # one I/O thread, sessions ticked every 20 ms
SLICE_TYPE = 0x10
PERCEPTION_KEPT = 0.8  # share of the promised perception rate each robot must get (meets_criteria)
PHASES = 10  # robots' 10 ms chunk timers spread over 10 phases, 1 ms apart (see Fleet)


def restamped(frames: list[bytes], start: int, total_bytes: int) -> tuple[bytes, np.ndarray]:
    """One robot's stream: frames from `start` on (cycling), seq 0, 1, 2 … with fresh CRCs,
    until `total_bytes`; and the end offsets of its slice frames."""
    from backend.protocol import crc16_mcrf4xx

    out = bytearray()
    slice_ends = []
    k, seq = start, 0
    while len(out) < total_bytes:
        frame = bytearray(frames[k % len(frames)])
        frame[4] = seq
        crc = crc16_mcrf4xx(bytes(frame[2:-2]))
        frame[-2:] = crc.to_bytes(2, "little")
        out += frame
        if frame[3] == SLICE_TYPE:
            slice_ends.append(len(out))
        k += 1
        seq = (seq + 1) & 0xFF
    return bytes(out), np.asarray(slice_ends, np.int64)


class Fleet:
    """N pty robots, paced at the link rate; keeps what was written when.

    Each robot delivers a chunk every 10 ms, as a USB-serial adapter's latency timer does, but
    the robots' timers are not synchronised: robot i writes at phase (i mod PHASES) / PHASES of
    the 10 ms period, so a gateway sees N/PHASES chunks every millisecond rather than all N at
    once.  `phases=1` is the lock-step worst case (every robot's chunk in the same instant).
    """

    def __init__(self, n: int, frames: list[bytes], seconds: float, rate: float = LINK_BYTES_PER_S,
                 phases: int = PHASES):
        self.n = n
        self.rate = rate
        self.seconds = seconds
        self.phases = max(1, int(phases))
        self.step_s = TICK_S / self.phases
        self.steps = int(seconds / TICK_S) * self.phases
        total = int(LINK_BYTES_PER_S * seconds) + 512
        self.masters, self.slaves, self.ports = [], [], []
        for _ in range(n):
            master, slave = os.openpty()
            tty.setraw(slave)
            os.set_blocking(master, False)
            self.masters.append(master)
            self.slaves.append(slave)
            self.ports.append(os.ttyname(slave))
        step = max(1, len(frames) // max(1, n))
        self.streams = [restamped(frames, i * step + i, total) for i in range(n)]
        self.groups = [list(range(g, n, self.phases)) for g in range(self.phases)]
        self.sent_at = np.zeros((self.steps, n), np.int64)   # bytes sent by the end of each step
        self.step_time = np.zeros(self.steps)
        self.max_backlog = np.zeros(n, np.int64)

    def play(self) -> None:
        sent = [0] * self.n
        views = [memoryview(s) for s, _ in self.streams]
        start = time.perf_counter()
        drain_every = 10 * self.phases   # every 100 ms
        for k in range(self.steps):
            delay = start + (k + 1) * self.step_s - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            # the robots of this phase deliver what their link carried since their last chunk
            due = int(((k // self.phases) + 1) * TICK_S * self.rate)
            for i in self.groups[k % self.phases]:
                if sent[i] < due:
                    try:
                        sent[i] += os.write(self.masters[i], views[i][sent[i]:due])
                    except BlockingIOError:
                        pass
                    backlog = due - sent[i]
                    if backlog > self.max_backlog[i]:
                        self.max_backlog[i] = backlog
            self.step_time[k] = time.perf_counter()
            self.sent_at[k] = sent
            if k % drain_every == 0:
                self.drain()
        self.final_sent = list(sent)

    def drain(self) -> None:
        """Read what the sessions send to their robots, so their writes never block."""
        for fd in self.masters:
            try:
                while os.read(fd, 65536):
                    pass
            except (BlockingIOError, OSError):
                pass

    def slice_write_times(self, i: int) -> np.ndarray:
        """perf_counter at which each slice frame of robot i had its last byte written."""
        _, ends = self.streams[i]
        ends = ends[ends <= self.final_sent[i]]
        step = np.searchsorted(self.sent_at[:, i], ends, side="left")
        return self.step_time[np.minimum(step, self.steps - 1)]

    def close(self) -> None:
        for fd in self.masters + self.slaves:
            try:
                os.close(fd)
            except OSError:
                pass


def run_fleet(n: int, frames: list[bytes], seconds: float, ingest_only: bool = False,
              selector: bool = False, rate: float = LINK_BYTES_PER_S, worker_options=(), prefix=(),
              phases: int = PHASES, processes: int = 1) -> dict:
    """One step; `worker_options` go to bench/gateway_worker.py as they are (e.g. --hub);
    `prefix` goes before the worker's command line (e.g. a profiler: py-spy record … --).
    `processes` > 1: that many gateway processes, each serving a contiguous share of the
    robots (one per core: each has its own interpreter lock)."""
    fleet = Fleet(n, frames, seconds, rate, phases)
    options = (
        (["--ingest-only"] if ingest_only else [])
        + (["--selector"] if selector else [])
        + list(worker_options)
    )
    shares = (
        [part.tolist() for part in np.array_split(np.arange(n), max(1, min(processes, n)))]
        if n
        else [[]]
    )
    children = [
        subprocess.Popen(
            [
                *prefix,
                sys.executable,
                "-m",
                "bench.gateway_worker",
                *options,
                *(fleet.ports[i] for i in share),
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for share in shares
    ]
    try:
        for child in children:
            # PIPE
            assert child.stdin is not None and child.stdout is not None and child.stderr is not None
            line = child.stdout.readline()
            if line.strip() != "ready":
                raise RuntimeError(f"gateway worker did not start: {child.stderr.read()[-300:]}")
        time.sleep(0.3)
        feeder_cpu = time.process_time()
        fleet.play()
        feeder_cpu = time.process_time() - feeder_cpu
        end = time.perf_counter() + 1.0
        while time.perf_counter() < end:  # let the sessions finish what was written
            fleet.drain()
            time.sleep(0.05)
        for child in children:  # all stop at once, then each is read
            assert child.stdin is not None
            child.stdin.write("stop\n")
            child.stdin.flush()
        robots, cpu_s, wall_s = [], 0.0, 0.0
        for child in children:
            out, err = child.communicate(timeout=60)
            lines = [x for x in out.splitlines() if x.startswith("{")]
            if not lines:
                raise RuntimeError(
                    f"gateway worker gave no result: {err.strip().splitlines()[-1:]}"
                )
            part = json.loads(lines[-1])
            robots += part["robots"]
            cpu_s += part["cpu_s"]
            wall_s = max(wall_s, part["wall_s"])
        result: dict[str, Any] = {"robots": robots, "cpu_s": cpu_s, "wall_s": wall_s}
    finally:
        for child in children:
            if child.poll() is None:
                child.kill()
                child.wait(10)
        fleet.close()
    latencies, lost, missing = [], 0, 0
    # verdicts a robot got per second of the run: a set-up that keeps ingest in time by
    # starving perception must not pass for one that runs it (see meets_criteria)
    rates = np.array([robot.get("perception_updates", 0) / result["wall_s"] for robot in robots])
    watched = _watch_count(worker_options)
    for i, robot in enumerate(robots):
        written = fleet.slice_write_times(i)
        stored = np.asarray(robot["stored_at"])
        lost += robot["frames_lost"] + robot["frames_corrupt"]
        missing += max(0, len(written) - len(stored))
        k = min(len(written), len(stored))
        latencies.extend(((stored[:k] - written[:k]) * 1000).tolist())
    p50, p99 = percentiles(latencies, (50, 99))
    overrun = int((fleet.max_backlog > BACKLOG_LIMIT).sum())
    return {
        "robots": n,
        "p50_ms": p50,
        "p99_ms": p99,
        "frames_lost": lost,
        "slices_missing": missing,
        "robots_overrun": overrun,
        "max_backlog": int(fleet.max_backlog.max()) if n else 0,
        "slices": len(latencies),
        "perception_hz_min": float(rates[watched:].min()) if n > watched else float("nan"),
        "perception_hz_watched_min": float(rates[:watched].min()) if watched else float("nan"),
        # CPU of the gateway process per robot per streamed second (its idle second of
        # draining is included, so this slightly overstates the streaming cost).
        "cpu_ms_per_robot_s": result["cpu_s"] * 1000 / max(1, n) / seconds,
        # this process (the feeder writing all N ptys) shares the 2 cores with the gateway
        "feeder_cpu_ms_per_robot_s": feeder_cpu * 1000 / max(1, n) / seconds,
    }


def _watch_count(worker_options) -> int:
    """How many robots the worker has a viewer watch (--watch=K): the first K."""
    return next((int(o.split("=", 1)[1]) for o in worker_options if o.startswith("--watch=")), 0)


def meets_criteria(
    res: dict, p99_limit: float, perception_hz: tuple[float, float] = (0.0, 0.0)
) -> bool:
    """Zero loss (no gap, no corrupt frame, no missing slice, no overrun), p99 within the limit,
    and every robot got at least the perception rate its set-up promises: `perception_hz` =
    (for every robot not watched, for the watched ones)."""
    kept = all(
        not hz or not (got < hz)
        for got, hz in (
            (res.get("perception_hz_min", float("nan")), perception_hz[0]),
            (res.get("perception_hz_watched_min", float("nan")), perception_hz[1]),
        )
    )
    return (res["frames_lost"] == 0 and res["slices_missing"] == 0 and res["robots_overrun"] == 0
            and res["p99_ms"] <= p99_limit and kept)


class _NullLink(Link):
    """A Link for a session fed by hand (never started: no thread, no transport)."""

    def __init__(self) -> None:
        super().__init__("bench://null")

    def write(self, data: bytes) -> None:
        pass

    def clock(self) -> float:
        return 0.0


def session_ingest_ms_per_robot_s(stream: bytes, repeats: int) -> list[float]:
    """CPU ms a bare RobotSession.on_bytes needs per robot-second of full link rate."""
    from backend.session import RobotSession

    chunks = [stream[i:i + 115] for i in range(0, len(stream), 115)]  # 10 ms at 115200 baud
    link_seconds = len(stream) / LINK_BYTES_PER_S
    out = []
    for _ in range(repeats):
        session = RobotSession(_NullLink())
        start = time.process_time()
        for k, chunk in enumerate(chunks):
            session.on_bytes(chunk, k * TICK_S)
        out.append((time.process_time() - start) * 1000 / link_seconds)
    return out


def run(ctx: Context) -> None:
    try:
        import serial  # noqa: F401

        from backend.gateway import Gateway  # noqa: F401
    except ImportError as exc:
        raise NotAvailable(f"gateway or serial link: {exc}") from None
    r = ctx.result
    stream, source = capture(30.0)
    frames = [stream[a:b] for a, b in frame_spans(stream)]
    seconds = ctx.pick(2.0, 5.0)
    p99_limit = 5.0

    # Where a robot's CPU goes: the same N robots idle, ingesting only, and in full.
    n_cost = ctx.pick(5, 10)
    costs = {}
    for label, ingest_only, rate in (
        ("idle_link", True, 0),
        ("idle_link_with_perception", False, 0),
        ("ingest_only", True, LINK_BYTES_PER_S),
        ("full", False, LINK_BYTES_PER_S),
    ):
        ctx.log(f"cost per robot: {label}, {n_cost} robots")
        runs = [run_fleet(n_cost, frames, seconds, ingest_only, rate=rate)["cpu_ms_per_robot_s"]
                for _ in range(ctx.pick(1, 2))]
        costs[label] = r.metric(f"cpu_ms_per_robot_s_{label}", runs, "ms/s").median
    r.metric(
        "cpu_ms_per_robot_s_session_on_bytes_only",
        session_ingest_ms_per_robot_s(stream, ctx.pick(3, 5)),
        "ms/s",
    )
    projected = r.exact("projected_max_robots_one_core", 1000.0 / costs["full"], "robots")
    r.note(
        f"per robot at full link rate: {costs['full']:.1f} ms of CPU per second in full — of which "
        "an idle "
        f"link (thread polling every 5 ms, 10 ms ticks) {costs['idle_link']:.1f}, perception on an "
        "idle "
        f"store {costs['idle_link_with_perception'] - costs['idle_link']:.1f}, ingest "
        f"{costs['ingest_only'] - costs['idle_link']:.1f}, perception on live data "
        f"{costs['full'] - costs['ingest_only']:.1f}; one interpreter lock ≈ one core → ≈ "
        f"{projected.median:.0f} robots at most"
    )

    steps = ctx.pick([1, 5, 10], [1, 5, 10, 20, 30, 50, 75, 100, 125, 150])
    # name: (ingest only, one selector thread instead of a thread per link, worker options,
    #        perception Hz every robot must get — (not watched, watched); PERCEPTION_KEPT of
    #        the promised 1 / period, which covers a run's first and last partial periods)
    full_rate, floor_1hz = PERCEPTION_KEPT / 0.1, PERCEPTION_KEPT / 1.0
    modes = {
        "full": (False, False, (), (full_rate, 0)),
        "ingest_only": (True, False, (), (0, 0)),
        "selector_full": (False, True, (), (full_rate, 0)),
        "selector_ingest_only": (True, True, (), (0, 0)),
        # the shipped shared-I/O gateway: Gateway(hub=LinkHub(...)), backend/links/hub.py
        "hub_ingest_only": (True, False, HUB_OPTIONS, (0, 0)),
        "hub_perception_1hz": (
            False,
            False,
            HUB_OPTIONS + ("--perception-period=1.0",),
            (floor_1hz, 0),
        ),
        "hub_full": (False, False, HUB_OPTIONS, (full_rate, 0)),
        # perception on demand: full rate for the 5 robots a viewer watches, a 1 s floor for the
        # rest
        "hub_on_demand": (
            False,
            False,
            HUB_OPTIONS + ("--perception-idle-period=1.0", "--watch=5"),
            (floor_1hz, full_rate),
        ),
        # one hub gateway process per core (issue 18): the robots split between them
        "hub_full_per_core": (False, False, HUB_OPTIONS, (full_rate, 0)),
    }
    per_core = max(1, os.cpu_count() or 1)
    rows, best = [], {}
    for mode, (ingest_only, selector, worker_options, perception_hz) in modes.items():
        best[mode] = 0
        processes = per_core if mode.endswith("_per_core") else 1
        for n in steps:
            ctx.log(
                f"{mode}: {n} robots for {seconds:g} s"
                + (f" in {processes} processes" if processes > 1 else "")
            )
            res = run_fleet(
                n,
                frames,
                seconds,
                ingest_only,
                selector,
                worker_options=worker_options,
                processes=processes,
            )
            met = meets_criteria(res, p99_limit, perception_hz)
            rows.append({"mode": mode, **res, "meets all": met})
            if not met:
                break
            best[mode] = n
    r.table("robots stepped", rows)
    # The same step with every robot's chunk in the same instant: how much the spread matters.
    lockstep_n = best.get("hub_ingest_only", 0)
    if lockstep_n:
        ctx.log(f"hub_ingest_only in lock-step: {lockstep_n} robots")
        res = run_fleet(lockstep_n, frames, seconds, True, worker_options=HUB_OPTIONS, phases=1)
        r.exact("hub_ingest_only_lockstep_p99_ms", res["p99_ms"], "ms")
        r.note(
            f"lock-step (all {lockstep_n} robots' chunks written in the same instant, hub, ingest "
            "only): "
            f"p99 {res['p99_ms']:.2f} ms, "
            f"{'meets' if meets_criteria(res, p99_limit) else 'misses'} the criteria"
        )
    for mode in best:
        r.exact(f"max_robots_{mode}", best[mode], "robots")
    if best.get("hub_full"):
        scale = r.exact(
            "per_core_over_one_process_full", best["hub_full_per_core"] / best["hub_full"], "×"
        )
        r.goal(
            f"{per_core} gateway processes (one per core) serve ≥ {per_core}× the robots with full "
            "perception "
            f"of one (hub, 10–20 Hz)",
            scale.median,
            per_core,
            True,
            "×",
        )
    budget = 1000.0 * per_core / max(1, best.get("hub_full_per_core", 0) or 1)
    r.note(
        f"per-robot CPU budget with full perception: {costs['full']:.1f} ms of CPU per "
        "robot-second measured "
        f"(cpu_ms_per_robot_s_full, thread per link); the {per_core} cores give "
        f"{1000.0 * per_core:.0f} ms per second, so the per-core best of "
        f"{best.get('hub_full_per_core', 0)} robots "
        f"leaves each {budget:.0f} ms/s of wall-clock CPU (gateway + this feeder + other load)"
    )
    full_rows = [row for row in rows if row["mode"] == "full"]
    at_best = next((row for row in full_rows if row["robots"] == best["full"]), None)
    if at_best:
        r.exact("p99_ms_at_max", at_best["p99_ms"], "ms")
        r.exact("p50_ms_at_max", at_best["p50_ms"], "ms")
    r.note(
        f"streams: {source}, paced at {LINK_BYTES_PER_S} B/s per robot in {TICK_S * 1000:.0f} ms "
        "chunks, "
        f"{PHASES} chunk phases 1 ms apart, {seconds:g} s per step; criteria: zero loss, p99 ≤ "
        f"{p99_limit:g} ms "
        f"and every robot's perception at ≥ {PERCEPTION_KEPT:.0%} of its set-up's rate (10 Hz "
        "full, 1 Hz "
        f"floor; perception_hz_* columns: the slowest robot); the largest N stepped that met all"
    )
    # The goal is for a gateway as shipped: perception on (every 100 ms, 1 s on the hub, or on
    # demand with a 1 s floor);
    # the ingest-only and bare-selector modes are the bench's own probes of where time goes.
    shipped = [m for m in ("full", "hub_full", "hub_perception_1hz", "hub_on_demand") if m in best]
    top = max(shipped, key=lambda m: best[m])  # ties: the first listed (the most perception)
    described = {
        "full": "Gateway(), a thread per link, perception 10–20 Hz",
        "hub_full": "Gateway(hub=LinkHub(tick_period_s=0.02)), perception 10–20 Hz",
        "hub_perception_1hz": "Gateway(hub=LinkHub(tick_period_s=0.02), perception_period_s=1.0)",
        "hub_on_demand": "Gateway(hub=LinkHub(tick_period_s=0.02), perception_idle_period_s=1.0), "
                         "5 watched",
    }
    r.goal(
        "≥ 100 robots at full link rate, zero loss, p99 ≤ 5 ms, perception kept (best shipped "
        f"set-up: {top}: "
        f"{described[top]})",
        best[top],
        100,
        True,
        "robots",
    )
