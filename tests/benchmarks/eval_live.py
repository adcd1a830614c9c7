"""Online decoding quality on held-out pieces (k-fold CV split by pieces).

For each fold the choreography models are trained on the other pieces
(``offline.train.train_choreography``, the code of ``l2d eval``), and each held-out piece
is decoded from its bar features (the corpus bars, so the decoders and not the beat
tracker are compared) in these ways:

- ``offline_single_best``: the offline Viterbi path (what ``l2d synth`` / ``l2d eval`` give);
- ``live``: the live engine's committed figures (:class:`OnlineDecoder`, look-ahead 0:
  bar t is committed from the evidence of bars < t plus the anticipated emission);
- ``lag_L`` (L = 0, 1, 2, 4): the fixed-lag smoothed stream (bar s published with the
  evidence of bars <= s + L);
- ``lookahead_N`` (N = 1, 2, 4): committed figures when replay may analyse N bars ahead
  (evidence of bars < t + N);
- ``live_flat``: ``live`` with anticipation off (flat emission for bar t), an ablation;
- ``live_path``: ``live`` with ``commit_rule="path"`` (follow the lattice with the single
  best match's emission instead of minimising the expected penalty), an ablation;
- ``live_oracle_structure`` (only for corpora whose pieces record their form, i.e. the
  demo corpus's ``source.bar_sections``): a bound, not a method: anticipation is told
  exactly which earlier bars repeat bar t (same section letter and position in the
  phrase); bars of a section heard for the first time get no anticipation. It shows how
  much of the live gap any structure-based anticipation could remove;
- ``live_recover_history``: ``live`` with the ``history`` recovery rule (ablation);
- ``live_likely`` / ``live_exchangeable`` beside the offline ``likely`` / ``exchangeable``.

Each is scored with the paper's assessment levels (APS, L0..L3 fractions) against the
piece's true labels, and the gap ``APS(variant) - APS(offline_single_best)`` is reported
(target for ``live``: <= 0.15).

The gap's 95 % interval is a paired bootstrap over the held-out pieces (``--bootstrap``):
with a handful of pieces the gaps of the real corpora are within it of 0.

    python -m tests.benchmarks.eval_live CORPUS_DIR [--folds 5] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from learn2dance.offline.corpus.format import load_corpus
from learn2dance.offline.evaluation.choreography import assessment_levels, level_summary
from learn2dance.offline.training.exchangeable import group_lists
from learn2dance.offline.training.train import (
    ClusterCache,
    FeatureCache,
    TrainSettings,
    train_choreography,
)
from learn2dance.realtime.choreography import decoding
from learn2dance.realtime.choreography.model import penalty_of_mask
from learn2dance.realtime.choreography.online_decoder import OnlineDecoder
from learn2dance.realtime.engine.streaming_features import bar_descriptor

LAGS = (0, 1, 2, 4)
LOOKAHEADS = (1, 2, 4)


def gap_bootstrap(levels: dict, n_boot: int = 2000, seed: int = 0) -> dict:
    """95 % interval of each variant's APS gap to offline single best, by a paired
    bootstrap over held-out pieces (resample pieces with replacement; the gap of a
    resample is computed over all bars of its pieces, as the reported gap is)."""
    base = levels["offline_single_best"]
    n = len(base)
    if n < 2 or n_boot < 1:
        return {}
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, n, size=(n_boot, n))
    nb = np.array([len(x) for x in base], float)
    out = {}
    for name, v in levels.items():
        if name == "offline_single_best" or len(v) != n:
            continue
        # per piece: sum of (variant - offline) penalties over its bars
        d = np.array(
            [
                np.sum(np.asarray(a, float)) - np.sum(np.asarray(b, float))
                for a, b in zip(v, base, strict=True)
            ]
        )
        g = d[draws].sum(axis=1) / nb[draws].sum(axis=1)
        out[name] = [round(float(x), 4) for x in np.percentile(g, [2.5, 97.5])]
    return out


def committed(
    dec: OnlineDecoder, log_b: np.ndarray, desc: list, lookahead: int, mask=None
) -> list[int]:
    """Drive the decoder as the engine does: commit bar t once bars < t + N are observed
    (``mask``: the piece's meter's units, passed to every commit as the engine does for
    multi-meter models; unheard bars only use it)."""
    T = log_b.shape[0]
    out, k = [], 0
    for t in range(T):
        while k < min(T, t + lookahead):
            dec.observe(k, log_b[k], desc[k])
            k += 1
        out.append(dec.commit(t, meter_mask=mask if lookahead == 0 else None).state)
        if lookahead == 0:
            dec.observe(k, log_b[k], desc[k])
            k += 1
    return out


class StructureOracle(OnlineDecoder):
    """Anticipation told the piece's true repetition structure (a bound; see docstring)."""

    def __init__(self, *a, keys: list, **kw) -> None:
        self._keys = keys
        super().__init__(*a, **kw)

    def _matches(self, t: int):
        bars = [h[0] for h in self._desc]
        if not bars or bars[-1] != t - 1:
            return None
        cand = [
            i
            for i in range(len(bars) - 1)
            if bars[i + 1] == bars[i] + 1 and self._keys[bars[i + 1]] == self._keys[t]
        ]
        return (cand, np.zeros(len(cand))) if cand else None


def structure_keys(piece) -> list | None:
    """(section letter, position in phrase) per bar from a demo piece's ``source``."""
    src = piece.source or {}
    sec, plen = src.get("bar_sections"), src.get("phrase_bars")
    if not sec or not plen:
        return None
    return [(s[0], i % int(plen)) for i, s in enumerate(sec)]


def smoothed(dec: OnlineDecoder, log_b: np.ndarray, desc: list) -> list[int]:
    T = log_b.shape[0]
    pub = {}
    for t in range(T):
        r = dec.observe(t, log_b[t], desc[t])
        if r is not None:
            pub[r[0]] = r[1]
    for b, s in dec.flush():
        pub[b] = s
    return [pub[t] for t in range(T)]


@dataclass
class FoldModel:
    """One fold's trained models, in the form the decoders take them."""

    labels: list[str]
    A: np.ndarray
    pi: np.ndarray
    G: np.ndarray
    gdict: dict[str, set[str]]
    scorer: Any
    unit_meters: dict[str, set[int]]  # unit -> meters of the training pieces it occurs in
    use_mask: bool


@dataclass
class HeldOut:
    """One held-out piece as every decoder variant reads it."""

    log_b: np.ndarray
    desc: list
    mask: np.ndarray | None
    seed: int
    keys: list | None  # structure keys (``structure_keys``) when they cover every bar
    n_bars: int


def _live(m: FoldModel, x: HeldOut, lookahead: int = 0, decoder=OnlineDecoder, **kw) -> list[int]:
    """Committed figures of ``decoder(A, pi, groups=G, **kw)`` (the piece's meter mask is
    passed at look-ahead 0, as the engine does)."""
    dec = decoder(m.A, m.pi, groups=m.G, **kw)
    return committed(dec, x.log_b, x.desc, lookahead, x.mask if lookahead == 0 else None)


def _oracle(m: FoldModel, x: HeldOut) -> list[int] | None:
    """``live`` with anticipation told the true structure; None without a recorded form."""
    if x.keys is None:
        return None
    return _live(m, x, decoder=StructureOracle, keys=x.keys)


def _lagged(m: FoldModel, x: HeldOut, lag: int) -> list[int]:
    return smoothed(OnlineDecoder(m.A, m.pi, lag=lag, groups=m.G), x.log_b, x.desc)


Variant = Callable[[FoldModel, HeldOut], "list[int] | None"]

#: the decoder variants of the module docstring, in report order (None: not applicable)
VARIANTS: tuple[tuple[str, Variant], ...] = (
    ("offline_single_best", lambda m, x: list(decoding.single_best(x.log_b, m.A, m.pi))),
    ("offline_likely", lambda m, x: list(decoding.likely(x.log_b, m.A, m.pi, x.seed))),
    (
        "offline_exchangeable",
        lambda m, x: list(decoding.exchangeable(x.log_b, m.A, m.pi, m.G, x.seed)),
    ),
    ("live", _live),
    ("live_recover_history", partial(_live, recover="history")),
    ("live_flat", partial(_live, anticipate="flat")),
    ("live_path", partial(_live, commit_rule="path")),
    ("live_oracle_structure", _oracle),
    ("live_likely", lambda m, x: _live(m, x, mode="likely", seed=x.seed)),
    ("live_exchangeable", lambda m, x: _live(m, x, mode="exchangeable", seed=x.seed)),
    *((f"lag_{L}", partial(_lagged, lag=L)) for L in LAGS),
    *((f"lookahead_{N}", partial(_live, lookahead=N)) for N in LOOKAHEADS),
    ("lookahead_all", lambda m, x: _live(m, x, lookahead=x.n_bars)),
)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("corpus")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    ap.add_argument(
        "--meter-mask",
        choices=("auto", "on", "off"),
        default="auto",
        help="dance each bar with the units of its piece's meter, as l2d live / l2d synth do "
        "for multi-meter models (auto: on when the training pieces have several meters)",
    )
    ap.add_argument(
        "--bootstrap",
        type=int,
        default=2000,
        help="paired bootstrap resamples over pieces for the gap's 95%% interval (0 = off)",
    )
    return ap.parse_args(argv)


def train_fold(
    corpus, train_ids: list[str], settings: TrainSettings, feats, clusters, meter_mask: str
) -> FoldModel:
    """Train the choreography models on ``train_ids`` (pieces with audio) for one fold."""
    train_c = corpus.subset(train_ids)
    train_c.pieces = [p for p in train_c.pieces if p.has_audio]
    tr = train_choreography(train_c, settings, features=feats, clusters=clusters)
    labels = tr.labels
    gdict = {u: set(v) for u, v in group_lists(tr.groups, labels).items()}
    um: dict[str, set[int]] = {u: set() for u in labels}
    for q in train_c.pieces:
        for u in q.bar_unit_labels():
            um.setdefault(u, set()).add(q.meter)
    n_meters = len({q.meter for q in train_c.pieces if q.meter in (2, 3, 4)})
    use_mask = meter_mask == "on" or (meter_mask == "auto" and n_meters > 1)
    A, pi, G = tr.ngram.log_A_, tr.ngram.log_start_, np.asarray(tr.groups, bool)
    return FoldModel(labels, A, pi, G, gdict, tr.scorer, um, use_mask)


def held_out(m: FoldModel, p, bl: np.ndarray, seed: int) -> HeldOut:
    """The decoder input of held-out piece ``p`` (bar features ``bl``)."""
    log_b = m.scorer.score_bars(bl)
    mask = None
    if m.use_mask:  # the engine's rule (DecodingStates.meter_penalty), the true meter
        mk = np.array([p.meter in m.unit_meters.get(u, set()) for u in m.labels])
        pen = penalty_of_mask(mk)
        if pen is not None:
            mask = mk
            log_b = log_b + pen[None, :]
    desc = [bar_descriptor(b) for b in bl]
    keys = structure_keys(p)
    if keys is not None and len(keys) != len(bl):
        keys = None
    return HeldOut(log_b, desc, mask, seed, keys, len(bl))


def score_piece(levels: dict[str, list[np.ndarray]], m: FoldModel, p, x: HeldOut) -> None:
    """Decode ``x`` with every variant; append its assessment levels to ``levels``."""
    ref = p.bar_unit_labels()
    song = set(ref)
    for name, decode in VARIANTS:
        path = decode(m, x)
        if path is not None:
            pred = [m.labels[i] for i in path]
            levels.setdefault(name, []).append(assessment_levels(pred, ref, m.gdict, song))


def run_folds(
    args: argparse.Namespace, corpus, pieces: list, bars: dict, settings, feats, clusters
) -> tuple[dict[str, list[np.ndarray]], list[float]]:
    """The k-fold loop: per variant the levels of every held-out piece; s per fold."""
    ids = [p.id for p in pieces]
    perm = np.random.default_rng(args.seed).permutation(len(ids))
    split = [[ids[i] for i in part] for part in np.array_split(perm, args.folds)]
    by_id = {p.id: p for p in pieces}
    levels: dict[str, list[np.ndarray]] = {}
    timing = []
    for f, test_ids in enumerate(split):
        t0 = time.perf_counter()
        train_ids = [i for i in ids if i not in set(test_ids)]
        m = train_fold(corpus, train_ids, settings, feats, clusters, args.meter_mask)
        for pi_k, pid in enumerate(test_ids):
            seed = int(np.random.default_rng([args.seed, f, pi_k]).integers(1 << 30))
            score_piece(levels, m, by_id[pid], held_out(m, by_id[pid], bars[pid], seed))
        timing.append(round(time.perf_counter() - t0, 2))
        print(
            f"fold {f + 1}/{args.folds}: {len(test_ids)} test pieces, {len(m.labels)} labels "
            f"({timing[-1]} s)",
            file=sys.stderr,
            flush=True,
        )
    return levels, timing


def summarise(levels: dict[str, list[np.ndarray]], n_boot: int) -> dict[str, dict]:
    """Per variant: APS and levels, the gap to offline single best and its interval."""
    res = {name: level_summary(np.concatenate(v)) for name, v in levels.items()}
    base = res["offline_single_best"]["aps"]
    for r in res.values():
        r["gap_vs_offline_single_best"] = round(r["aps"] - base, 4)
    ci = gap_bootstrap(levels, n_boot=n_boot, seed=0)
    for name, r in res.items():
        if name in ci:
            r["gap_ci95"] = ci[name]
    return res


def print_table(res: dict[str, dict]) -> None:
    print(f"{'variant':24s} {'APS':>6s} {'gap':>7s}  L0    L1    L2    L3   gap 95% CI (pieces)")
    for name, r in res.items():
        lv = " ".join(f"{x:.2f}" for x in r["levels"])
        c = r.get("gap_ci95")
        cs = f"  [{c[0]:+.3f}, {c[1]:+.3f}]" if c else ""
        print(f"{name:24s} {r['aps']:6.3f} {r['gap_vs_offline_single_best']:+7.3f}  {lv}{cs}")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    threadpool_limits(1)
    t_start = time.perf_counter()
    corpus = load_corpus(args.corpus)
    pieces = [p for p in corpus.pieces if p.has_audio]
    settings = TrainSettings(seed=args.seed)
    feats = FeatureCache(settings.features, None)
    clusters = ClusterCache(
        settings.affinity_scale, (settings.k_min, settings.k_max), settings.seed
    )
    bars = {p.id: feats.get(p) for p in pieces}
    levels, timing = run_folds(args, corpus, pieces, bars, settings, feats, clusters)
    res = summarise(levels, args.bootstrap)
    out = {
        "corpus": args.corpus,
        "folds": args.folds,
        "n_pieces": len(pieces),
        "n_bars": int(sum(len(bars[p.id]) for p in pieces)),
        "results": res,
        "fold_seconds": timing,
        "seconds": round(time.perf_counter() - t_start, 1),
        "note": "bars = the corpus's labelled bars (decoders compared, tracker excluded)",
        "meter_mask": args.meter_mask,
        # per variant, per held-out piece (same order in every variant): [sum of the
        # assessment penalties over its bars, number of bars]; pool_live_gaps.py pools them
        "per_piece": {
            name: [[int(np.sum(np.asarray(x, int))), len(x)] for x in v]
            for name, v in levels.items()
        },
    }
    print_table(res)
    if args.json:
        from tests.benchmarks.record import write

        write(
            args.json,
            "tests.benchmarks.eval_live",
            f"Online decoding quality ({out['n_pieces']} pieces, {out['n_bars']} bars)",
            headline(res),
            out,
        )
    return 0


def headline(res: dict) -> list[dict]:
    """APS gap of each online variant against offline single best (docs/results.md)."""
    from tests.benchmarks.record import figure

    figs = [figure("APS, offline single best", res["offline_single_best"]["aps"], digits=3)]
    for name, r in res.items():
        if name == "offline_single_best":
            continue
        c = r.get("gap_ci95")
        ci = f" (95 % interval {c[0]:+.3f}, {c[1]:+.3f})" if c else ""
        figs.append(
            figure(
                f"APS gap, {name}{ci}",
                r["gap_vs_offline_single_best"],
                digits=3,
            )
        )
    return figs


if __name__ == "__main__":
    sys.exit(main())
