"""`python -m bench` — mirrorscan's benchmarks against the paper and naive baselines.

    python -m bench                       every benchmark (several minutes)
    python -m bench --quick               the fast subset with small sizes (under a minute)
    python -m bench --only decode,wire    just these (comma-separated; --quick shrinks them)
    python -m bench --json out.json       machine-readable results as well
    python -m bench --markdown docs/performance.md
                                          put the results between the bench markers of that file

docs/performance.md explains every figure, its baseline and its goal.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from . import claims, report
from .measure import machine
from .suite import BENCHMARKS, run_one, select


def parse_args(argv):
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__.split("\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="benchmarks: " + ", ".join(BENCHMARKS))
    ap.add_argument(
        "--quick", action="store_true", help="small sizes and few repeats (under a minute)"
    )
    ap.add_argument("--only", metavar="NAMES", help="comma-separated benchmarks to run")
    ap.add_argument("--json", metavar="FILE", help="write the results as JSON")
    ap.add_argument(
        "--markdown",
        metavar="FILE",
        help="write the results as Markdown (spliced between "
        f"{report.BEGIN_MARK} and {report.END_MARK} if FILE has them)",
    )
    ap.add_argument("--list", action="store_true", help="list the benchmarks and exit")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    if args.list:
        for name, (_, title) in BENCHMARKS.items():
            print(f"{name:<12} {title}")
        return 0
    try:
        names = select(args.only, args.quick)
    except ValueError as exc:
        print(f"bench: {exc}", file=sys.stderr)
        return 2
    info = machine()
    when = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    print(f"bench: {len(names)} benchmark(s) on {report.machine_line(info)}", flush=True)
    results = []
    for name in names:
        print(f"bench: {name} …", flush=True)
        result = run_one(
            name, args.quick, log=lambda text, n=name: print(f"  [{n}] {text}", flush=True)
        )
        results.append(result)
    print()
    print(report.text(results, info, args.quick))
    for line in claims.compare(results):
        print(line)
    try:
        if args.json:
            Path(args.json).write_text(
                report.to_json(results, info, args.quick, when) + "\n", encoding="utf-8"
            )
        if args.markdown:
            path = Path(args.markdown)
            generated = report.markdown(results, info, args.quick, when)
            old = path.read_text(encoding="utf-8") if path.exists() else ""
            path.write_text(
                report.splice(old, generated) if old else generated + "\n", encoding="utf-8"
            )
    except OSError as exc:
        print(
            f"bench: cannot write results: {exc.strerror or exc} ({exc.filename})", file=sys.stderr
        )
        return 1
    return 1 if any(r.status == "failed" for r in results) else 0


def run_cli() -> int:
    try:
        return main()
    except BrokenPipeError:  # output piped into `head` and cut: not an error of the bench
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except KeyboardInterrupt:
        print("bench: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(run_cli())
