"""The real live engine, end to end, beside offline single best (``l2d eval --live``).

For ``--delay-bars 0, 1, 2 ...`` the live engine (beat tracker, streaming features,
commit rule, generator; ``learn2dance.offline.evaluation.live``) runs on each test piece's
audio at full speed and its emitted figure stream is scored against the piece's labels
(APS, levels, bar-start error, missed / extra bars at L3); the offline scenarios
(``evaluate_model``) are scored on the same pieces with the same model.

Two ways:

    python -m tests.benchmarks.eval_live_engine TEST_CORPUS --model MODEL_DIR
        [--delay-bars 0,1,2] [--json OUT]
        held-out pieces (e.g. a demo corpus of another seed than the model's)
    python -m tests.benchmarks.eval_live_engine CORPUS --folds 5 --work DIR
        [--fold F] [--delay-bars 0,1,2] [--json OUT]
        cross-validated by piece (the split of ``l2d eval --folds``): each fold's model
        is trained on the other pieces (``l2d train``; no figure models, which do not
        change the figures: the engine then runs with a still pose) into DIR, its results
        kept in DIR/foldF.json, so the folds can be run one at a time (``--fold F``); the
        pooled result is written once every fold is done.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from learn2dance.offline.corpus.format import Corpus, load_corpus
from learn2dance.offline.evaluation.choreography import evaluate_model, fold_split
from learn2dance.offline.evaluation.live import live_rows, summarise_live
from learn2dance.offline.training.train import TrainSettings, train
from learn2dance.realtime.choreography.model import DanceModel


def _progress(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def _rows_json(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [
        {
            **r,
            "levels": np.asarray(r["levels"]).tolist(),
            "start_errors_s": np.asarray(r["start_errors_s"]).tolist(),
        }
        for r in rows
    ]


def _rows_np(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [
        {
            **r,
            "levels": np.asarray(r["levels"], int),
            "start_errors_s": np.asarray(r["start_errors_s"], float),
        }
        for r in rows
    ]


def evaluate_pieces(model: DanceModel, corpus: Corpus, delays: list[int]) -> dict[str, Any]:
    """Offline scenarios and the live rows per delay on ``corpus``'s pieces."""
    off = evaluate_model(model, corpus, progress=_progress)
    out = {
        "pieces": [p.id for p in corpus.pieces if p.has_audio],
        "scenarios": off["scenarios"],
        "controls": off["controls"],
        "live_rows": {},
    }
    for L in delays:
        out["live_rows"][str(L)] = _rows_json(
            live_rows(model, corpus.pieces, delay_bars=L, progress=_progress)
        )
    return out


def pooled(parts: list[dict[str, Any]], delays: list[int]) -> dict[str, Any]:
    """Offline single best pooled over parts (weighted by bars) and the live summaries."""

    def pool(name: str, group: str = "scenarios") -> dict[str, Any]:
        n = sum(p[group][name]["n_bars"] for p in parts)
        aps = sum(p[group][name]["aps"] * p[group][name]["n_bars"] for p in parts) / n
        return {"aps": aps, "n_bars": n}

    live = {}
    for L in delays:
        rows = [r for p in parts for r in _rows_np(p["live_rows"][str(L)])]
        s = summarise_live(rows, L)
        s["delay_s"] = float(np.median(s["delay_s"])) if s["delay_s"] else 0.0
        live[str(L)] = s
    return {
        "offline": {k: pool(k) for k in ("single_best", "likely", "exchangeable")},
        "controls": {k: pool(k, "controls") for k in ("transitions_only", "shuffled_music")},
        "live": live,
    }


def run_folds(corpus: Corpus, args: argparse.Namespace, delays: list[int]) -> list[dict] | None:
    """Cross-validation by piece, one fold result file per fold in ``args.work``; None
    while some fold is still missing."""
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    pieces = [p for p in corpus.pieces if p.has_audio]
    split, how = fold_split([p.id for p in pieces], args.folds, 0, [p.meter for p in pieces])
    for f, test_ids in enumerate(split):
        out = work / f"fold{f}.json"
        if out.exists() or (args.fold is not None and f != args.fold):
            continue
        _progress(f"fold {f + 1}/{args.folds}: test {test_ids}")
        train_c = corpus.subset([p.id for p in pieces if p.id not in set(test_ids)])
        mdir = work / f"model{f}"
        if not (mdir / "model.json").exists():  # a fold model is reused when rerun
            train(train_c, mdir, TrainSettings(seed=0), figure_models=False)
        res = evaluate_pieces(DanceModel.load(mdir), corpus.subset(test_ids), delays)
        res.update(fold=f, fold_split=how)
        out.write_text(json.dumps(res) + "\n")
    files = [work / f"fold{f}.json" for f in range(args.folds)]
    if not all(f.exists() for f in files):
        _progress(f"folds done: {sum(f.exists() for f in files)}/{args.folds}")
        return None
    return [json.loads(f.read_text()) for f in files]


def figures(res: dict[str, Any], delays: list[int], what: str) -> list[dict]:
    from tests.benchmarks import record

    sb = res["offline"]["single_best"]["aps"]
    figs = [record.figure(f"{what}: offline single best APS", sb)]
    for L in delays:
        lv = res["live"][str(L)]
        e = lv["bar_start_error_ms"]
        figs += [
            record.figure(f"{what}: live APS, --delay-bars {L}", lv["aps"]),
            record.figure(
                f"{what}: live gap to offline single best, --delay-bars {L}", lv["aps"] - sb
            ),
            record.figure(
                f"{what}: bar-start error median / p90, --delay-bars {L}",
                f"{e['median']:.0f} / {e['p90']:.0f}",
                "ms",
            ),
            record.figure(
                f"{what}: missed / extra / hold bars of {lv['n_bars']}, --delay-bars {L}",
                f"{lv['missed_bars']} / {lv['extra_bars']} / {lv['hold_bars']}",
            ),
        ]
    return figs


def main(argv: list[str] | None = None) -> int:
    from tests.benchmarks import record

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("corpus")
    ap.add_argument("--model")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--work", help="cross-validation: models and fold results go here")
    ap.add_argument("--fold", type=int, default=None, help="run only this fold (0-based)")
    ap.add_argument("--delay-bars", default="0,1,2")
    ap.add_argument("--title", default=None)
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    delays = [int(x) for x in a.delay_bars.split(",")]
    corpus = load_corpus(a.corpus)
    with threadpool_limits(1):
        if a.model:
            parts = [evaluate_pieces(DanceModel.load(a.model), corpus, delays)]
            what = f"{corpus.name}, held out"
        else:
            if not a.work:
                ap.error("--folds needs --work DIR")
            parts = run_folds(corpus, a, delays)
            if parts is None:
                return 0
            what = f"{corpus.name}, {a.folds}-fold CV"
    res = pooled(parts, delays)
    for p in parts:  # the emitted bars stay in the fold files, out of the record
        for rows in p["live_rows"].values():
            for r in rows:
                r.pop("emitted", None)
    res["parts"] = parts
    for L in delays:
        lv = res["live"][str(L)]
        print(
            f"{what}: delay {L}: live APS {lv['aps']:.3f} (offline single best "
            f"{res['offline']['single_best']['aps']:.3f}), bar-start error "
            f"{lv['bar_start_error_ms']}, missed {lv['missed_bars']}, extra "
            f"{lv['extra_bars']}, hold {lv['hold_bars']}"
        )
    if a.json:
        title = a.title or f"Live engine end to end ({what})"
        record.write(
            a.json,
            "tests.benchmarks.eval_live_engine",
            title,
            figures(res, delays, what),
            res,
            argv=argv,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
