"""``l2d eval``: cross-validation or held-out evaluation of the choreography models."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from learn2dance.realtime.cli.args import add_command

HELP = """\
Evaluate choreography synthesis as in Section V-A of the paper.

  l2d eval CORPUS --folds K --json OUT.json [--plots DIR] [--seed N]
      k-fold cross-validation split by pieces (default K = 5): train on K-1 folds,
      synthesize the held-out pieces, compare with their labels. The pieces are
      shuffled with --seed and cut into K folds; if that would put every piece of a
      meter (with 2 or more pieces) into one test fold, the folds are stratified by
      meter instead (each meter's pieces, in the shuffled order, spread evenly over the
      folds; JSON "fold_split": "stratified_by_meter"). Otherwise, and always for a
      single-meter corpus, the shuffled split is used as is ("shuffled").
  l2d eval CORPUS --motion --folds K --json OUT.json [--plots DIR] [--no-ground]
      the generated motion against held-out real motion (FID_k, FID_g, Div, BAS,
      foot height and skating, jerk, real-vs-real floor; docs/motion-quality.md).
  l2d eval TEST_CORPUS --model MODEL_DIR --json OUT.json [--plots DIR]
      a trained model on unseen pieces (L1 uses the model's groups G, L2 the test
      piece's own labels).
  l2d eval TEST_CORPUS --model MODEL_DIR --live [--delay-bars L] --json OUT.json
      also run the real live engine (beat tracker, streaming features, commit rule,
      generator) on each test piece's audio at full speed and score the figure stream
      it emits: each emitted bar is matched to the labelled bar it overlaps most;
      missed and extra bars count at L3; bars outside the labelled span are not scored.
      JSON "live": aps, levels, bar_start_error_ms {median, p90}, missed_bars,
      extra_bars, outside_bars, hold_bars, delay_bars, per_piece
      (docs/choreography.md, "End-to-end live evaluation").

The corpus is validated first as `l2d corpus check` does. When test bars carry a bar
unit or a meter that their training data (the other folds, or the model) never saw,
they can never be synthesized exactly: a warning on stderr says how many, and the JSON
gets "warnings" (the same text) and "unseen_in_training" {bars, of_bars, units, meters
(, folds: per fold)}.

Every synthesized bar gets an assessment level: L0 exact, L1 exchangeable (in G of the
reference), L2 performed in the same piece, L3 no match; penalty 0-3, APS = mean
penalty (lower is better). Scenarios: single_best, likely, exchangeable, acoustic_only,
figure_only. Controls: transitions_only (single best on flat emissions: no music) and
shuffled_music (single best fed another test piece's music). If single best is not
clearly below both controls, the music does not inform the figures in this corpus.

The JSON holds n_pieces, n_bars, n_figures, recognition_rate (acoustic-only accuracy),
majority_rate, chance_rate, scenarios {NAME: {aps, levels [f0..f3]}}, controls {...},
exchangeable_groups, exchangeable_ground_truth (precision / recall against
corpus.json ground_truth.exchangeable_groups, when present), per_piece, timings.
A table like the paper's Table I is printed; progress goes to stderr.
"""


def register(sub: argparse._SubParsersAction) -> None:
    from learn2dance.offline.cli.train import add_model_options

    p = add_command(
        sub,
        "eval",
        help="evaluate choreography synthesis (k-fold CV or a trained model), Table I",
        description=HELP,
    )
    p.add_argument(
        "corpus", metavar="CORPUS", help="corpus directory (the test corpus with --model)"
    )
    p.add_argument(
        "--folds",
        type=int,
        default=5,
        metavar="K",
        help="cross-validation folds, split by pieces (shuffled with --seed; stratified by "
        "meter when needed, see above) (default 5; ignored with --model)",
    )
    p.add_argument(
        "--model",
        metavar="MODEL_DIR",
        help="evaluate this trained model instead of cross-validating",
    )
    p.add_argument("--json", required=True, metavar="OUT", help="write the results as JSON to OUT")
    p.add_argument("--plots", metavar="DIR", help="also write Figs. 5, 6, 7 as PNG into DIR")
    p.add_argument(
        "--meter-mask",
        action="store_true",
        help="decode each piece only with the figures danced in its meter in training "
        "(default off: the paper's corpus has a single meter)",
    )
    p.add_argument(
        "--live",
        action="store_true",
        help="with --model: also score the figure stream the live engine emits on each "
        "piece's audio (see above)",
    )
    p.add_argument(
        "--delay-bars",
        type=int,
        default=0,
        metavar="L",
        help="with --live: run the engine in broadcast mode (l2d live --delay-bars L: each "
        "figure committed having heard its bar and L-1 more) (default: 0)",
    )
    add_model_options(p)
    from learn2dance.offline.cli.eval_motion import add_motion_options

    add_motion_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from learn2dance.realtime.extras import TRAINING_MODULES, require_extra

    require_extra("eval", *TRAINING_MODULES, *(("matplotlib",) if args.plots else ()))
    from learn2dance.offline.cli.train import settings_from_args, stderr_progress
    from learn2dance.offline.corpus.format import load_corpus
    from learn2dance.offline.evaluation.choreography import (
        cross_validate,
        evaluate_model,
        format_table,
    )
    from learn2dance.realtime.cli.args import check_output_args
    from learn2dance.realtime.errors import ParameterError

    check_output_args(args, json="file", plots="dir")
    if args.delay_bars and not args.live:
        raise ParameterError("--delay-bars needs --live")
    if getattr(args, "motion", False):
        from learn2dance.offline.cli.eval_motion import run_motion

        return run_motion(args)
    t0 = time.perf_counter()
    corpus = load_corpus(args.corpus, deep=True)  # what `l2d corpus check` validates
    if args.model:
        from learn2dance.realtime.choreography.model import DanceModel

        model = DanceModel.load(args.model)
        res = evaluate_model(
            model, corpus, seed=args.seed, meter_mask=args.meter_mask, progress=stderr_progress
        )
        if args.live:
            from learn2dance.offline.evaluation.live import evaluate_live

            res["live"] = evaluate_live(
                model,
                corpus,
                delay_bars=args.delay_bars,
                seed=args.seed,
                progress=stderr_progress,
            )
    else:
        if args.live:
            raise ParameterError("--live needs --model (a trained model to run live)")
        res = cross_validate(
            corpus,
            settings_from_args(args),
            folds=args.folds,
            seed=args.seed,
            meter_mask=args.meter_mask,
            progress=stderr_progress,
        )
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1) + "\n", encoding="utf-8")
    print(format_table(res))
    if "live" in res:
        from learn2dance.offline.evaluation.live import format_live

        print(format_live(res["live"], res["scenarios"]["single_best"]["aps"]))
    for w in res.get("warnings", []):
        print(f"l2d eval: warning: {w}", file=sys.stderr, flush=True)
    if args.plots:
        from learn2dance.offline.evaluation.plots import write_all

        for f in write_all(res, args.plots):
            stderr_progress(f"wrote {f}")
    stderr_progress(f"wrote {out} ({time.perf_counter() - t0:.1f} s)")
    return 0
