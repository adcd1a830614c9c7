"""Objective evaluation (Section V-A): assessment levels, APS, recognition rate, controls.

Assessment level of a synthesized bar unit r~_t against the reference r_t:

- L0 exact: r~_t == r_t;
- L1 X-match: r~_t in G_{r_t} (the exchangeable group, from the *training* model);
- L2 song-match: r~_t is performed in the same piece as r_t, i.e. r~_t occurs among the
  reference labels of the test piece itself (for cross-validation and held-out alike);
- L3 no match.

Penalties 0-3; APS = mean penalty. Levels are compared on bar units (``F07#2/3``), the
labels the models decide.

Scenarios: ``single_best``, ``likely``, ``exchangeable`` (the three syntheses),
``acoustic_only`` and ``figure_only`` (the paper's references). Controls:
``transitions_only`` = the single-best decoder on flat emissions (log b = 0: start
distribution and transitions only, no music); ``shuffled_music`` = the single-best
decoder fed, for each test piece, the bar features of another test piece of the same fold
(the next one, cyclically; looped or cut to the length of the piece). If a fold has one
test piece, the next piece of the corpus is used (noted in the JSON).

The recognition rate is the accuracy of acoustic-only (argmax_j b_t(j)), the majority
rate the accuracy of always answering the training set's most frequent bar unit, and the
chance rate 1 / N (averaged over folds, weighted by test bars).

Cross-validation splits by pieces (k folds, default 5; pieces shuffled with the seed,
:func:`fold_split`). When that split would put every piece of a meter (with two or more
pieces) in one test fold, the folds are stratified by meter instead (each meter's pieces
spread evenly over the folds); otherwise, and always for a single meter, the shuffled
split is kept unchanged.
Features and per-piece clusterings are computed once and shared by all folds. Random
decoders are seeded per (seed, fold, piece, scenario).

Bars whose bar unit, or whose piece's meter, never occurs in the training data (of their
fold, or of the model) cannot be synthesized correctly: the result's ``unseen_in_training``
counts them (per fold for cross-validation) and ``warnings`` says so in words.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np

from learn2dance.offline.corpus.format import Corpus, Piece, split_unit_label
from learn2dance.offline.training.exchangeable import group_lists, pair_precision_recall
from learn2dance.offline.training.train import (
    ClusterCache,
    FeatureCache,
    TrainSettings,
    train_choreography,
)
from learn2dance.realtime.choreography import decoding
from learn2dance.realtime.errors import CorpusError, ParameterError

SCENARIOS = ("single_best", "likely", "exchangeable", "acoustic_only", "figure_only")
CONTROLS = ("transitions_only", "shuffled_music")
LEVEL_NAMES = ("L0 exact", "L1 X-match", "L2 song-match", "L3 no-match")
SCENARIO_TITLES = {
    "single_best": "Single Best Path",
    "likely": "Likely Path",
    "exchangeable": "Exchangeable Path",
    "acoustic_only": "Acoustic-Only",
    "figure_only": "Figure-Only",
    "transitions_only": "control: transitions only",
    "shuffled_music": "control: shuffled music",
}

Progress = Callable[[str], None]


def assessment_levels(
    pred: list[str], ref: list[str], groups: dict[str, set[str]], song: set[str]
) -> np.ndarray:
    """Levels 0-3 per bar. groups: {unit: G_unit}; song: the units of the test piece."""
    if len(pred) != len(ref):
        raise ParameterError(f"prediction has {len(pred)} bars, reference {len(ref)}")
    out = np.empty(len(ref), dtype=int)
    for t, (p, r) in enumerate(zip(pred, ref, strict=False)):
        if p == r:
            out[t] = 0
        elif p in groups.get(r, ()):
            out[t] = 1
        elif p in song:
            out[t] = 2
        else:
            out[t] = 3
    return out


def level_summary(levels: np.ndarray) -> dict[str, Any]:
    """``{"aps": mean penalty, "levels": [f0, f1, f2, f3]}`` (fractions sum to 1)."""
    lv = np.asarray(levels, int)
    if lv.size == 0:
        return {"aps": None, "levels": [None] * 4, "n_bars": 0}
    frac = np.bincount(lv, minlength=4)[:4] / lv.size
    return {"aps": float(lv.mean()), "levels": [float(f) for f in frac], "n_bars": int(lv.size)}


def pair_level_matrix(
    labels: list[str], groups: dict[str, set[str]], pieces_units: list[set[str]]
) -> np.ndarray:
    """Fig. 6: (N, N) level of every (reference, synthesized) label pair: 0 same, 1 in G,
    2 co-performed in some piece, 3 otherwise."""
    n = len(labels)
    m = np.full((n, n), 3, dtype=int)
    for s in pieces_units:
        idx = [i for i, u in enumerate(labels) if u in s]
        for i in idx:
            m[i, idx] = 2
    for i, u in enumerate(labels):
        for j, v in enumerate(labels):
            if v in groups.get(u, ()):
                m[i, j] = 1
        m[i, i] = 0
    return m


def _shuffled(bars: list[np.ndarray], n: int) -> list[np.ndarray]:
    return [bars[t % len(bars)] for t in range(n)]


def _decode_all(
    log_b: np.ndarray,
    log_A: np.ndarray,
    log_start: np.ndarray,
    groups: np.ndarray,
    seeds: dict[str, np.random.Generator],
) -> dict[str, np.ndarray]:
    out = {}
    for name in SCENARIOS:
        out[name] = decoding.decode(name, log_b, log_A, log_start, groups=groups, seed=seeds[name])
    flat = np.where(np.isfinite(log_b), 0.0, -np.inf)  # no music (keeps a meter restriction)
    out["transitions_only"] = decoding.single_best(flat, log_A, log_start)
    return out


def fold_split(
    ids: list[str], folds: int, seed: int, meters: list[int] | None = None
) -> tuple[list[list[str]], str]:
    """Split ``ids`` into ``folds`` test folds; returns ``(folds, how)``.

    The plain split (``how = "shuffled"``): a permutation seeded with ``seed`` cut into
    consecutive parts (``numpy.array_split`` sizes). With ``meters`` (one per id) it is
    kept unless it puts every piece of a meter that has two or more pieces into one test
    fold (whose training folds would then never see that meter); in that case the split
    is stratified by meter (``how = "stratified_by_meter"``): the permuted pieces are
    reordered so that each meter's pieces (in permutation order) are spread evenly along
    the sequence (piece r of a meter's n sits at (r + 1/2) / n, ties by meter), the
    sequence is cut into the same part sizes, and each part keeps permutation order.
    A single-meter corpus always gets the plain split."""
    if folds < 2:
        raise ParameterError(f"--folds must be >= 2, got {folds}")
    if folds > len(ids):
        raise ParameterError(f"--folds {folds} is more than the {len(ids)} pieces with audio")
    perm = [int(i) for i in np.random.default_rng(seed).permutation(len(ids))]
    parts = [[int(i) for i in part] for part in np.array_split(np.array(perm, int), folds)]
    how = "shuffled"
    if meters is not None:
        count = Counter(int(m) for m in meters)
        alone = any(
            count[m] >= 2 and sum(1 for i in part if meters[i] == m) == count[m]
            for part in parts
            for m in count
        )
        if alone:
            members: dict[int, list[int]] = {}
            for i in perm:
                members.setdefault(int(meters[i]), []).append(i)
            key = {
                i: (Fraction(2 * r + 1, 2 * len(mem)), m)
                for m, mem in members.items()
                for r, i in enumerate(mem)
            }
            pos = {i: k for k, i in enumerate(perm)}
            seq = np.array(sorted(perm, key=lambda i: key[i]), int)
            parts = [
                sorted((int(i) for i in part), key=pos.get) for part in np.array_split(seq, folds)
            ]
            how = "stratified_by_meter"
    return [[ids[i] for i in part] for part in parts], how


def _unseen(tests: list[Piece], units: set[str], meters: set[int]) -> dict[str, Any]:
    """Bar units / meters of ``tests`` absent from the training ``units`` / ``meters``, and
    how many test bars carry one (such a bar can never be synthesized exactly)."""
    uu = sorted({u for p in tests for u in p.bar_unit_labels()} - units)
    um = sorted({p.meter for p in tests} - meters)
    bars = sum(
        1 for p in tests for u in p.bar_unit_labels() if u not in units or p.meter not in meters
    )
    return {
        "units": uu,
        "meters": um,
        "bars": int(bars),
        "of_bars": int(sum(p.n_bars for p in tests)),
    }


def _unseen_message(where: str, un: dict[str, Any], trained_on: str) -> str:
    what = []
    if un["units"]:
        shown = ", ".join(un["units"][:8]) + (" ..." if len(un["units"]) > 8 else "")
        what.append(f"{len(un['units'])} bar unit(s) ({shown})")
    if un["meters"]:
        what.append("meter(s) " + ", ".join(f"{m}/4" for m in un["meters"]))
    return (
        f"{where}: {' and '.join(what)} never seen in {trained_on}; {un['bars']} of "
        f"{un['of_bars']} test bars are affected (they can never be synthesized exactly, "
        "so APS and recognition rate say little about them)"
    )


class _Acc:
    """Accumulates levels per scenario and counts."""

    def __init__(self) -> None:
        self.levels: dict[str, list[np.ndarray]] = {k: [] for k in SCENARIOS + CONTROLS}
        self.n_bars = 0
        self.majority_hits = 0
        self.chance_sum = 0.0

    def summary(self) -> dict[str, Any]:
        def cat(k: str) -> np.ndarray:
            return np.concatenate(self.levels[k]) if self.levels[k] else np.zeros(0, int)

        sc = {k: level_summary(cat(k)) for k in SCENARIOS}
        ct = {k: level_summary(cat(k)) for k in CONTROLS}
        rec = float(np.mean(cat("acoustic_only") == 0)) if self.n_bars else None
        return {
            "recognition_rate": rec,
            "majority_rate": self.majority_hits / self.n_bars if self.n_bars else None,
            "chance_rate": self.chance_sum / self.n_bars if self.n_bars else None,
            "scenarios": sc,
            "controls": ct,
        }


def _evaluate_pieces(
    tests: list[tuple[Piece, list[np.ndarray]]],
    shuffle_src: list[list[np.ndarray]],
    labels: list[str],
    score: Callable[[list[np.ndarray]], np.ndarray],
    log_A: np.ndarray,
    log_start: np.ndarray,
    groups_mat: np.ndarray,
    majority: str,
    acc: _Acc,
    seed: int,
    fold: int,
    piece_rows: list[dict[str, Any]],
    unit_meters: dict[str, list[int]] | None = None,
    state_label: np.ndarray | None = None,
) -> None:
    """``log_A`` / ``log_start`` are over decoding states: the labels (``state_label`` None,
    a bigram) or an n-gram's expanded histories, state s emitting label ``state_label[s]``."""
    gdict = {u: set(v) for u, v in group_lists(groups_mat, labels).items()}
    sl = np.arange(len(labels)) if state_label is None else np.asarray(state_label)
    groups_x = groups_mat[np.ix_(sl, sl)]
    for pi, (p, bars) in enumerate(tests):
        ref = p.bar_unit_labels()
        song = set(ref)
        log_b = score(bars)[:, sl]
        log_b_sh = score(_shuffled(shuffle_src[pi], len(bars)))[:, sl]
        la, ls = log_A, log_start
        if unit_meters is not None:  # only the units danced in this piece's meter
            ok = np.array([p.meter in unit_meters.get(u, []) for u in labels])[sl]
            log_b, la, ls = decoding.restrict(log_b, log_A, log_start, ok)
            log_b_sh = decoding.restrict(log_b_sh, log_A, log_start, ok)[0]
        seeds = {
            name: np.random.default_rng([seed, fold, pi, k]) for k, name in enumerate(SCENARIOS)
        }
        paths = _decode_all(log_b, la, ls, groups_x, seeds)
        paths["shuffled_music"] = decoding.single_best(log_b_sh, la, ls)
        row: dict[str, Any] = {"piece": p.id, "fold": fold, "n_bars": len(ref)}
        for name, path in paths.items():
            pred = [labels[sl[i]] for i in path]
            lv = assessment_levels(pred, ref, gdict, song)
            acc.levels[name].append(lv)
            row[name] = round(float(lv.mean()), 4)
        acc.n_bars += len(ref)
        acc.majority_hits += sum(1 for r in ref if r == majority)
        acc.chance_sum += len(ref) / len(labels)
        piece_rows.append(row)


def _ground_truth_pr(
    corpus: Corpus, groups_mat: np.ndarray, labels: list[str]
) -> dict[str, Any] | None:
    """Precision / recall of learned groups (collapsed to figure labels) against
    ``ground_truth.exchangeable_groups`` ({figure: [figures]} or a list of groups)."""
    gt = corpus.ground_truth.get("exchangeable_groups") if corpus.ground_truth else None
    if not gt:
        return None
    figs = sorted({split_unit_label(u)[0] for u in labels})
    fi = {f: i for i, f in enumerate(figs)}
    g = np.zeros((len(figs), len(figs)), bool)
    for j, u in enumerate(labels):
        for i in np.nonzero(groups_mat[j])[0]:
            a, b = fi[split_unit_label(u)[0]], fi[split_unit_label(labels[i])[0]]
            if a != b:
                g[a, b] = True
    if isinstance(gt, dict):
        true_groups = [[f, *v] for f, v in gt.items()]
        pairs_only = True
    else:
        true_groups = [list(x) for x in gt]
        pairs_only = False
    if pairs_only:  # {f: G_f}: the true pairs are (f, g) for g in G_f, not whole cliques
        idx = fi
        truth = {
            tuple(sorted((idx[f], idx[x])))
            for f, v in gt.items()
            for x in v
            if f in idx and x in idx and f != x
        }
        sym = g | g.T
        pred = {(a, b) for a in range(len(figs)) for b in range(a + 1, len(figs)) if sym[a, b]}
        tp = len(pred & truth)
        res = {
            "true_pairs": len(truth),
            "predicted_pairs": len(pred),
            "correct_pairs": tp,
            "precision": tp / len(pred) if pred else None,
            "recall": tp / len(truth) if truth else None,
        }
    else:
        res = pair_precision_recall(g, figs, true_groups)
    res["level"] = "figure labels (bar units collapsed to their figure)"
    res["learned_groups"] = {
        figs[a]: [figs[b] for b in np.nonzero(g[a])[0]] for a in range(len(figs))
    }
    return res


def _audio_pieces(corpus: Corpus, progress: Progress | None) -> tuple[list[Piece], list[str]]:
    keep, skipped = [], []
    for p in corpus.pieces:
        if p.has_audio:
            keep.append(p)
        else:
            skipped.append(p.id)
            if progress:
                progress(f"piece {p.id}: no audio, skipped")
    if not keep:
        raise CorpusError(corpus.dir, "pieces", "no piece has audio: nothing to evaluate")
    return keep, skipped


@dataclass
class _Folds:
    """What the folds of :func:`cross_validate` share (inputs, caches) and accumulate
    (levels, per-piece rows, notes, warnings, unseen units)."""

    corpus: Corpus
    settings: TrainSettings
    feats: FeatureCache
    clusters: ClusterCache
    order: list[str]  # ids of the pieces with audio, in corpus order
    by_id: dict[str, Piece]
    bars: dict[str, list[np.ndarray]]
    seed: int
    meter_mask: bool
    notes: list[str]
    acc: _Acc = field(default_factory=_Acc)
    rows: list[dict[str, Any]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    unseen_folds: list[dict[str, Any]] = field(default_factory=list)


def cross_validate(
    corpus: Corpus,
    settings: TrainSettings | None = None,
    *,
    folds: int = 5,
    seed: int = 0,
    meter_mask: bool = False,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """k-fold cross-validation split by pieces. Returns the evaluation dict (the
    ``l2d eval --json`` content; see the module docstring and docs/choreography.md).

    meter_mask : decode each test piece only with the bar units that were danced in its
        meter in training (:func:`learn2dance.realtime.choreography.decoding.restrict`); off by default
        (the paper has one meter)."""
    settings = settings or TrainSettings(seed=seed)
    t_start = time.perf_counter()
    pieces, skipped = _audio_pieces(corpus, progress)
    feats = FeatureCache(settings.features, progress)
    clusters = ClusterCache(
        settings.affinity_scale, (settings.k_min, settings.k_max), settings.seed
    )
    bars = {p.id: feats.get(p) for p in pieces}
    by_id = {p.id: p for p in pieces}
    notes: list[str] = []
    split, split_how = fold_split([p.id for p in pieces], folds, seed, [p.meter for p in pieces])
    if split_how != "shuffled":
        notes.append(
            "folds stratified by meter: the shuffled split put every piece of a meter in "
            "one test fold"
        )
    order = [p.id for p in pieces]
    run = _Folds(corpus, settings, feats, clusters, order, by_id, bars, seed, meter_mask, notes)
    fold_info = []
    for f, test_ids in enumerate(split):
        t0 = time.perf_counter()
        info, n_train = _run_fold(run, f, test_ids)
        fold_info.append(info)
        if progress:
            progress(
                f"fold {f + 1}/{folds}: trained on {n_train} pieces, tested {len(test_ids)} ({time.perf_counter() - t0:.1f} s)"
            )
    # whole-corpus exchangeable groups for Fig. 6 and the ground-truth comparison
    full = train_choreography(corpus.subset(order), settings, features=feats, clusters=clusters)
    gdict = {u: set(v) for u, v in group_lists(full.groups, full.labels).items()}
    out = _result_header(corpus, pieces, skipped)
    out.update(run.acc.summary())
    out.update(
        {
            "mode": "cross_validation",
            "meter_mask": meter_mask,
            "folds": folds,
            "fold_split": split_how,
            "seed": seed,
            "fold_details": fold_info,
            "per_piece": run.rows,
            "exchangeable_groups": {u: sorted(v) for u, v in gdict.items()},
            "exchangeable_ground_truth": _ground_truth_pr(corpus, full.groups, full.labels),
            "labels": full.labels,
            "level_matrix": pair_level_matrix(
                full.labels, gdict, [set(p.bar_unit_labels()) for p in pieces]
            ).tolist(),
            "figure_piece_counts": _figure_piece_counts(pieces),
            "settings": settings.to_dict(),
            "notes": notes,
            "unseen_in_training": _unseen_summary(run.unseen_folds, pieces),
            "warnings": run.warnings,
            "seconds": {
                "total": round(time.perf_counter() - t_start, 3),
                "features": round(feats.elapsed, 3),
                "clustering": round(clusters.elapsed, 3),
                "audio_seconds": round(feats.seconds, 3),
            },
        }
    )
    return out


def _run_fold(run: _Folds, f: int, test_ids: list[str]) -> tuple[dict[str, Any], int]:
    """Train on every piece but ``test_ids``, evaluate on those (fold ``f``); returns the
    fold's ``fold_details`` entry and the number of training pieces."""
    t0 = time.perf_counter()
    train_c = run.corpus.subset([i for i in run.order if i not in set(test_ids)])
    train_c.pieces = [p for p in train_c.pieces if p.has_audio]
    tr = train_choreography(train_c, run.settings, features=run.feats, clusters=run.clusters)
    un = _unseen(
        [run.by_id[i] for i in test_ids], set(tr.labels), {q.meter for q in train_c.pieces}
    )
    if un["bars"]:
        run.unseen_folds.append({"fold": f, "test_pieces": list(test_ids), **un})
        run.warnings.append(
            _unseen_message(
                f"fold {f} (test pieces {', '.join(test_ids)})", un, "its training folds"
            )
        )
    majority = tr.summary["majority_unit"]
    tests = [(run.by_id[i], run.bars[i]) for i in test_ids]
    um = _unit_meters(tr.labels, train_c) if run.meter_mask else None
    la, ls, sl = _decoding_states(tr.ngram)
    _evaluate_pieces(
        tests,
        _shuffled_music_sources(run, f, test_ids),
        tr.labels,
        tr.scorer.score_bars,
        la,
        ls,
        tr.groups,
        majority,
        run.acc,
        run.seed,
        f,
        run.rows,
        um,
        sl,
    )
    info = {
        "fold": f,
        "test_pieces": list(test_ids),
        "n_labels": len(tr.labels),
        "majority_unit": majority,
        "unseen_in_training": un,
        "seconds": round(time.perf_counter() - t0, 3),
    }
    return info, len(train_c.pieces)


def _shuffled_music_sources(run: _Folds, f: int, test_ids: list[str]) -> list[list[np.ndarray]]:
    """The bars whose music each test piece gets in the shuffled-music control: the next
    test piece's, or with one test piece the next piece of the corpus (noted)."""
    if len(test_ids) > 1:
        return [run.bars[test_ids[(k + 1) % len(test_ids)]] for k in range(len(test_ids))]
    other = run.order[(run.order.index(test_ids[0]) + 1) % len(run.order)]
    run.notes.append(f"fold {f}: one test piece; shuffled_music uses piece {other}")
    return [run.bars[other]]


def _unit_meters(labels: list[str], train_c: Corpus) -> dict[str, list[int]]:
    """{unit: the meter of every training bar of it} (the ``meter_mask`` restriction)."""
    um: dict[str, list[int]] = {u: [] for u in labels}
    for q in train_c.pieces:
        for u in q.bar_unit_labels():
            um[u].append(q.meter)
    return um


def _decoding_states(ngram: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """``(log_A, log_start, state_label)`` over an n-gram's decoding states: the labels
    for a bigram (``state_label`` None), else its expanded histories."""
    if ngram.n > 2:
        ex = ngram.expanded()
        return ex["log_A"], ex["log_start"], ex["state_label"]
    return ngram.log_A_, ngram.log_start_, None


def _unseen_summary(unseen_folds: list[dict[str, Any]], pieces: list[Piece]) -> dict[str, Any]:
    """The ``unseen_in_training`` section: test bars whose unit or meter no training fold
    had, over all folds."""
    return {
        "bars": int(sum(u["bars"] for u in unseen_folds)),
        "of_bars": int(sum(p.n_bars for p in pieces)),
        "units": sorted({x for u in unseen_folds for x in u["units"]}),
        "meters": sorted({x for u in unseen_folds for x in u["meters"]}),
        "folds": unseen_folds,
    }


def _figure_piece_counts(pieces: list[Piece]) -> dict[str, Any]:
    figs = sorted({lab for p in pieces for lab, _ in p.figures})
    m = [[sum(1 for lab, _ in p.figures if lab == f) for f in figs] for p in pieces]
    return {"pieces": [p.id for p in pieces], "figures": figs, "counts": m}


def _result_header(corpus: Corpus, pieces: list[Piece], skipped: list[str]) -> dict[str, Any]:
    return {
        "corpus": corpus.name,
        "n_pieces": len(pieces),
        "n_bars": int(sum(p.n_bars for p in pieces)),
        "n_figures": len({lab for p in pieces for lab, _ in p.figures}),
        "n_units": len({u for p in pieces for u in p.bar_unit_labels()}),
        "skipped_pieces": skipped,
    }


def evaluate_model(
    model: Any,
    corpus: Corpus,
    *,
    seed: int = 0,
    meter_mask: bool = False,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Held-out evaluation of a trained :class:`~learn2dance.realtime.choreography.model.DanceModel`
    on the pieces of ``corpus`` (L1 uses the model's G, L2 the test piece's own labels;
    units the model does not know can never match)."""
    t_start = time.perf_counter()
    pieces, skipped = _audio_pieces(corpus, progress)
    feats = FeatureCache(model.features, progress)
    bars = {p.id: feats.get(p) for p in pieces}
    order = [p.id for p in pieces]
    tests = [(p, bars[p.id]) for p in pieces]
    src = [bars[order[(k + 1) % len(order)]] for k in range(len(order))]
    counts = model.meta.get("training", {}).get("unit_counts", {})
    majority = model.meta.get("training", {}).get("majority_unit") or (
        max(counts, key=counts.get) if counts else model.labels[0]
    )
    acc = _Acc()
    rows: list[dict[str, Any]] = []
    sl, la, ls = model.states()
    _evaluate_pieces(
        tests,
        src,
        model.labels,
        model.score_bars,
        la,
        ls,
        model.groups,
        majority,
        acc,
        seed,
        0,
        rows,
        model.unit_meters if meter_mask else None,
        None if model.state_label is None else sl,
    )
    unknown = sorted({u for p in pieces for u in p.bar_unit_labels()} - set(model.labels))
    un = _unseen(pieces, set(model.labels), set(model.meters))
    warnings = [_unseen_message("test corpus", un, "the model's training")] if un["bars"] else []
    gdict = {u: set(v) for u, v in group_lists(model.groups, model.labels).items()}
    out = _result_header(corpus, pieces, skipped)
    out.update(acc.summary())
    out.update(
        {
            "mode": "held_out",
            "meter_mask": meter_mask,
            "model": str(model.path),
            "seed": seed,
            "per_piece": rows,
            "units_unknown_to_model": unknown,
            "unseen_in_training": un,
            "warnings": warnings,
            "exchangeable_groups": {u: sorted(v) for u, v in gdict.items()},
            "exchangeable_ground_truth": _ground_truth_pr(corpus, model.groups, model.labels),
            "labels": list(model.labels),
            "level_matrix": pair_level_matrix(
                model.labels, gdict, [set(p.bar_unit_labels()) for p in pieces]
            ).tolist(),
            "figure_piece_counts": _figure_piece_counts(pieces),
            "notes": ["shuffled_music: each piece gets the next test piece's music"]
            if len(order) > 1
            else ["shuffled_music: one test piece, so it gets its own music (not a control)"],
            "seconds": {
                "total": round(time.perf_counter() - t_start, 3),
                "features": round(feats.elapsed, 3),
                "audio_seconds": round(feats.seconds, 3),
            },
        }
    )
    return out


def format_table(res: dict[str, Any]) -> str:
    """A text table like the paper's Table I (APS) with the level fractions (Fig. 7)."""
    lines = [
        f"{'Synthesis scenario':<28} {'APS':>6}   "
        + "  ".join(f"{n.split()[0]:>5}" for n in LEVEL_NAMES),
        "-" * 62,
    ]
    for group in ("scenarios", "controls"):
        for k, v in res[group].items():
            if v["aps"] is None:
                continue
            lv = "  ".join(f"{100 * f:4.1f}%" for f in v["levels"])
            lines.append(f"{SCENARIO_TITLES.get(k, k):<28} {v['aps']:6.3f}   {lv}")
        if group == "scenarios":
            lines.append("-" * 62)

    def pct(x: float | None) -> str:
        return "n/a" if x is None else f"{100 * x:.1f}%"

    lines.append("-" * 62)
    lines.append(
        f"recognition rate (acoustic-only accuracy) {pct(res['recognition_rate'])}; "
        f"majority {pct(res['majority_rate'])}; chance {pct(res.get('chance_rate'))}"
    )
    lines.append(
        f"{res['n_pieces']} pieces, {res['n_bars']} bars, {res['n_figures']} figures ({res['n_units']} bar units)"
    )
    gt = res.get("exchangeable_ground_truth")
    if gt:
        lines.append(
            f"exchangeable groups vs designed: precision {pct(gt['precision'])}, recall {pct(gt['recall'])} ({gt['correct_pairs']}/{gt['predicted_pairs']} predicted pairs, {gt['true_pairs']} true)"
        )
    return "\n".join(lines)


def unit_counts(pieces: list[Piece]) -> Counter:
    return Counter(u for p in pieces for u in p.bar_unit_labels())
