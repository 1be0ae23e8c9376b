"""The true minimum clearance of the README's autonomous run over seeds 0–9.

    python -m bench.clearance [--seeds 0-9] [--markdown docs/perception-control.md]

Runs ``mirrorscan --headless --duration 30 --speed max --autonomous --goal 4,0 --seed N``
for each seed (the simulator's ground truth: footprint-to-obstacle distance) and prints a
table; with ``--markdown`` it replaces the table between the markers
``<!-- clearance:begin -->`` and ``<!-- clearance:end -->`` in that file, so the docs and a
rerun agree.
"""
from __future__ import annotations

import argparse
import json
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

COMMAND = ["--headless", "--duration", "30", "--speed", "max", "--autonomous", "--goal", "4,0"]
BEGIN, END = "<!-- clearance:begin -->", "<!-- clearance:end -->"


def run_seed(seed: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "auto.json"
        subprocess.run(
            [
                sys.executable,
                "-m",
                "app.main",
                *COMMAND,
                "--seed",
                str(seed),
                "--report",
                str(report),
            ],
            check=True,
            capture_output=True,
            text=True,
            timeout=600,
        )
        data = json.loads(report.read_text())
    auto = data["autonomy"]
    reached = any(t["reason"] == "goal reached" for t in auto["transitions"])
    return {
        "seed": seed,
        "min_clearance_m": auto["min_clearance_m"],
        "seen_m": auto["min_seen_clearance_m"],
        "collisions": auto["collision_count"],
        "goal": reached,
        "final_mode": auto["final_mode"],
        "stuck": auto["stuck"],
        "distance_m": auto["distance_m"],
    }


def table(rows: list[dict]) -> str:
    lines = [
        "| seed | true min clearance (m) | seen (m) | collisions | goal reached | final mode | "
        "distance (m) |",
        "|---:|---:|---:|---:|:---:|:---|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['seed']} | {r['min_clearance_m']} | {r['seen_m']} | {r['collisions']} | "
            f"{'yes' if r['goal'] else 'no'} | "
            f"{r['final_mode']}{' (' + r['stuck'] + ')' if r['stuck'] else ''} "
            f"| {r['distance_m']} |"
        )
    worst = min(r["min_clearance_m"] for r in rows if r["min_clearance_m"] is not None)
    lines.append("")
    lines.append(
        f"Worst over seeds {rows[0]['seed']}–{rows[-1]['seed']}: **{worst:.3f} m** "
        f"(`mirrorscan {' '.join(COMMAND)} --seed N`; `python -m bench.clearance`, "
        f"{time.strftime('%Y-%m-%d', time.gmtime())}, Python {platform.python_version()} on "
        f"{platform.machine()}; "
        f"simulated time, deterministic per seed: the figures do not depend on the machine)."
    )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m bench.clearance", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--seeds", default="0-9", help="a range A-B (default 0-9)")
    parser.add_argument(
        "--markdown", type=Path, help="update the table between the markers in this file"
    )
    args = parser.parse_args(argv)
    m = re.fullmatch(r"(\d+)-(\d+)", args.seeds)
    if not m or int(m[1]) > int(m[2]):
        parser.error(f"--seeds takes a range like 0-9, got {args.seeds!r}")
    rows = []
    for seed in range(int(m[1]), int(m[2]) + 1):
        rows.append(run_seed(seed))
        print(f"seed {seed}: {rows[-1]}", file=sys.stderr)
    text = table(rows)
    print(text)
    if args.markdown:
        doc = args.markdown.read_text()
        if BEGIN not in doc or END not in doc:
            parser.error(f"{args.markdown} has no {BEGIN} … {END} markers")
        head, rest = doc.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        args.markdown.write_text(f"{head}{BEGIN}\n{text}\n{END}{tail}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
