"""Behaviour check for refactors: record the outputs of a fixed set of ``l2d`` commands with
fixed seeds, and compare two recordings file by file.

    python -m tests.benchmarks.golden record OUT_DIR      # run the commands into OUT_DIR
    python -m tests.benchmarks.golden compare A_DIR B_DIR # exit 1 if any output differs

The commands: ``l2d corpus demo`` (a 6-piece training corpus, seed 3, and a 2-piece held-out
corpus, seed 11), ``l2d train`` (seed 0), ``l2d synth`` (best and exchangeable, seed 5; JSON +
BVH), ``l2d beats --online`` / ``--offline``, ``l2d eval --folds 5`` and two ``l2d live
--speed 0 --headless`` runs (``--record`` BVH, ``--stats`` JSON: figure list, pose count).
Binary files are compared by SHA-256; JSON files after dropping timing fields (wall and CPU
times, real-time factors, load averages, ``seconds``), which differ from run to run.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

#: substrings of JSON keys whose values are timings (they differ between identical runs)
TIMING_KEYS = ("_ms", "wall", "realtime_factor", "cpu_seconds", "load_average", "elapsed")
TIMING_EXACT = {"seconds", "timing"}


def _l2d(out: Path, log: str, *args: str) -> None:
    cmd = [sys.executable, "-m", "learn2dance.realtime.cli", *args]  # = l2d, in any version
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    with open(out / log, "w", encoding="utf-8") as f:
        print("+ l2d " + " ".join(args), file=sys.stderr)
        subprocess.run(cmd, cwd=out, stdout=f, stderr=subprocess.STDOUT, env=env, check=True)


def record(out: Path) -> None:
    """Run the fixed command set into ``out`` (created)."""
    out.mkdir(parents=True, exist_ok=True)
    _l2d(out, "corpus.log", "corpus", "demo", "corpus", "--seed", "3", "--pieces", "6")
    _l2d(out, "heldout.log", "corpus", "demo", "heldout", "--seed", "11", "--pieces", "2")
    _l2d(out, "train.log", "train", "corpus", "-o", "model", "--seed", "0")
    song = "heldout/pieces/p000/audio.wav"
    _l2d(out, "synth.log", "synth", "model", song, "-o", "synth", "--seed", "5")
    _l2d(out, "synthx.log", "synth", "model", song, "-o", "synthx", "--mode", "exchangeable",
         "--seed", "5")  # fmt: skip
    _l2d(out, "beats_on.log", "beats", song, "--online", "--json", "beats_on.json")
    _l2d(out, "beats_off.log", "beats", song, "--offline", "--json", "beats_off.json")
    _l2d(out, "eval.log", "eval", "corpus", "--folds", "5", "--json", "eval.json", "--seed", "0")
    live = ["live", "model", "--input", song, "--speed", "0", "--headless"]
    _l2d(out, "live.log", *live, "--stats", "live_stats.json", "--record", "live.bvh",
         "--seed", "0")  # fmt: skip
    _l2d(out, "livex.log", *live, "--stats", "live_stats_x.json", "--mode", "exchangeable",
         "--lag", "2", "--seed", "1")  # fmt: skip


def without_timings(value: Any) -> Any:
    """``value`` (parsed JSON) with every timing field removed, recursively."""
    if isinstance(value, dict):
        return {
            k: without_timings(v)
            for k, v in value.items()
            if k not in TIMING_EXACT and not any(t in k for t in TIMING_KEYS)
        }
    if isinstance(value, list):
        return [without_timings(v) for v in value]
    return value


def digest(path: Path) -> str:
    """SHA-256 of a file; of its timing-free canonical form for JSON."""
    if path.suffix == ".json":
        data = without_timings(json.loads(path.read_text(encoding="utf-8")))
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()
    return hashlib.sha256(path.read_bytes()).hexdigest()


def compare(a: Path, b: Path) -> list[str]:
    """One line per output file of ``a`` (logs excluded): ``same``/``DIFF``, path, digests."""
    lines = []
    for pa in sorted(p for p in a.rglob("*") if p.is_file() and p.suffix != ".log"):
        rel = pa.relative_to(a)
        pb = b / rel
        da, db = digest(pa), (digest(pb) if pb.is_file() else "missing")
        lines.append(f"{'same' if da == db else 'DIFF'} {rel} {da[:16]} {db[:16]}")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    sub.add_parser("record", help="run the commands into OUT_DIR").add_argument("out", type=Path)
    cmp = sub.add_parser("compare", help="compare two recordings (exit 1 on a difference)")
    cmp.add_argument("a", type=Path)
    cmp.add_argument("b", type=Path)
    args = ap.parse_args(argv)
    if args.what == "record":
        record(args.out)
        return 0
    lines = compare(args.a, args.b)
    print("\n".join(lines))
    n_diff = sum(line.startswith("DIFF") for line in lines)
    print(f"{len(lines)} files, {n_diff} differences")
    return 1 if n_diff else 0


if __name__ == "__main__":
    sys.exit(main())
