"""Pool the live-decoding APS gaps of several ``eval_live.py --json`` runs (corpora).

The gap of a variant is ``(sum of its penalties - sum of offline single best's) / bars``
over every held-out piece of every run, and its 95 % interval a paired bootstrap over
pieces, stratified by run (each resample draws, from every corpus, as many of its pieces
as it has), so the pooled set keeps the corpora's sizes.

Usage::

    python -m tests.benchmarks.pool_live_gaps waltz.json chacha.json rumba.json [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

BASE = "offline_single_best"


def pool(runs: list[dict], n_boot: int = 2000, seed: int = 0) -> dict:
    """Pooled gap and stratified-bootstrap 95 % interval of every variant in all runs."""
    for r in runs:
        if "per_piece" not in r:
            raise SystemExit(f"{r.get('corpus')}: no per_piece field (rerun eval_live.py)")
    names = [
        n for n in runs[0]["per_piece"] if n != BASE and all(n in r["per_piece"] for r in runs)
    ]
    rng = np.random.default_rng(seed)
    draws = [
        rng.integers(0, len(r["per_piece"][BASE]), size=(n_boot, len(r["per_piece"][BASE])))
        for r in runs
    ]
    out = {
        "corpora": [r["corpus"] for r in runs],
        "pieces": sum(len(r["per_piece"][BASE]) for r in runs),
    }
    res = {}
    for name in names:
        d_all, n_all, bd, bn = [], [], np.zeros(n_boot), np.zeros(n_boot)
        for r, dr in zip(runs, draws, strict=True):
            v = np.asarray(r["per_piece"][name], float)
            b = np.asarray(r["per_piece"][BASE], float)
            d = v[:, 0] - b[:, 0]
            d_all.append(d)
            n_all.append(b[:, 1])
            bd += d[dr].sum(axis=1)
            bn += b[:, 1][dr].sum(axis=1)
        gap = float(np.concatenate(d_all).sum() / np.concatenate(n_all).sum())
        lo, hi = np.percentile(bd / bn, [2.5, 97.5])
        res[name] = {"gap": round(gap, 4), "ci95": [round(float(lo), 4), round(float(hi), 4)]}
    out["bars"] = int(sum(np.asarray(r["per_piece"][BASE])[:, 1].sum() for r in runs))
    out["results"] = res
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("runs", nargs="+", help="eval_live.py --json outputs")
    ap.add_argument("--bootstrap", type=int, default=2000)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    runs = [json.load(open(p)) for p in a.runs]
    runs = [r["details"] if "benchmark" in r else r for r in runs]  # record.py files
    out = pool(runs, a.bootstrap)
    print(f"{out['pieces']} held-out pieces, {out['bars']} bars: {', '.join(out['corpora'])}")
    print(f"{'variant':24s} {'gap':>7s}  95% CI (pieces, stratified by corpus)")
    for name, r in out["results"].items():
        print(f"{name:24s} {r['gap']:+7.3f}  [{r['ci95'][0]:+.3f}, {r['ci95'][1]:+.3f}]")
    if a.json:
        from tests.benchmarks.record import figure, write

        figs = [
            figure(
                f"APS gap, {name} (95 % interval {r['ci95'][0]:+.3f}, {r['ci95'][1]:+.3f})",
                r["gap"],
                digits=3,
                readme=name == "live",
            )
            for name, r in out["results"].items()
        ]
        title = f"Online decoding, pooled: {out['pieces']} pieces, {out['bars']} bars"
        write(a.json, "tests.benchmarks.pool_live_gaps", title, figs, out, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
