"""Benchmark of the choreography stack on the procedural demo corpus.

Times (wall clock, this machine):

1. CSCC feature extraction of every piece (audio loading included), s per minute of audio;
2. training H^m, X and F on the first pieces totalling >= 20 min of music (the issue's
   target: < 60 s on 2 cores), optionally also the motion models H^d;
3. 5-fold cross-validation (``l2d eval`` without the plots);
4. one live bar decision for 32 figures: ``MeasureScorer.score_bar`` of a bar plus a
   Viterbi step (the live engine's per-bar work; target <= 5 ms).

Usage::

    OMP_NUM_THREADS=1 python -m tests.benchmarks.bench_choreo [--corpus DIR] [--json OUT]
        [--with-figure-models]

Without ``--corpus`` the demo corpus (16 pieces, seed 0, ~26 min) is generated in a
temporary directory first.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--corpus", help="corpus directory (default: generate the demo corpus)")
    ap.add_argument("--json", help="write the numbers as JSON here")
    ap.add_argument(
        "--with-figure-models", action="store_true", help="also time the motion models H^d"
    )
    ap.add_argument("--folds", type=int, default=5)
    return ap.parse_args(argv)


def time_features(corpus, settings, res: dict):
    """1. CSCC features of every piece; returns the cache and the minutes of audio."""
    from learn2dance.offline.training.train import FeatureCache

    fc = FeatureCache(settings.features)
    t0 = time.perf_counter()
    for p in corpus.pieces:
        fc.get(p)
    t_feat = time.perf_counter() - t0
    minutes = fc.seconds / 60
    res["audio_minutes"] = round(minutes, 2)
    res["features_s"] = round(t_feat, 2)
    res["features_s_per_audio_min"] = round(t_feat / minutes, 3)
    print(f"features: {t_feat:.2f} s for {minutes:.1f} min of audio ({t_feat / minutes:.3f} s/min)")
    return fc, minutes


def time_training(corpus, settings, res: dict, with_figure_models: bool):
    """2. training on >= 20 min (features computed inside, fresh cache: the full cost)."""
    from learn2dance.offline.training.train import (
        model_files,
        train_choreography,
        train_figure_section,
    )

    ids, acc = [], 0.0
    for p in corpus.pieces:
        ids.append(p.id)
        acc += p.duration_s or 0.0
        if acc >= 20 * 60:
            break
    sub = corpus.subset(ids)
    t0 = time.perf_counter()
    tr = train_choreography(sub, settings)
    model_files(sub, tr, settings)
    t_train = time.perf_counter() - t0
    res["train_audio_minutes"] = round(acc / 60, 2)
    res["train_s"] = round(t_train, 2)
    res["train_s_per_audio_min"] = round(t_train / (acc / 60), 3)
    res["train_breakdown_s"] = tr.summary["seconds"]
    print(f"train H^m + X + F on {acc / 60:.1f} min: {t_train:.2f} s ({tr.summary['seconds']})")
    if with_figure_models:
        t0 = time.perf_counter()
        train_figure_section(sub, tr.labels, 0)
        res["train_figure_models_s"] = round(time.perf_counter() - t0, 2)
        print(f"train H^d on {acc / 60:.1f} min: {res['train_figure_models_s']:.2f} s")
    return tr


def time_cross_validation(corpus, settings, folds: int, minutes: float, res: dict) -> None:
    """3. ``l2d eval``'s k-fold cross-validation, without the plots."""
    from learn2dance.offline.evaluation.choreography import cross_validate, format_table

    t0 = time.perf_counter()
    ev = cross_validate(corpus, settings, folds=folds, seed=0)
    t_cv = time.perf_counter() - t0
    res["cv_folds"] = folds
    res["cv_s"] = round(t_cv, 2)
    res["cv_s_per_audio_min"] = round(t_cv / minutes, 3)
    res["cv_table"] = {k: v["aps"] for k, v in {**ev["scenarios"], **ev["controls"]}.items()}
    res["recognition_rate"] = ev["recognition_rate"]
    res["majority_rate"] = ev["majority_rate"]
    print(f"{folds}-fold CV: {t_cv:.2f} s ({t_cv / minutes:.3f} s per min of audio)")
    print(format_table(ev))


def time_bar_decision(tr, bars: np.ndarray, res: dict) -> None:
    """4. a live bar decision for 32 figures (the scorer's models repeated to 32)."""
    from learn2dance.realtime.choreography.decoding import viterbi_step
    from learn2dance.realtime.choreography.scoring import MeasureScorer

    arr = tr.scorer.to_arrays()
    reps = int(np.ceil(32 / tr.scorer.n_models))
    big = {
        k: (np.concatenate([v] * reps)[:32] if k not in ("feat_mean", "feat_std") else v)
        for k, v in arr.items()
    }
    sc32 = MeasureScorer.from_arrays(big)
    bar = bars[len(bars) // 2]
    log_a = np.log(np.full((32, 32), 1 / 32))
    phi = np.zeros(32)
    times = []
    for _ in range(200):
        t0 = time.perf_counter()
        lb = sc32.score_bar(bar)
        viterbi_step(phi, log_a, lb)
        times.append(time.perf_counter() - t0)
    ms = 1000 * np.array(times)
    res["bar_decision_32_figures_ms"] = {
        "frames_per_bar": int(bar.shape[0]),
        "states": int(sc32.means.shape[1]),
        "mixtures": int(sc32.means.shape[2]),
        "p50": round(float(np.median(ms)), 3),
        "p99": round(float(np.percentile(ms, 99)), 3),
    }
    print(
        f"bar decision, 32 figures, {bar.shape[0]} frames: p50 {np.median(ms):.2f} ms, p99 {np.percentile(ms, 99):.2f} ms"
    )


def write_record(path: str, folds: int, res: dict) -> None:
    from learn2dance.offline.evaluation.choreography import SCENARIO_TITLES
    from tests.benchmarks.record import figure, write

    figs = [
        figure(
            f"APS, {SCENARIO_TITLES.get(k, k)} ({folds}-fold CV by piece)",
            v,
            digits=3,
            readme=k == "single_best",
        )
        for k, v in res["cv_table"].items()
    ]
    figs += [
        figure("recognition rate of H^m", res["recognition_rate"], digits=3),
        figure("majority-figure rate", res["majority_rate"], digits=3),
    ]
    figs += [
        figure("CSCC features, per minute of audio", res["features_s_per_audio_min"], "s"),
        figure(f"training H^m + X + F on {res['train_audio_minutes']} min", res["train_s"], "s"),
        figure(f"{folds}-fold cross-validation", res["cv_s"], "s"),
        figure("bar decision, 32 figures, p50", res["bar_decision_32_figures_ms"]["p50"], "ms"),
        figure("bar decision, 32 figures, p99", res["bar_decision_32_figures_ms"]["p99"], "ms"),
    ]
    if "train_figure_models_s" in res:
        figs.append(figure("training H^d", res["train_figure_models_s"], "s"))
    title = "Choreography stack (demo corpus unless --corpus)"
    write(path, "tests.benchmarks.bench_choreo", title, figs, res)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)

    from learn2dance.offline.corpus.format import load_corpus
    from learn2dance.offline.training.train import TrainSettings

    res: dict = {"cpu_count": os.cpu_count()}
    tmp = None
    if args.corpus is None:
        from learn2dance.offline.corpus.demo import generate_demo_corpus

        tmp = tempfile.TemporaryDirectory()
        t0 = time.perf_counter()
        cdir = generate_demo_corpus(Path(tmp.name) / "demo", seed=0, n_pieces=16)
        res["corpus_generation_s"] = round(time.perf_counter() - t0, 2)
    else:
        cdir = Path(args.corpus)
    corpus = load_corpus(cdir)
    settings = TrainSettings()
    fc, minutes = time_features(corpus, settings, res)
    tr = time_training(corpus, settings, res, args.with_figure_models)
    time_cross_validation(corpus, settings, args.folds, minutes, res)
    time_bar_decision(tr, fc.get(corpus.pieces[0]), res)
    if args.json:
        write_record(args.json, args.folds, res)
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
