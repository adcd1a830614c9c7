"""Motion-quality report: generated vs real held-out motion on the same music.

    python -m tests.benchmarks.eval_motion CORPUS_DIR [--folds 4] [--fps 30] [--seed 0]
        [--n-states 5] [--json OUT.json]

For each fold, the figure models H^d are trained on the other pieces; every held-out piece
with motion is then generated with its *true* bar units and bar times (so the comparison
isolates motion quality from figure choice) at ``--fps``, and both the real and the
generated motion are scored with :mod:`learn2dance.offline.evaluation.motion_metrics` against the
piece's music beats (``piece.json["beats"]`` when present, else tracked in its audio).

The report also gives the per-frame log-likelihood under H^d of the real and of the
generated bars of every figure label (mean over all held-out bars of the figure).

Checks printed at the end (issue 5): generated BAS >= real BAS; the largest generated
pose change at a bar boundary <= the 99th percentile of the real motion's frame-to-frame
pose change; generated angles within the training range.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")


#: the per-clip metrics of the summary table (``_max`` / ``excess_deg``: worst piece,
#: the others: mean over pieces)
KEYS = [
    "bas",
    "bas_sigma_0.1",
    "n_kinematic_beats",
    "foot_skating",
    "boundary_change_max",
    "within_change_p99",
    "change_p99",
    "boundary_jump_max",
    "within_jump_p99",
    "jump_p99",
    "loglik_per_frame",
    "angle_outside_fraction",
    "angle_max_excess_deg",
]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    from learn2dance.realtime.motion.figure_models import DEFAULT_BEAT_ACCENT

    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("corpus")
    ap.add_argument(
        "--folds", type=int, default=4, help="cross-validation folds over pieces (default 4)"
    )
    ap.add_argument(
        "--fps", type=float, default=30.0, help="output frame rate of generated motion (default 30)"
    )
    ap.add_argument(
        "--seed", type=int, default=0, help="seed of training and generation (default 0)"
    )
    ap.add_argument("--n-states", type=int, default=5, help="HMM states per unit (default 5)")
    ap.add_argument(
        "--max-pieces", type=int, default=0, help="use only the first N pieces (0 = all)"
    )
    ap.add_argument("--json", help="write the full report as JSON")
    ap.add_argument(
        "--no-beat-phase",
        action="store_true",
        help="time-linear bar phase in training and generation",
    )
    ap.add_argument(
        "--retime",
        choices=("none", "root", "pose"),
        default="root",
        help="mean-trajectory re-timing in training (default root; see train_figure_models)",
    )
    ap.add_argument(
        "--no-adaptive",
        action="store_true",
        help="fixed boundary smoothing window (delta = 0.2 s) instead of the adaptive one",
    )
    ap.add_argument(
        "--accent",
        type=float,
        default=DEFAULT_BEAT_ACCENT,
        help=f"beat-accent strength of the generated motion (default {DEFAULT_BEAT_ACCENT:g}, 0 = none)",
    )
    return ap.parse_args(argv)


def train_fold(a: argparse.Namespace, corpus, train_ids: list[str], labels: list[str]):
    """The figure models H^d trained on ``train_ids`` and the size of that training set."""
    from learn2dance.offline.training.figure_models import train_figure_models
    from learn2dance.realtime.motion.figure_models import FigureModels

    train = corpus.subset(train_ids)
    meta, arr = train_figure_models(
        train,
        labels,
        n_states=a.n_states,
        seed=a.seed,
        beat_phase=not a.no_beat_phase,
        retime=a.retime,
    )
    return FigureModels.from_model(meta, arr), len(meta["labels"]), len(train.pieces)


def music_beats(p) -> np.ndarray:
    """The piece's beat times: ``piece.json["beats"]`` when present, else tracked."""
    if p.beats is not None and len(p.beats):
        return p.beats[:, 0]
    from learn2dance.realtime.beats.offline import track_offline

    y, sr = p.load_audio()
    return track_offline(y, sr, meter=p.meter).beats


def score_piece(a: argparse.Namespace, fm, p, k: int) -> dict | None:
    """Generate held-out piece ``p`` (fold ``k``) on its true units and score real and
    generated motion; None (a note on stderr) for a piece without audio."""
    from learn2dance.offline.evaluation.motion_metrics import MotionClip, evaluate_clip
    from learn2dance.offline.synthesis.synth import synthesize_motion

    m = p.load_motion()
    if not p.has_audio:
        print(f"  {p.id}: no audio (no music beats), skipped", file=sys.stderr)
        return None
    beats = music_beats(p)
    units = p.bar_unit_labels()
    real = MotionClip(m.root_pos, m.angles, m.fps, m.start_s, p.bar_times, units)
    t_end = min(m.start_s + (m.n_frames - 1) / m.fps, p.bar_times[-1])
    ft = np.arange(p.bar_times[0], t_end + 1e-9, 1.0 / a.fps)
    rng = np.random.default_rng(
        [a.seed, k, int(p.id.strip("p") or 0) if p.id.strip("p").isdigit() else 0]
    )
    root, ang = synthesize_motion(
        fm,
        units,
        p.bar_times,
        ft,
        rng,
        meter=p.meter,
        beats=None if a.no_beat_phase else beats,
        adaptive=not a.no_adaptive,
        accent=a.accent,
    )
    gen = MotionClip(root, ang, a.fps, float(ft[0]), p.bar_times, units)
    r_real = evaluate_clip(fm, real, beats)
    r_gen = evaluate_clip(fm, gen, beats)
    print(
        f"  {p.id}: BAS real {r_real['bas']:.3f} gen {r_gen['bas']:.3f}; "
        f"boundary change gen max {r_gen['boundary_change_max']:.2f} vs real p99 "
        f"{r_real['change_p99']:.2f}; LL real {r_real['loglik_per_frame']:.1f} gen "
        f"{r_gen['loglik_per_frame']:.1f}",
        file=sys.stderr,
    )
    return {"piece": p.id, "fold": k, "real": r_real, "generated": r_gen}


def run_folds(a: argparse.Namespace, corpus, pieces: list, t0: float) -> list[dict]:
    """The cross-validation loop: one row per scored held-out piece."""
    labels = sorted({u for p in pieces for u in p.bar_unit_labels()})
    folds = [pieces[i :: a.folds] for i in range(a.folds)]
    rows = []
    for k, test in enumerate(folds):
        if not test:
            continue
        ids = {p.id for p in test}
        fm, n_units, n_train = train_fold(
            a, corpus, [p.id for p in pieces if p.id not in ids], labels
        )
        print(
            f"fold {k + 1}/{a.folds}: trained {n_units} units on {n_train} pieces "
            f"({time.time() - t0:.0f} s)",
            file=sys.stderr,
        )
        for p in test:
            row = score_piece(a, fm, p, k)
            if row is not None:
                rows.append(row)
    return rows


def summarise(rows: list[dict]) -> dict:
    """Real and generated aggregates of :data:`KEYS` and the per-figure log-likelihood."""
    summary: dict = {}
    for who in ("real", "generated"):
        summary[who] = {}
        for key in KEYS:
            v = np.array([r[who][key] for r in rows], float)
            agg = (
                np.nanmax(v)
                if key.endswith("_max") or key.endswith("excess_deg")
                else np.nanmean(v)
            )
            summary[who][key] = float(agg)
    # per-figure log-likelihood under H^d: mean per-frame LL over every bar of the figure
    by_fig: dict[str, dict[str, list[float]]] = {}
    for r in rows:
        for who in ("real", "generated"):
            for fig, (tot, n) in r[who]["loglik_by_figure"].items():
                acc = by_fig.setdefault(fig, {"real": [0.0, 0], "generated": [0.0, 0]})[who]
                acc[0] += tot
                acc[1] += n
    summary["loglik_by_figure"] = {
        fig: {
            "bars": v["real"][1],
            "real": v["real"][0] / max(v["real"][1], 1),
            "generated": v["generated"][0] / max(v["generated"][1], 1),
        }
        for fig, v in sorted(by_fig.items())
    }
    return summary


def quality_checks(rows: list[dict], summary: dict) -> dict:
    """The checks of the module docstring (issue 5)."""
    return {
        "bas_generated_ge_real": summary["generated"]["bas"] >= summary["real"]["bas"],
        "bas_pieces_generated_ge_real": int(
            sum(r["generated"]["bas"] >= r["real"]["bas"] for r in rows)
        ),
        "n_pieces": len(rows),
        "boundary_change_le_real_p99_all_pieces": all(
            r["generated"]["boundary_change_max"] <= r["real"]["change_p99"] for r in rows
        ),
        "boundary_jump_le_real_jump_p99_all_pieces": all(
            r["generated"]["boundary_jump_max"] <= r["real"]["jump_p99"] for r in rows
        ),
        "angles_within_training_range": summary["generated"]["angle_outside_fraction"] == 0.0,
    }


def print_report(summary: dict, checks: dict, real_p99: float) -> None:
    print(f"\n{'metric':34s} {'real':>10s} {'generated':>10s}")
    for key in KEYS:
        print(f"{key:34s} {summary['real'][key]:10.4f} {summary['generated'][key]:10.4f}")
    print(f"\n{'figure':16s} {'bars':>5s} {'LL/frame real':>14s} {'generated':>10s}")
    for fig, v in summary["loglik_by_figure"].items():
        print(f"{fig:16s} {v['bars']:5d} {v['real']:14.1f} {v['generated']:10.1f}")
    print(f"median real change p99 {real_p99:.3f} (units/frame)")
    for k2, v in checks.items():
        print(f"check {k2}: {v}")


def write_record(a: argparse.Namespace, summary: dict, checks: dict, rows: list[dict]) -> None:
    from tests.benchmarks.record import figure, write

    g, r = summary["generated"], summary["real"]
    figs = [
        figure("Beat Alignment Score, real", r["bas"], digits=3),
        figure("Beat Alignment Score, generated", g["bas"], digits=3, readme=True),
        figure(
            "pieces with generated BAS >= real",
            f"{checks['bas_pieces_generated_ge_real']} / {checks['n_pieces']}",
        ),
        figure("worst bar-boundary pose change, generated", g["boundary_change_max"]),
        figure("99th-percentile frame change, real", r["change_p99"]),
        figure("generated angles outside the training range", g["angle_outside_fraction"]),
    ]
    details = {"args": vars(a), "summary": summary, "checks": checks, "pieces": rows}
    title = f"Motion quality of the figure models H^d ({a.folds}-fold, held-out pieces)"
    write(a.json, "tests.benchmarks.eval_motion", title, figs, details)


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)

    from learn2dance.offline.corpus.format import load_corpus

    corpus = load_corpus(a.corpus)
    pieces = [p for p in corpus.pieces if p.has_motion]
    if a.max_pieces:
        pieces = pieces[: a.max_pieces]
    t0 = time.time()
    rows = run_folds(a, corpus, pieces, t0)
    summary = summarise(rows)
    real_p99 = float(np.percentile([r["real"]["change_p99"] for r in rows], 50))
    checks = quality_checks(rows, summary)
    print_report(summary, checks, real_p99)
    print(f"total {time.time() - t0:.0f} s", file=sys.stderr)
    if a.json:
        write_record(a, summary, checks, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
