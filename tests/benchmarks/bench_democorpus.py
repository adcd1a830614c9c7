"""Benchmark the procedural demo corpus: generation and validation time, and how well the
music carries its bar patterns (chroma margin; also with the team's CSCC features).

    OMP_NUM_THREADS=1 python -m tests.benchmarks.bench_democorpus [--pieces 16] [--seed 0]
        [--json OUT]

Prints one line per measurement; ``--json`` writes them for docs/results.md.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from learn2dance.offline.corpus.demo import generate_demo_corpus  # noqa: E402
from learn2dance.offline.corpus.format import load_corpus, summarize  # noqa: E402
from tests.benchmarks.record import figure, write  # noqa: E402
from tests.support.chroma import bar_chroma  # noqa: E402


def margin(x: np.ndarray, pats: np.ndarray) -> tuple[float, float]:
    """(mean within / mean between distance overall, worst per-pattern ratio)."""
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    same = pats[:, None] == pats[None]
    off = ~np.eye(len(pats), dtype=bool)
    overall = d[same & off].mean() / d[~same].mean()
    worst = 0.0
    for q in np.unique(pats):
        m = pats == q
        w = d[np.ix_(m, m)][~np.eye(m.sum(), dtype=bool)].mean()
        worst = max(worst, w / d[np.ix_(m, ~m)].mean())
    return float(overall), float(worst)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pieces", type=int, default=16, help="pieces (default 16)")
    ap.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    ap.add_argument("--json", help="write the numbers here (docs/results.md)")
    a = ap.parse_args()
    figs = []
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        out = generate_demo_corpus(Path(tmp) / "c", seed=a.seed, n_pieces=a.pieces)
        t_gen = time.perf_counter() - t0
        t0 = time.perf_counter()
        c = load_corpus(out, deep=True)
        t_chk = time.perf_counter() - t0
        s = summarize(c)
        print(
            f"generate {a.pieces} pieces ({s['bars']} bars, {s['audio_seconds'] / 60:.1f} min "
            f"audio): {t_gen:.2f} s"
        )
        print(f"deep check: {t_chk:.2f} s")
        figs += [
            figure("bars", s["bars"]),
            figure("audio", s["audio_seconds"] / 60, "min", digits=3),
            figure(f"generation of {a.pieces} pieces", t_gen, "s", digits=3),
            figure("deep validation", t_chk, "s", digits=3),
        ]
        xs, cs, pats = [], [], []
        try:
            from learn2dance.realtime.choreography.cscc import (
                FeatureSettings,
                bar_features,
                cscc,
                frame_times,
            )
        except ImportError:  # features module not in this checkout
            cscc = None
        for p in c.pieces:
            y, sr = p.load_audio()
            xs.append(bar_chroma(y, sr, p.bar_times))
            pats += p.source["bar_patterns"]
            if cscc is not None:
                st = FeatureSettings()
                f = cscc(y, sr, st)
                bars = bar_features(f, frame_times(len(f), st), p.bar_times)
                cs.append(np.stack([b[:, :12].mean(0) for b in bars]))
        pats = np.array(pats)
        o, w = margin(np.concatenate(xs), pats)
        print(f"chroma C4-B8 bar means: within/between = {o:.3f} (worst pattern {w:.3f})")
        figs.append(figure("chroma bar means: within / between distance", o, digits=3))
        figs.append(figure("chroma bar means: worst pattern", w, digits=3))
        if cs:
            o, w = margin(np.concatenate(cs), pats)
            print(f"CSCC (12 static, bar means): within/between = {o:.3f} (worst pattern {w:.3f})")
            figs.append(figure("CSCC bar means: within / between distance", o, digits=3))
            figs.append(figure("CSCC bar means: worst pattern", w, digits=3))
    if a.json:
        title = f"Demo corpus ({a.pieces} pieces, seed {a.seed})"
        write(a.json, "tests.benchmarks.bench_democorpus", title, figs)


if __name__ == "__main__":
    main()
