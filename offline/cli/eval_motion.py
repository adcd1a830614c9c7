"""``l2d eval CORPUS --motion``: the field's motion-quality metrics of the figure models
against held-out real dance (:mod:`learn2dance.offline.evaluation.motion_eval`)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

MOTION_HELP = (
    "evaluate the generated motion instead of the figure choice: k-fold CV by pieces "
    "(--folds), each held-out piece generated with its true bars and figures, grounded "
    "(--no-ground: as generated), scored against the held-out real motion: FID_k, FID_g, "
    "Div_k, Div_g, BAS (Bailando), foot height, foot skating, jerk, with the real-vs-real "
    "floor; --plots DIR writes motion_metrics.png"
)


def add_motion_options(p: argparse.ArgumentParser) -> None:
    """``--motion``, ``--no-ground`` and ``--segment`` of ``l2d eval``."""
    p.add_argument("--motion", action="store_true", help=MOTION_HELP)
    p.add_argument(
        "--no-ground",
        dest="ground",
        action="store_false",
        help="with --motion: score the generated motion without grounding",
    )
    p.add_argument(
        "--segment",
        type=float,
        default=5.0,
        metavar="S",
        help="with --motion: window length (s) of the FID / Div feature samples (default 5)",
    )


def run_motion(args: argparse.Namespace) -> int:
    """``l2d eval --motion``: write the JSON report, print the metric table."""
    from learn2dance.offline.cli.train import stderr_progress
    from learn2dance.offline.corpus.format import load_corpus
    from learn2dance.offline.evaluation.motion_eval import (
        evaluate_motion,
        format_metric_table,
        plot_motion_report,
    )
    from learn2dance.offline.synthesis.synth import synthesize_motion
    from learn2dance.realtime.errors import ParameterError

    if args.model:
        raise ParameterError("--motion cross-validates the figure models: leave out --model")
    if not args.segment > 0.1:
        raise ParameterError(f"--segment must be > 0.1 s, got {args.segment}")
    t0 = time.perf_counter()
    corpus = load_corpus(args.corpus, deep=True)
    rep = evaluate_motion(
        corpus,
        synthesize_motion,
        folds=args.folds,
        seed=args.seed,
        ground=args.ground,
        segment_s=args.segment,
        progress=stderr_progress,
    )
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rep, indent=1) + "\n", encoding="utf-8")
    print(format_metric_table(rep))
    if args.plots:
        Path(args.plots).mkdir(parents=True, exist_ok=True)
        f = plot_motion_report(rep, Path(args.plots) / "motion_metrics.png")
        stderr_progress(f"wrote {f}")
    print(f"l2d eval: wrote {out} ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return 0
