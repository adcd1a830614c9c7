"""The field's motion metrics of ``l2d eval --motion`` as a benchmark record.

    python -m tests.benchmarks.eval_motion_quality CORPUS_DIR [--folds 4] [--seed 0]
        [--no-ground] [--json tests/benchmarks/results/eval_motion_quality_demo.json]

Runs :func:`learn2dance.offline.evaluation.motion_eval.evaluate_motion` (what ``l2d eval
CORPUS --motion`` runs: k-fold CV by pieces, each held-out piece generated with its true
bars and figures, grounded, scored against the held-out real motion), prints the metric
table and writes the record (FID_k / FID_g against the real-vs-real floor, Div, BAS,
foot height and skating, jerk).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("corpus")
    ap.add_argument("--folds", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-ground", action="store_true")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    from learn2dance.offline.corpus.format import load_corpus
    from learn2dance.offline.evaluation.motion_eval import (
        evaluate_motion,
        format_metric_table,
        metric_table,
    )
    from learn2dance.offline.synthesis.synth import synthesize_motion

    t0 = time.time()
    corpus = load_corpus(a.corpus)
    rep = evaluate_motion(
        corpus,
        synthesize_motion,
        folds=a.folds,
        seed=a.seed,
        ground=not a.no_ground,
        progress=lambda s: print(s, file=sys.stderr),
    )
    print(format_metric_table(rep))
    print(f"total {time.time() - t0:.0f} s", file=sys.stderr)
    if a.json:
        from tests.benchmarks.record import figure, write

        figs = []
        for name, g, r, f in metric_table(rep):
            figs.append(figure(f"{name}, generated", g, digits=3))
            if math.isnan(f):
                figs.append(figure(f"{name}, real", r, digits=3))
            else:
                figs.append(figure(f"{name}, real vs real (floor)", f, digits=3))
        name = corpus.name
        tag = " (no grounding)" if a.no_ground else ""
        title = f"Motion quality, the field's metrics{tag}: {name}, {a.folds}-fold held-out pieces"
        write(a.json, "tests.benchmarks.eval_motion_quality", title, figs, rep, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
