"""Rendering results: plain text for the terminal, Markdown for docs/performance.md, JSON."""
from __future__ import annotations

import json

from .measure import Goal, Result, Stat, fmt

BEGIN_MARK = "<!-- bench:begin -->"
END_MARK = "<!-- bench:end -->"


def machine_line(machine: dict) -> str:
    load = "/".join(str(x) for x in machine.get("load_average", [])) or "?"
    return (f"{machine['cpu']}, {machine['cores']} cores ({machine['cores_usable']} usable), "
            f"load {load}; {machine['os']}; Python {machine['python']}, numpy {machine['numpy']}, "
            f"pyserial {machine.get('pyserial', '?')}, PySide6 {machine.get('PySide6', '?')}, "
            f"pyqtgraph {machine.get('pyqtgraph', '?')}; code at {machine.get('commit', '?')}")


def _goal_line(g) -> str:
    mark = "MET" if g.met else "NOT MET"
    return f"goal {g.text}: measured {fmt(g.measured)}{(' ' + g.unit) if g.unit else ''} — {mark}"


def text(results: list[Result], machine: dict, quick: bool) -> str:
    lines = [
        f"mirrorscan bench ({'quick' if quick else 'full'} run)",
        "machine: " + machine_line(machine),
        "",
    ]
    for r in results:
        lines.append(
            f"== {r.name}: {r.title} ({r.seconds:.1f} s, load {r.load_before} → {r.load_after})"
        )
        if r.status != "ok":
            lines.append(f"   {r.status}: {r.reason}")
        for key, stat in r.metrics.items():
            lines.append(f"   {key:<34} {stat.text()}")
        for key, rows in r.tables.items():
            lines.append(f"   table {key}:")
            lines.extend("     " + line for line in _table_text(rows))
        for g in r.goals:
            lines.append("   " + _goal_line(g))
        for n in r.notes:
            lines.extend("   note: " + part for part in n.rstrip().splitlines())
        lines.append("")
    return "\n".join(lines)


def _cell(v) -> str:
    if isinstance(v, Stat):
        return v.text()
    if isinstance(v, float):
        return fmt(v)
    return str(v)


def _table_text(rows: list[dict]) -> list[str]:
    if not rows:
        return []
    keys = list(rows[0])
    cells = [[_cell(row.get(k, "")) for k in keys] for row in rows]
    widths = [max(len(k), *(len(c[i]) for c in cells)) for i, k in enumerate(keys)]
    out = ["  ".join(k.ljust(w) for k, w in zip(keys, widths, strict=False))]
    out += ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=False)) for row in cells]
    return out


def markdown(results: list[Result], machine: dict, quick: bool, when: str) -> str:
    out = [f"Run: `python -m bench{' --quick' if quick else ''}` at {when}.", "",
           f"Machine: {machine_line(machine)}.", ""]
    goals = [(r, g) for r in results for g in r.goals]
    if goals:
        out += ["| benchmark | goal | measured | met |", "|---|---|---|---|"]
        for r, g in goals:
            unit = f" {g.unit}" if g.unit else ""
            out.append(
                f"| {r.name} | {g.text} | {fmt(g.measured)}{unit} | {'yes' if g.met else '**no**'} "
                "|"
            )
        out.append("")
    for r in results:
        out += [
            f"### {r.name} — {r.title}",
            "",
            f"{r.seconds:.0f} s; machine load (1-min average) {r.load_before} → {r.load_after}.",
            "",
        ]
        if r.status != "ok":
            out += [f"*{r.status}: {r.reason}*", ""]
        if r.metrics:
            out += ["| figure | median [min … max, repeats] | IQR |", "|---|---|---|"]
            for key, s in r.metrics.items():
                iqr = "—" if s.n == 1 else f"{fmt(s.q1)} … {fmt(s.q3)}"
                out.append(f"| {key} | {s.text()} | {iqr} |")
            out.append("")
        for key, rows in r.tables.items():
            if not rows:
                continue
            keys = list(rows[0])
            out += [f"*{key}*", "", "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
            out += ["| " + " | ".join(_cell(row.get(k, "")) for k in keys) + " |" for row in rows]
            out.append("")
        notes = [n for n in r.notes if "Traceback" not in n]
        if notes:
            out += [f"- {n}" for n in notes] + [""]
    return "\n".join(out)


def to_json(results: list[Result], machine: dict, quick: bool, when: str) -> str:
    def default(v):
        if isinstance(v, Stat):
            return v.as_dict()
        return str(v)
    doc = {"when": when, "quick": quick, "machine": machine,
           "benchmarks": {r.name: r.as_dict() for r in results}}
    return json.dumps(doc, indent=2, default=default, allow_nan=True)


def splice(document: str, generated: str) -> str:
    """``document`` with the text between the bench markers replaced by ``generated``."""
    start, end = document.find(BEGIN_MARK), document.find(END_MARK)
    if start < 0 or end < start:
        return document.rstrip() + f"\n\n{BEGIN_MARK}\n{generated}\n{END_MARK}\n"
    return document[: start + len(BEGIN_MARK)] + "\n" + generated + "\n" + document[end:]


def _stat_or_value(v):
    if isinstance(v, dict) and {"median", "q1", "q3", "min", "max", "n", "unit"} <= set(v):
        return Stat(v["median"], v["q1"], v["q3"], v["min"], v["max"], v["n"], v["unit"])
    return v


def from_json(doc: dict) -> tuple[list[Result], dict, bool, str]:
    """A saved run (`--json`) back as (results, machine, quick, when) for `markdown`/`text`."""
    results = []
    for d in doc["benchmarks"].values():
        results.append(
            Result(
                d["name"],
                d["title"],
                d["status"],
                d["reason"],
                metrics={k: _stat_or_value(v) for k, v in d["metrics"].items()},
                goals=[
                    Goal(g["text"], g["measured"], g["target"], g["higher_is_better"], g["unit"])
                    for g in d["goals"]
                ],
                notes=list(d["notes"]),
                tables={
                    k: [{c: _stat_or_value(v) for c, v in row.items()} for row in rows]
                    for k, rows in d["tables"].items()
                },
                seconds=d["seconds"],
                load_before=d["load_before"],
                load_after=d["load_after"],
            )
        )
    return results, doc["machine"], doc["quick"], doc["when"]


def main(argv=None) -> int:
    """`python -m bench.report RUN.json --markdown FILE`: a saved run into FILE's bench markers."""
    import argparse
    import sys
    from pathlib import Path

    ap = argparse.ArgumentParser(prog="python -m bench.report", description=main.__doc__)
    ap.add_argument("run", help="results written by python -m bench --json")
    ap.add_argument("--markdown", metavar="FILE", required=True)
    args = ap.parse_args(argv)
    try:
        generated = markdown(*from_json(json.loads(Path(args.run).read_text(encoding="utf-8"))))
        path = Path(args.markdown)
        old = path.read_text(encoding="utf-8") if path.exists() else ""
        path.write_text(splice(old, generated) if old else generated + "\n", encoding="utf-8")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        print(f"bench.report: cannot use {args.run}: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
