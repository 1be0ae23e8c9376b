"""Summarise a py-spy raw profile: where each thread spends its samples.

    py-spy record -f raw -o prof.txt --subprocesses -- python -m bench --quick --only latency
    python -m bench.pyspy_summary prof.txt [--top 25] [--match backend/]

For every thread (named by the outermost frame that says what it runs: a link loop, the
frame pump, the main program) it prints its share of the samples and the functions with
the most *inclusive* samples (the function or anything it called), optionally only those
whose text contains ``--match``.  py-spy itself is a bench-only tool: `pip install -e .[bench]`.
"""
from __future__ import annotations

import argparse
import collections
import sys

THREAD_HINTS = ("Link._run", "FramePump._run", "selector_loop", "_run_module_as_main", "Thread.run")


def thread_of(frames: list[str]) -> str:
    for hint in THREAD_HINTS:
        for frame in frames:
            if frame.startswith(hint):
                return frame.split(" (")[0]
    return frames[0].split(" (")[0] if frames else "?"


def summarise(lines, top: int, match: str | None) -> str:
    per_thread: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    totals: collections.Counter = collections.Counter()
    for line in lines:
        stack, _, count = line.rstrip("\n").rpartition(" ")
        try:
            n = int(count)
        except ValueError:
            continue  # a frame name with a space and no count: not a sample line
        frames = stack.split(";") if stack else []
        thread = thread_of(frames) if frames else "(no Python frame: native or idle)"
        totals[thread] += n
        for frame in set(frames):
            if match is None or match in frame:
                per_thread[thread][frame] += n
    all_samples = sum(totals.values()) or 1
    out = []
    for thread, n in totals.most_common():
        out.append(f"== {thread}: {n} samples ({100 * n / all_samples:.0f} %)")
        for frame, c in per_thread[thread].most_common(top):
            out.append(f"  {100 * c / n:5.1f} %  {frame}")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.pyspy_summary")
    ap.add_argument("profile", help="py-spy record -f raw output")
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--match", help="only frames whose text contains this (e.g. backend/)")
    args = ap.parse_args(argv)
    try:
        with open(args.profile, encoding="utf-8", errors="replace") as f:
            text = summarise(f, args.top, args.match)
    except OSError as exc:
        print(f"pyspy_summary: cannot read {args.profile}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
