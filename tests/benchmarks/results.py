"""Write docs/results.md (and the README's results table) from the benchmarks' JSON records.

    python -m tests.benchmarks.results [--results tests/benchmarks/results]
        [--out docs/results.md] [--readme README.md] [--check]

Every ``*.json`` in the results folder is one benchmark run written by a benchmark's
``--json`` option (``tests/benchmarks/record.py``: the command line, the machine and the
headline figures). Each becomes one section of docs/results.md: the command, the machine
(CPU count and load average at the end of the run), then a table of its figures. Figures
marked ``readme`` also go to the table between ``<!-- results:begin -->`` and
``<!-- results:end -->`` in the README, each next to its command. ``--check`` writes
nothing and exits 1 when a file would change. ``bash tests/benchmarks/run_all.sh`` reruns
every benchmark and then this script.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
RESULTS = Path("tests/benchmarks/results")
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
REQUIRED = ("benchmark", "title", "command", "machine", "figures")
# sections in this order (a record's "benchmark"); any other benchmark follows, by name
ORDER = (
    "bench_choreo",
    "eval_ballroom",
    "eval_motion",
    "eval_beats",
    "bench_beats",
    "bench_live",
    "bench_outputs",
    "eval_live",
    "pool_live_gaps",
    "fault_live",
    "soak_live",
    "eval_live_motion",
    "bench_render",
    "bench_democorpus",
    "eval_demo_sync",
)


class ResultsError(ValueError):
    """A record that cannot be used; the message names the file."""


def load_record(path: Path) -> dict:
    """One record, checked: valid JSON, the required keys, figures with name and value."""
    try:
        rec = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as e:
        raise ResultsError(f"{path}: cannot be read ({e})") from e
    except json.JSONDecodeError as e:
        raise ResultsError(f"{path}: not valid JSON ({e})") from e
    if not isinstance(rec, dict):
        raise ResultsError(f"{path}: not a benchmark record (a JSON object was expected)")
    missing = [k for k in REQUIRED if k not in rec]
    if missing:
        raise ResultsError(
            f"{path}: not a benchmark record, missing {', '.join(missing)} "
            "(write it with the benchmark's --json option)"
        )
    if not isinstance(rec["figures"], list) or not rec["figures"]:
        raise ResultsError(f"{path}: 'figures' must be a non-empty list")
    for i, f in enumerate(rec["figures"]):
        if not isinstance(f, dict) or "name" not in f or "value" not in f:
            raise ResultsError(f"{path}: figure {i} needs a 'name' and a 'value'")
    if not str(rec["command"]).startswith("python -m tests.benchmarks."):
        raise ResultsError(f"{path}: command {rec['command']!r} is not a repository benchmark")
    rec["_file"] = path.name
    return rec


def load_records(folder: Path) -> list[dict]:
    """Every record of ``folder``, in section order."""
    if not folder.is_dir():
        raise ResultsError(f"{folder}: no results folder (run tests/benchmarks/run_all.sh)")
    recs = [load_record(p) for p in sorted(folder.glob("*.json"))]
    if not recs:
        raise ResultsError(f"{folder}: no *.json records")
    rank = {b: i for i, b in enumerate(ORDER)}
    return sorted(recs, key=lambda r: (rank.get(r["benchmark"], len(ORDER)), r["_file"]))


def value_text(f: dict) -> str:
    v = f["value"]
    if v is None:
        s = "–"
    elif isinstance(v, bool):
        s = "yes" if v else "no"
    else:
        s = str(v)
    return f"{s} {f['unit']}" if f.get("unit") else s


def machine_text(m: dict) -> str:
    parts = [f"{m.get('cpus', '?')} CPUs"]
    if m.get("load_average"):
        la = " / ".join(f"{x:.2f}" for x in m["load_average"])
        parts.append(f"load average {la} (1 / 5 / 15 min, at the end of the run)")
    for k in ("processor", "system"):
        if m.get(k):
            parts.append(str(m[k]))
    if m.get("python"):
        parts.append(f"Python {m['python']}")
    return ", ".join(parts)


def _cell(s: str) -> str:
    return s.replace("|", "\\|")


def section(rec: dict) -> list[str]:
    out = [
        f"## {rec['title']}",
        "",
        f"`{rec['command']}`",
        "",
        f"Machine: {machine_text(rec['machine'])}. Record: `{RESULTS / rec['_file']}`.",
        "",
        "| figure | value |",
        "|---|---|",
    ]
    out += [f"| {_cell(f['name'])} | {_cell(value_text(f))} |" for f in rec["figures"]]
    return out + [""]


def summary_table(recs: list[dict]) -> list[str]:
    """The figures marked ``readme``, each with its command."""
    rows = [(f, r) for r in recs for f in r["figures"] if f.get("readme")]
    out = ["| result | value | command |", "|---|---|---|"]
    out += [
        f"| {_cell(r['title'])}: {_cell(f['name'])} | {_cell(value_text(f))} | "
        f"`{_cell(r['command'])}` |"
        for f, r in rows
    ]
    return out


def render(recs: list[dict]) -> str:
    lines = [
        "# Results",
        "",
        "Generated by `python -m tests.benchmarks.results` from the records in",
        f"`{RESULTS}/` (one JSON per benchmark run, written by its `--json` option); do not",
        "edit by hand. `bash tests/benchmarks/run_all.sh` reruns every benchmark, then this.",
        "Timings depend on the machine and on its load: each section gives both. Data-set",
        "benchmarks read `../shared/data` (see the README, *Data and licences*); the corpora",
        "and models under `build/bench/` in the commands are built by `run_all.sh`.",
        "",
        "## Summary",
        "",
        *summary_table(recs),
        "",
    ]
    for r in recs:
        lines += section(r)
    return "\n".join(lines).rstrip() + "\n"


def readme_with(text: str, recs: list[dict], path: Path) -> str:
    """``text`` with the block between the markers replaced by the summary table."""
    i, j = text.find(BEGIN), text.find(END)
    if i < 0 or j < i:
        raise ResultsError(f"{path}: no {BEGIN} ... {END} block")
    block = "\n".join([BEGIN, *summary_table(recs), END])
    return text[:i] + block + text[j + len(END) :]


def build(results: Path, out: Path, readme: Path | None = None, check: bool = False) -> list[Path]:
    """Write ``out`` (and the README block); returns the files that changed (or would)."""
    recs = load_records(results)
    todo = [(out, render(recs))]
    if readme is not None:
        todo.append((readme, readme_with(readme.read_text(encoding="utf-8"), recs, readme)))
    changed = []
    for path, text in todo:
        if not path.exists() or path.read_text(encoding="utf-8") != text:
            changed.append(path)
            if not check:
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(text, encoding="utf-8")
    return changed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--results", type=Path, default=REPO / RESULTS, help="records folder")
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "results.md")
    ap.add_argument("--readme", type=Path, default=REPO / "README.md")
    ap.add_argument("--no-readme", action="store_true", help="leave the README alone")
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 if stale")
    a = ap.parse_args(argv)
    try:
        changed = build(a.results, a.out, None if a.no_readme else a.readme, a.check)
    except ResultsError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for p in changed:
        print(f"{'stale' if a.check else 'wrote'}: {p}")
    return 1 if a.check and changed else 0


if __name__ == "__main__":
    sys.exit(main())
