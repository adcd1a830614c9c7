"""``l2d corpus ...``: build, import and check corpora.

Sub-subcommands live in their own modules listed in :data:`SUBCOMMANDS`, each with a
``register(subparsers)`` function.
"""

from __future__ import annotations

import argparse
import importlib
import json
from pathlib import Path

SUBCOMMANDS = [
    "learn2dance.offline.cli.corpus_demo",
    "learn2dance.offline.cli.corpus_ballroom",
    "learn2dance.offline.cli.corpus_bvh",
]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "corpus",
        help="build, import and validate dance corpora",
        description="Build, import and validate dance corpora (format: docs/corpus-format.md).",
    )
    csub = p.add_subparsers(dest="corpus_command", metavar="ACTION")
    c = csub.add_parser(
        "check",
        help="validate a corpus and print a summary",
        description="Validate every file of a corpus (JSON fields, bar times, labels, audio, "
        "motion shapes, NaN, motion with no frame inside the bars) and print a summary: "
        "pieces, bars, figures, meters, total audio and motion duration. Exits 1 with a "
        "message naming the file and field on the first problem.",
    )
    c.add_argument("corpus_dir", metavar="CORPUS_DIR", help="corpus directory (with corpus.json)")
    c.add_argument("--json", metavar="OUT", help="also write the summary as JSON to OUT")
    c.set_defaults(func=run_check)
    for modname in SUBCOMMANDS:
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as e:
            if e.name == modname:
                continue
            raise
        mod.register(csub)
    p.set_defaults(func=lambda a: (p.print_help(), 2)[1])


def print_summary(s: dict) -> None:
    print(f"corpus {s['name']!r}: OK")
    print(
        f"  pieces   {s['pieces']} ({s['pieces_with_audio']} with audio, {s['pieces_with_motion']} with motion)"
    )
    print(
        f"  bars     {s['bars']} in {s['figure_instances']} figure instances ({s['multi_bar_figures']} multi-bar)"
    )
    print(f"  figures  {s['figures']} distinct labels")
    print("  meters   " + ", ".join(f"{k}/4: {v} pieces" for k, v in s["meters"].items()))
    print(
        f"  audio    {s['audio_seconds'] / 60:.1f} min   motion {s['motion_seconds'] / 60:.1f} min"
    )
    if s["skeletons"]:
        print("  skeleton " + ", ".join(f"{k} ({v} joints)" for k, v in s["skeletons"].items()))
    for pid, fl in s["flags"].items():
        print(f"  flagged  {pid}: {', '.join(fl)}")


def run_check(args: argparse.Namespace) -> int:
    from learn2dance.offline.corpus.format import load_corpus, summarize
    from learn2dance.realtime.cli.args import check_output_args
    from learn2dance.realtime.errors import L2DError

    check_output_args(args, json="file")
    corpus = load_corpus(args.corpus_dir, deep=True)
    s = summarize(corpus)
    print_summary(s)
    if args.json:
        out = Path(args.json)
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            with open(out, "w", encoding="utf-8") as f:
                json.dump(s, f, indent=1)
        except OSError as e:
            raise L2DError(f"--json {out}: cannot write ({e})") from e
    return 0
