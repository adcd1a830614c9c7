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


def main() -> int:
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
    args = ap.parse_args()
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
    ids = [p.id for p in pieces]
    perm = np.random.default_rng(args.seed).permutation(len(ids))
    split = [[ids[i] for i in part] for part in np.array_split(perm, args.folds)]
    by_id = {p.id: p for p in pieces}
    levels: dict[str, list[np.ndarray]] = {}
    timing = []

    def add(name: str, path: list[int], labels, ref, gdict, song) -> None:
        pred = [labels[i] for i in path]
        levels.setdefault(name, []).append(assessment_levels(pred, ref, gdict, song))

    for f, test_ids in enumerate(split):
        t0 = time.perf_counter()
        train_c = corpus.subset([i for i in ids if i not in set(test_ids)])
        train_c.pieces = [p for p in train_c.pieces if p.has_audio]
        tr = train_choreography(train_c, settings, features=feats, clusters=clusters)
        labels = tr.labels
        A, pi, G = tr.ngram.log_A_, tr.ngram.log_start_, np.asarray(tr.groups, bool)
        gdict = {u: set(v) for u, v in group_lists(tr.groups, labels).items()}
        um: dict[str, set[int]] = {u: set() for u in labels}
        for q in train_c.pieces:
            for u in q.bar_unit_labels():
                um.setdefault(u, set()).add(q.meter)
        n_meters = len({q.meter for q in train_c.pieces if q.meter in (2, 3, 4)})
        use_mask = args.meter_mask == "on" or (args.meter_mask == "auto" and n_meters > 1)
        for pi_k, pid in enumerate(test_ids):
            p = by_id[pid]
            ref = p.bar_unit_labels()
            song = set(ref)
            bl = bars[pid]
            log_b = tr.scorer.score_bars(bl)
            mask = pen = None
            if use_mask:  # the engine's rule (DecodingStates.meter_penalty), the true meter
                mk = np.array([p.meter in um.get(u, set()) for u in labels])
                pen = penalty_of_mask(mk)
            if pen is not None:
                mask = mk
                log_b = log_b + pen[None, :]
            desc = [bar_descriptor(b) for b in bl]
            seed = int(np.random.default_rng([args.seed, f, pi_k]).integers(1 << 30))
            add(
                "offline_single_best",
                list(decoding.single_best(log_b, A, pi)),
                labels,
                ref,
                gdict,
                song,
            )
            add(
                "offline_likely",
                list(decoding.likely(log_b, A, pi, seed)),
                labels,
                ref,
                gdict,
                song,
            )
            add(
                "offline_exchangeable",
                list(decoding.exchangeable(log_b, A, pi, G, seed)),
                labels,
                ref,
                gdict,
                song,
            )
            add(
                "live",
                committed(OnlineDecoder(A, pi, groups=G), log_b, desc, 0, mask),
                labels,
                ref,
                gdict,
                song,
            )
            add(
                "live_recover_history",
                committed(OnlineDecoder(A, pi, groups=G, recover="history"), log_b, desc, 0, mask),
                labels,
                ref,
                gdict,
                song,
            )
            add(
                "live_flat",
                committed(OnlineDecoder(A, pi, groups=G, anticipate="flat"), log_b, desc, 0, mask),
                labels,
                ref,
                gdict,
                song,
            )
            add(
                "live_path",
                committed(OnlineDecoder(A, pi, groups=G, commit_rule="path"), log_b, desc, 0, mask),
                labels,
                ref,
                gdict,
                song,
            )
            keys = structure_keys(p)
            if keys is not None and len(keys) == len(bl):
                add(
                    "live_oracle_structure",
                    committed(StructureOracle(A, pi, groups=G, keys=keys), log_b, desc, 0, mask),
                    labels,
                    ref,
                    gdict,
                    song,
                )
            add(
                "live_likely",
                committed(
                    OnlineDecoder(A, pi, mode="likely", seed=seed, groups=G), log_b, desc, 0, mask
                ),
                labels,
                ref,
                gdict,
                song,
            )
            add(
                "live_exchangeable",
                committed(
                    OnlineDecoder(A, pi, mode="exchangeable", seed=seed, groups=G),
                    log_b,
                    desc,
                    0,
                    mask,
                ),
                labels,
                ref,
                gdict,
                song,
            )
            for L in LAGS:
                add(
                    f"lag_{L}",
                    smoothed(OnlineDecoder(A, pi, lag=L, groups=G), log_b, desc),
                    labels,
                    ref,
                    gdict,
                    song,
                )
            for N in LOOKAHEADS:
                add(
                    f"lookahead_{N}",
                    committed(OnlineDecoder(A, pi, groups=G), log_b, desc, N),
                    labels,
                    ref,
                    gdict,
                    song,
                )
            add(
                "lookahead_all",
                committed(OnlineDecoder(A, pi, groups=G), log_b, desc, len(bl)),
                labels,
                ref,
                gdict,
                song,
            )
        timing.append(round(time.perf_counter() - t0, 2))
        print(
            f"fold {f + 1}/{args.folds}: {len(test_ids)} test pieces, {len(labels)} labels "
            f"({timing[-1]} s)",
            file=sys.stderr,
            flush=True,
        )
    res = {name: level_summary(np.concatenate(v)) for name, v in levels.items()}
    base = res["offline_single_best"]["aps"]
    for r in res.values():
        r["gap_vs_offline_single_best"] = round(r["aps"] - base, 4)
    ci = gap_bootstrap(levels, n_boot=args.bootstrap, seed=0)
    for name, r in res.items():
        if name in ci:
            r["gap_ci95"] = ci[name]
    out = {
        "corpus": args.corpus,
        "folds": args.folds,
        "n_pieces": len(pieces),
        "n_bars": int(sum(len(bars[i]) for i in ids)),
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
    print(f"{'variant':24s} {'APS':>6s} {'gap':>7s}  L0    L1    L2    L3   gap 95% CI (pieces)")
    for name, r in res.items():
        lv = " ".join(f"{x:.2f}" for x in r["levels"])
        c = r.get("gap_ci95")
        cs = f"  [{c[0]:+.3f}, {c[1]:+.3f}]" if c else ""
        print(f"{name:24s} {r['aps']:6.3f} {r['gap_vs_offline_single_best']:+7.3f}  {lv}{cs}")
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
