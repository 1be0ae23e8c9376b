"""Compare two `python -m bench --json` results: the before/after table of docs/performance.md.

    python -m bench.compare before.json after.json [--only reconstruct,latency] [--all]

Prints a Markdown table of every figure present in both runs (median [min … max]) with
after/before.  By default only figures whose median moved by more than 10 % are listed
(`--all` lists every figure).  The two runs' machines and loads are printed above the table:
a ratio between runs taken at different loads is weaker evidence than a same-run ratio.
"""
from __future__ import annotations

import argparse
import json
import sys

from .measure import Stat
from .report import machine_line


def load(path: str) -> dict:
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def stat(d: dict) -> Stat:
    return Stat(d["median"], d["q1"], d["q3"], d["min"], d["max"], d["n"], d["unit"])


def table(before: dict, after: dict, only: set[str] | None, everything: bool) -> list[str]:
    rows = ["| benchmark | figure | before | after | after / before |", "|---|---|---|---|---|"]
    for name, b in before["benchmarks"].items():
        a = after["benchmarks"].get(name)
        if a is None or (only and name not in only):
            continue
        for key, bm in b["metrics"].items():
            am = a["metrics"].get(key)
            if am is None:
                continue
            ratio = am["median"] / bm["median"] if bm["median"] else float("nan")
            if not everything and abs(ratio - 1) <= 0.10:
                continue
            rows.append(f"| {name} | {key} | {stat(bm).text()} | {stat(am).text()} | {ratio:.2f} |")
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.compare")
    ap.add_argument("before")
    ap.add_argument("after")
    ap.add_argument("--only", help="comma-separated benchmarks")
    ap.add_argument("--all", action="store_true", help="list unchanged figures too")
    args = ap.parse_args(argv)
    try:
        before, after = load(args.before), load(args.after)
    except (OSError, ValueError, KeyError) as exc:
        print(f"bench.compare: cannot read the results: {exc}", file=sys.stderr)
        return 1
    only = {n.strip() for n in args.only.split(",")} if args.only else None
    print(f"Before: {before['when']} — {machine_line(before['machine'])}.  ")
    print(f"After: {after['when']} — {machine_line(after['machine'])}.")
    print()
    print("\n".join(table(before, after, only, args.all)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
