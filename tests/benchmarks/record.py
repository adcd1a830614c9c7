"""The JSON record every benchmark writes with ``--json OUT``.

One file per benchmark run::

    {
      "benchmark": "bench_beats",
      "title": "Beat tracker cost",
      "command": "python -m tests.benchmarks.bench_beats --json tests/benchmarks/results/...",
      "machine": {"cpus": 2, "load_average": [1.0, 0.9, 0.8], "processor": "x86_64", ...},
      "figures": [{"name": "real-time factor (wall)", "value": 0.0086}, ...],
      "details": {...}          # the benchmark's full output, free form
    }

``figures`` are the headline numbers, in order; ``python -m tests.benchmarks.results``
turns the records of ``tests/benchmarks/results/`` into ``docs/results.md``, each number
under the command that produced it. A figure may carry ``"unit"`` and ``"readme": true``
(also shown in the README's results table).
"""

from __future__ import annotations

import json
import math
import os
import platform
import shlex
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def _rel(arg: str) -> str:
    """An argument as written from the repository root (absolute repo paths made relative)."""
    try:
        p = Path(arg)
        if p.is_absolute() and p.resolve().is_relative_to(REPO):
            return str(p.resolve().relative_to(REPO))
    except (OSError, ValueError):
        pass
    return arg


def command_line(module: str, argv: list[str] | None = None) -> str:
    """``python -m MODULE ARGS`` for this run (``argv`` defaults to ``sys.argv[1:]``)."""
    args = sys.argv[1:] if argv is None else list(argv)
    return shlex.join(["python", "-m", module, *(_rel(a) for a in args)])


def machine() -> dict:
    """CPU count, load average at the end of the run, processor, Python, OS."""
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:  # not on every platform
        load = None
    return {
        "cpus": os.cpu_count(),
        "load_average": load,
        "processor": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "system": f"{platform.system()} {platform.release()}",
    }


def figure(name: str, value, unit: str = "", readme: bool = False, digits: int = 4) -> dict:
    """One headline number (floats rounded to ``digits`` significant digits)."""
    if isinstance(value, float) and math.isfinite(value) and value != 0.0:
        value = float(f"{value:.{digits}g}")
    out: dict = {"name": name, "value": value}
    if unit:
        out["unit"] = unit
    if readme:
        out["readme"] = True
    return out


def _plain(o):
    """numpy scalars and arrays as numbers and lists, anything else (paths) as text."""
    if hasattr(o, "tolist"):
        return o.tolist()
    try:
        return float(o)
    except (TypeError, ValueError):
        return str(o)


def write(
    path: str | os.PathLike,
    module: str,
    title: str,
    figures: list[dict],
    details=None,
    argv: list[str] | None = None,
) -> Path:
    """Write the record of this run to ``path``; returns the path."""
    rec = {
        "benchmark": module.rsplit(".", 1)[-1],
        "title": title,
        "command": command_line(module, argv),
        "machine": machine(),
        "figures": figures,
        "details": details,
    }
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(rec, indent=1, default=_plain) + "\n")
    return p
