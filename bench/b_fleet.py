"""Fleet bench: robots served by 1 and by 2 gateway processes on Zenoh, what Zenoh costs per
robot, and how late a verdict reaches a terminal over Zenoh.

    python -m bench.b_fleet [--steps 4,8,12,16,20,24] [--seconds 6] [--out FILE.json]

Set-up: K `mirrorscan-gateway` processes (python -m backend.fleet.gateway) on localhost, each
serving N/K robots, publishing at 10 Hz; this process is the terminal: one `FleetClient` with
two robots open (every topic, as a window showing them) and every robot's state subscribed
(an overview: docs/fleet.md, "A plan for 1 000 robots"). The robots are
`replay://` of one 40 s capture of the demo robot (recorded first with --headless --capture)
at real time: the gateway decodes, reconstructs and runs perception as for a real robot, and
no simulator shares its CPU (a sim:// robot costs ≈ 4× as much, nearly all simulation).

A step of N robots passes ("served") when, over the measured window, every robot
* keeps real time: its link clock advanced by ≥ 95 % of the wall time;
* lost nothing on its link (frames_lost = frames_corrupt = 0 in its state);
* kept perception: ≥ 80 % of its 10 verdicts per second; and
* lost nothing on the way to the terminal: no state document missing (their sequence
  numbers have no gap; points and perception travel the same way, for the watched robots).
N is stepped up until a step fails; the largest N that passed is the figure, for K = 1, 2
(the two alternate at each N, and each step records the machine's load average: on a shared
machine the other load matters as much as the code).

Also: the gateways' CPU (utime + stime from /proc) per robot, the bytes per second per
robot by topic as received, and verdict → terminal (the gateway's perf_counter when the
verdict was published, carried in the perception document, to its arrival here: both
CLOCK_MONOTONIC on Linux) p50 / p99 at the largest served N of K = 1. The in-process path
has no such hop (the window's pump reads the verdict from the session itself).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
TICKS = os.sysconf("SC_CLK_TCK")
WATCHED = 2  # robots the terminal has open with every topic; the others: state only


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS


def run_step(n: int, k: int, seconds: float, workdir: Path, link: str) -> dict:
    from backend.fleet.client import FleetClient

    names = [f"r{i:03d}" for i in range(n)]
    groups = [names[i::k] for i in range(k)]
    ports, procs = [], []
    for g, group in enumerate(groups):
        port = _port()
        path = workdir / f"gw{g}.toml"
        lines = ['fleet = "bench"', f'gateway = "gw{g}"', f'listen = ["tcp/127.0.0.1:{port}"]']
        for name in group:
            lines += ["[[robot]]", f'name = "{name}"', f'link = "{link}"']
        path.write_text("\n".join(lines) + "\n")
        ports.append(port)
        procs.append(
            subprocess.Popen(
                [sys.executable, "-m", "backend.fleet.gateway", str(path)],
                cwd=ROOT,
                stderr=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
            )
        )
    uri = "zenoh://" + ",".join(f"127.0.0.1:{p}" for p in ports) + "/bench"
    try:
        with FleetClient(uri) as client:
            if not client.wait_for(lambda c: len(c.robots()) == n, 90.0):
                return {
                    "n": n,
                    "k": k,
                    "served": False,
                    "why": f"only {len(client.robots())} robots came up",
                }
            # the shown robots fully (as a window has them), every robot's state (an overview)
            sessions = [client.connect(u) for u in client.robot_uris()[:WATCHED]]
            sizes: dict[str, dict] = {s.name: {} for s in sessions}
            latencies: list[float] = []
            for s in sessions:  # count bytes per topic as they arrive, and the verdict hop
                _instrument(s, sizes[s.name], latencies)
            overview = _Overview()
            states = client.zenoh.declare_subscriber("mirrorscan/bench/*/state", overview.on_state)
            time.sleep(2.0)  # settle: subscriptions in place, first documents in
            begin = overview.mark()
            cpu0 = sum(_cpu_s(p.pid) for p in procs)
            for d in sizes.values():
                for counter in d.values():
                    counter[0] = 0
            del latencies[:]
            time.sleep(seconds)
            cpu = sum(_cpu_s(p.pid) for p in procs) - cpu0
            end = overview.mark()
            states.undeclare()
            worst_rt, worst_verdicts, worst_rate, gaps, lost = 1e9, 1e9, 1e9, 0, 0
            for name in names:
                a, b = begin.get(name), end.get(name)
                if a is None or b is None or b["mono"] <= a["mono"]:
                    worst_rt = worst_verdicts = worst_rate = 0.0
                    continue
                wall = b["mono"] - a["mono"]
                worst_rt = min(worst_rt, (b["t"] - a["t"]) / wall)
                worst_rate = min(worst_rate, (b["docs"] - a["docs"]) / wall)
                link_s = max(b["stats_t"] - a["stats_t"], 1e-9)
                worst_verdicts = min(
                    worst_verdicts, (b["verdicts"] - a["verdicts"]) / link_s / 10.0
                )
                gaps += b["gaps"] - a["gaps"]
                lost += b["lost"] - a["lost"]
            topics: dict[str, float] = {}
            for per_robot in sizes.values():
                for topic, counter in per_robot.items():
                    topics[topic] = topics.get(topic, 0.0) + counter[0] / seconds / len(sizes)
            served = worst_rt >= 0.95 and lost == 0 and gaps == 0 and worst_verdicts >= 0.8
            lat = np.array(latencies) * 1000.0
            return {
                "n": n,
                "k": k,
                "served": bool(served),
                "worst_realtime": round(worst_rt, 3),
                "worst_state_rate_hz": round(worst_rate, 2),
                "state_documents_lost": int(gaps),
                "worst_verdict_rate": round(worst_verdicts, 3),
                "frames_lost": int(lost),
                "gateway_cpu_per_robot_pct": round(100.0 * cpu / seconds / n, 2),
                "bytes_per_s_per_watched_robot": {t: round(v) for t, v in sorted(topics.items())},
                "verdict_to_terminal_ms_p50_p99": [
                    round(float(np.percentile(lat, q)), 2) for q in (50, 99)
                ]
                if len(lat)
                else None,
            }
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


class _Overview:
    """Every robot's state documents: link clock, count, sequence gaps, verdicts, frame loss."""

    def __init__(self):
        self.robots: dict[str, dict] = {}
        self._lock = threading.Lock()

    def on_state(self, sample) -> None:
        name = str(sample.key_expr).split("/")[2]
        state = json.loads(sample.payload.to_bytes())
        with self._lock:
            r = self.robots.setdefault(
                name, {"docs": 0, "gaps": 0, "seq": None, "verdicts": 0, "stats_t": 0.0, "lost": 0}
            )
            if r["seq"] is not None and state["seq"] > r["seq"] + 1:
                r["gaps"] += state["seq"] - r["seq"] - 1
            r["seq"], r["docs"], r["t"], r["mono"] = (
                state["seq"],
                r["docs"] + 1,
                state["t"],
                time.monotonic(),
            )
            stats = state.get("stats")
            if stats:  # the full documents, once a second
                r["verdicts"], r["stats_t"] = stats["perception_updates"], state["t"]
                r["lost"] = stats["frames_lost"] + stats["frames_corrupt"]

    def mark(self) -> dict[str, dict]:
        with self._lock:
            return {name: dict(r) for name, r in self.robots.items()}


def baseline(n: int, seconds: float, link: str) -> dict:
    """The same robots in a plain `Gateway` (no Zenoh) in a child process: its CPU per robot."""
    code = (
        "import os, sys, time\n"
        "from backend.gateway import Gateway\n"
        "n, seconds, link = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3]\n"
        "with Gateway() as g:\n"
        "    for _ in range(n): g.connect(link)\n"
        "    time.sleep(2.0); c0 = os.times(); w0 = time.monotonic()\n"
        "    time.sleep(seconds); c1 = os.times(); w = time.monotonic() - w0\n"
        "    print((c1.user - c0.user + c1.system - c0.system) / w / n)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(n), str(seconds), link],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    return {
        "n": n,
        "plain_gateway_cpu_per_robot_pct": round(100.0 * float(out.stdout.split()[-1]), 2),
    }


def record_capture(path: Path) -> None:
    subprocess.run(
        [
            sys.executable,
            "-m",
            "app.main",
            "--headless",
            "--link",
            "sim://demo",
            "--duration",
            "40",
            "--speed",
            "max",
            "--capture",
            str(path),
        ],
        cwd=ROOT,
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        timeout=600,
    )


def _instrument(session, sizes: dict, latencies: list) -> None:
    """Wrap the session's per-topic handlers to count payload bytes (and the verdict hop)."""
    for topic in ("points", "planar", "perception", "state", "events"):
        sizes[topic] = [0]
    original = session._guard

    def guard(topic, fn, sample):
        sizes[topic][0] += len(sample.payload.to_bytes())
        original(topic, fn, sample)
        if topic == "perception" and session.perception_verdict_at is not None:
            latencies.append(session.perception_received_at - session.perception_verdict_at)

    session._guard = guard
    session.stop()  # re-subscribe with the wrapped handler
    session.start()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m bench.b_fleet", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--steps", default="4,8,12,16,20,24,28,32")
    parser.add_argument("--seconds", type=float, default=6.0)
    parser.add_argument("--out", metavar="FILE.json")
    args = parser.parse_args(argv)
    steps = [int(s) for s in args.steps.split(",")]
    results, best = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        capture = Path(tmp) / "demo.bin"
        record_capture(capture)
        link = f"replay://{capture}"
        plain = baseline(steps[0], args.seconds, link)
        print(json.dumps(plain), flush=True)
        # K = 1 and K = 2 alternate at each N, so both see the same machine (its other load
        # drifts over minutes); each series stops at its first failed step
        failed: set[int] = set()
        for n in steps:
            for k in (1, 2):
                if k in failed or n < k:
                    continue
                result = run_step(n, k, args.seconds, Path(tmp), link)
                result["load_average_1min"] = os.getloadavg()[0]
                results.append(result)
                print(json.dumps(result), flush=True)
                if result["served"]:
                    best[k] = n
                else:
                    failed.add(k)
            if failed == {1, 2}:
                break
    summary = {
        "machine": f"{platform.node()} {platform.machine()}, {os.cpu_count()} cores",
        "served_1_gateway": best.get(1, 0),
        "served_2_gateways": best.get(2, 0),
        "ratio": round(best.get(2, 0) / best[1], 2) if best.get(1) else None,
        "baseline": plain,
        "steps": results,
    }
    print(json.dumps({k: v for k, v in summary.items() if k != "steps"}))
    if args.out:
        Path(args.out).write_text(json.dumps(summary, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
