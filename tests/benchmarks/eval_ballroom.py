"""Import the real ballroom corpora (W, C, R) and run the paper's evaluation on each.

Usage::

    OMP_NUM_THREADS=1 python -m tests.benchmarks.eval_ballroom [--src ../shared/data/ballroom]
        [--out /tmp/l2d_ballroom] [--dances W,C,R] [--folds 5] [--skip-import]

For each dance D it runs ``l2d corpus ballroom SRC OUT/D --dance D``, ``l2d corpus check``
and ``l2d eval OUT/D --folds 5 --json OUT/D_eval.json``, then writes
``OUT/ballroom_tables.md`` (import summary, timing figures, CV tables beside the paper's
Table I) and ``OUT/ballroom_summary.json``. Model settings are ``l2d eval``'s defaults:
nothing is tuned to the test folds. Needs ``../shared/data`` (exits 2 without it).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
L2D = [sys.executable, "-m", "learn2dance.realtime.cli.main"]

#: Table I of the paper (Kasik corpus): APS per scenario, recognition rate
PAPER = {
    "single_best": 0.56,
    "likely": 0.91,
    "exchangeable": 0.63,
    "acoustic_only": 0.82,
    "figure_only": 2.07,
    "recognition_rate": 0.4905,
}
ROWS = [
    ("single_best", "Single best path"),
    ("likely", "Likely path"),
    ("exchangeable", "Exchangeable path"),
    ("acoustic_only", "Acoustic-only"),
    ("figure_only", "Figure-only"),
]
CONTROLS = [
    ("transitions_only", "control: transitions only"),
    ("shuffled_music", "control: shuffled music"),
]


def run(cmd: list[str], log: Path) -> None:
    t = time.perf_counter()
    print("$", " ".join(cmd[2:] if cmd[:2] == L2D[:2] else cmd), file=sys.stderr, flush=True)
    with open(log, "w") as f:
        r = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=REPO)
    print(f"  -> rc {r.returncode} in {time.perf_counter() - t:.0f} s (log {log})", file=sys.stderr)
    if r.returncode:
        sys.exit(f"command failed, see {log}")


def import_stats(rep: dict) -> dict:
    imp = [rep["pieces"][p] for p in rep["imported"]]
    audio = [p for p in imp if p.get("has_music")]

    def med(key: str) -> float | None:
        v = [p[key] for p in audio if key in p]
        return float(np.median(v)) if v else None

    fk = [p["fk_error_cm_source"] for p in imp if "fk_error_cm_source" in p]
    fko = [p["fk_error_cm_output"] for p in imp if "fk_error_cm_output" in p]
    return {
        "imported": len(imp),
        "with_music": len(audio),
        "with_motion": sum(1 for p in imp if p.get("has_skeleton")),
        "left_out": rep["left_out"],
        "flags": {
            p: rep["pieces"][p]["flags"] for p in rep["imported"] if rep["pieces"][p]["flags"]
        },
        "bar_onset_median_ms": med("bar_onset_median_ms"),
        "bar_onset_halfbeat_control_ms": med("bar_onset_median_ms_halfbeat_control"),
        "label_grid_median_dev_ms": med("label_grid_median_dev_ms"),
        "anchor_shift_abs_median_ms": (
            float(np.median([abs(p["anchor_shift_s"]) * 1000 for p in audio])) if audio else None
        ),
        "end_error_abs_median_ms": (
            float(np.median([abs(p["end_error_s"]) * 1000 for p in audio])) if audio else None
        ),
        "tempo_ratio_range": (
            [min(p["tempo_ratio"] for p in audio), max(p["tempo_ratio"] for p in audio)]
            if audio
            else None
        ),
        "trackers": {t: sum(1 for p in audio if p.get("tracker") == t) for t in ("l2d", "librosa")},
        "fk_error_cm_mean": float(np.mean([e["mean"] for e in fk])) if fk else None,
        "fk_error_cm_median": float(np.median([e["median"] for e in fk])) if fk else None,
        "fk_error_cm_p95": float(np.median([e["p95"] for e in fk])) if fk else None,
        "fk_error_cm_output_mean": float(np.mean([e["mean"] for e in fko])) if fko else None,
    }


def position_prior(cdir: Path, ev: dict) -> dict:
    """A control the paper does not have: predict bar i of a held-out piece from the bar
    *position* alone (the most frequent training unit at index i from the start for the
    first half of the piece, from the end for the second half), on the same folds as
    ``l2d eval``. Returns exact-match (L0) rates overall and on the first / last 4 bars."""
    from collections import Counter

    from learn2dance.offline.corpus.format import load_corpus

    corpus = load_corpus(cdir)
    units = {p.id: p.bar_unit_labels() for p in corpus.pieces if p.has_audio}
    hit = first = last = n = nf = nl = 0
    for fold in ev["fold_details"]:
        test = set(fold["test_pieces"])
        train = [u for pid, u in units.items() if pid not in test]
        overall = Counter(x for u in train for x in u).most_common(1)[0][0]
        for pid in test:
            ref = units[pid]
            m = len(ref)
            for i, r in enumerate(ref):
                if i < m / 2:
                    c = Counter(u[i] for u in train if i < len(u))
                else:
                    c = Counter(u[len(u) - (m - i)] for u in train if m - i <= len(u))
                pred = c.most_common(1)[0][0] if c else overall
                ok = pred == r
                hit += ok
                n += 1
                if i < 4:
                    first += ok
                    nf += 1
                if i >= m - 4:
                    last += ok
                    nl += 1
    return {"l0": hit / n, "l0_first4": first / nf, "l0_last4": last / nl, "n_bars": n}


def downbeat_salience(cdir: Path) -> dict:
    """Are the bar starts downbeats, not just beats? Per piece with audio: mean onset
    strength (full band, and bass < 200 Hz) at the beats with position 1 divided by the
    mean at the other beats (max of the envelope within +-35 ms of each beat). A ratio
    above 1 means the bar grid's beat 1 is accented; the same ratio for position 2 is
    the control (a grid off by one beat)."""
    import librosa

    from learn2dance.offline.corpus.format import load_corpus

    out = {"full": [], "bass": [], "full_pos2": [], "bass_pos2": []}
    for p in load_corpus(cdir).pieces:
        if not p.has_audio or p.beats is None:
            continue
        y, sr = p.load_audio(sr=22050)
        hop = 256
        envs = {
            "full": librosa.onset.onset_strength(y=y, sr=sr, hop_length=hop),
            "bass": librosa.onset.onset_strength(y=y, sr=sr, hop_length=hop, fmax=200, n_mels=24),
        }
        fr = np.round(p.beats[:, 0] * sr / hop).astype(int)
        pos = p.beats[:, 1].astype(int)
        for k, env in envs.items():
            w = 3  # frames = 35 ms
            v = np.array(
                [env[max(f - w, 0) : f + w + 1].max() if f < env.size else 0.0 for f in fr]
            )
            rest = v[pos != 1].mean()
            out[k].append(float(v[pos == 1].mean() / max(rest, 1e-9)))
            out[f"{k}_pos2"].append(float(v[pos == 2].mean() / max(v[pos != 2].mean(), 1e-9)))
    res = {}
    for k, v in out.items():
        a = np.asarray(v)
        res[k] = {
            "median": float(np.median(a)),
            "frac_above_1": float(np.mean(a > 1)),
            "n": int(a.size),
        }
    return res


def table(ev: dict, dance: str) -> str:
    out = [
        f"| {dance} ({ev['n_pieces']} pieces, {ev['n_bars']} bars, {ev['n_figures']} figures, "
        f"{ev.get('n_units', '?')} bar units) | APS | L0 | L1 | L2 | L3 | paper APS (Kasik) |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, name in ROWS + CONTROLS:
        sc = ev["scenarios"].get(key) or ev["controls"].get(key)
        if sc is None:
            continue
        lv = " | ".join(f"{100 * x:.1f}%" for x in sc["levels"])
        paper = f"{PAPER[key]:.2f}" if key in PAPER else "-"
        out.append(f"| {name} | {sc['aps']:.3f} | {lv} | {paper} |")
    out.append(
        f"| recognition rate (acoustic-only accuracy) | {100 * ev['recognition_rate']:.1f}% "
        f"| majority {100 * ev['majority_rate']:.1f}% | chance {100 * ev['chance_rate']:.1f}% | | | "
        f"{100 * PAPER['recognition_rate']:.2f}% |"
    )
    return "\n".join(out)


def verdict(ev: dict) -> dict:
    s = {k: v["aps"] for k, v in ev["scenarios"].items()}
    c = {k: v["aps"] for k, v in ev["controls"].items()}
    sb = s["single_best"]
    return {
        "single_best_beats_acoustic_only": sb < s["acoustic_only"],
        "single_best_beats_figure_only": sb < s["figure_only"],
        "single_best_beats_transitions_only": sb < c["transitions_only"],
        "single_best_beats_shuffled_music": sb < c["shuffled_music"],
        "recognition_above_majority": ev["recognition_rate"] > ev["majority_rate"],
    }


EVAL_KEYS = (
    "n_pieces",
    "n_bars",
    "n_figures",
    "recognition_rate",
    "majority_rate",
    "chance_rate",
    "scenarios",
    "controls",
)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--src", default=str(REPO.parent / "shared" / "data" / "ballroom"))
    ap.add_argument(
        "--out", default="build/bench/ballroom", help="work folder (default build/bench/ballroom)"
    )
    ap.add_argument("--dances", default="W,C,R")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--skip-import", action="store_true", help="reuse OUT/D corpora")
    ap.add_argument("--skip-eval", action="store_true", help="reuse OUT/D_eval.json")
    ap.add_argument("--json", help="also write the headline numbers here (docs/results.md)")
    return ap.parse_args(argv)


def import_and_eval(
    a: argparse.Namespace, src: Path, out: Path, name: str, dance: str, keep: bool
) -> tuple[dict, int, dict]:
    """``l2d corpus ballroom`` / ``corpus check`` / ``eval`` of one dance (the steps
    ``--skip-import`` / ``--skip-eval`` reuse); its import report, folds and eval JSON."""
    cdir = out / name
    if not a.skip_import:
        run(
            L2D
            + ["corpus", "ballroom", str(src), str(cdir), "--dance", dance]
            + (["--keep-misaligned"] if keep else []),
            out / f"{name}_import.log",
        )
    rep = json.loads((cdir / "import_report.json").read_text())
    n_audio = sum(1 for p in rep["imported"] if rep["pieces"][p].get("has_music"))
    folds = min(a.folds, n_audio)  # fewer pieces than folds: leave-one-piece-out
    run(
        L2D + ["corpus", "check", str(cdir), "--json", str(out / f"{name}_check.json")],
        out / f"{name}_check.log",
    )
    ej = out / f"{name}_eval.json"
    if not a.skip_eval:
        run(
            L2D + ["eval", str(cdir), "--folds", str(folds), "--json", str(ej)],
            out / f"{name}_eval.log",
        )
    return rep, folds, json.loads(ej.read_text())


def import_lines(st: dict, ds: dict, rep: dict) -> list[str]:
    """The markdown paragraphs on one dance's import: pieces, timing, downbeats, FK."""
    md = [
        f"Imported {st['imported']} pieces ({st['with_music']} with music, {st['with_motion']} with motion); "
        f"left out {len(st['left_out'])}:"
    ]
    md += [f"- {p}: {why}" for p, why in st["left_out"].items()]
    if st["flags"]:
        md.append("Flagged: " + "; ".join(f"{p} ({', '.join(f)})" for p, f in st["flags"].items()))
    md.append("")
    md.append(
        f"Timing: bar starts to onset peaks, median of per-piece medians {st['bar_onset_median_ms']:.1f} ms "
        f"(same grid shifted by half a beat: {st['bar_onset_halfbeat_control_ms']:.1f} ms); tracked beats vs "
        f"evenly spaced labelled beats: median {st['label_grid_median_dev_ms']:.0f} ms; |anchor shift| "
        f"{st['anchor_shift_abs_median_ms']:.0f} ms; |end error| {st['end_error_abs_median_ms']:.0f} ms; "
        f"tempo ratio (tracked/label) of imported pieces {st['tempo_ratio_range'][0]:.3f}-{st['tempo_ratio_range'][1]:.3f}; "
        f"tracker chosen: {st['trackers']}."
    )
    md.append(
        f"Downbeats: onset strength at bar starts / at the other beats, median over pieces: "
        f"full band {ds['full']['median']:.2f} ({100 * ds['full']['frac_above_1']:.0f}% of pieces > 1), "
        f"bass < 200 Hz {ds['bass']['median']:.2f} ({100 * ds['bass']['frac_above_1']:.0f}% > 1); "
        f"control, the grid off by one beat (beat 2 as bar start): full {ds['full_pos2']['median']:.2f}, "
        f"bass {ds['bass_pos2']['median']:.2f}."
    )
    if st["fk_error_cm_mean"] is not None:
        md.append(
            f"FK reconstruction error (23 points, source frames): mean {st['fk_error_cm_mean']:.2f} cm, "
            f"median {st['fk_error_cm_median']:.2f} cm, p95 {st['fk_error_cm_p95']:.2f} cm; "
            f"at the {rep['fps']:.0f} fps output: mean {st['fk_error_cm_output_mean']:.2f} cm."
        )
    return md


def dance_section(a: argparse.Namespace, src: Path, out: Path, spec: str) -> tuple[str, dict, list]:
    """Import, check and evaluate one ``--dances`` entry: its name, summary entry and
    markdown section."""
    # "C+" = the C corpus imported with --keep-misaligned (a second, flawed-bars run)
    keep = spec.endswith("+")
    dance = spec.rstrip("+")
    name = f"{dance}_keep" if keep else dance
    cdir = out / name
    rep, folds, ev = import_and_eval(a, src, out, name, dance, keep)
    st = import_stats(rep)
    vd = verdict(ev)
    pp = position_prior(cdir, ev)
    ds = downbeat_salience(cdir)
    vd["single_best_L0_above_position_prior"] = (
        ev["scenarios"]["single_best"]["levels"][0] > pp["l0"]
    )
    entry = {
        "keep_misaligned": keep,
        "folds": folds,
        "import": st,
        "eval": {k: ev[k] for k in EVAL_KEYS},
        "position_prior": pp,
        "downbeat_salience": ds,
        "verdict": vd,
    }
    title = f"{dance}" + (" with --keep-misaligned (bars drift off the music!)" if keep else "")
    md = [f"## {title}", "", f"{folds}-fold CV by pieces.", ""]
    md += import_lines(st, ds, rep)
    md += [
        "",
        table(ev, name),
        "",
        f"Position-prior control (same folds, bar index only, no music, no transitions): "
        f"exact (L0) {100 * pp['l0']:.1f}% of bars; first 4 bars {100 * pp['l0_first4']:.1f}%, "
        f"last 4 bars {100 * pp['l0_last4']:.1f}% (compare the L0 column above).",
        "",
        "Verdict: " + ", ".join(f"{k} = {v}" for k, v in vd.items()),
        "",
    ]
    return name, entry, md


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    src, out = Path(a.src), Path(a.out)
    if not (src / "choreography").is_dir():
        print(f"no ballroom data at {src}: nothing to evaluate", file=sys.stderr)
        return 2
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    out.mkdir(parents=True, exist_ok=True)
    summary: dict = {"paper": PAPER, "dances": {}}
    md = [
        "# Ballroom: import and 5-fold CV (generated by python -m tests.benchmarks.eval_ballroom)",
        "",
    ]
    for spec in a.dances.split(","):
        name, entry, section = dance_section(a, src, out, spec)
        summary["dances"][name] = entry
        md += section
        print("\n".join(md[-5:]), file=sys.stderr)
    (out / "ballroom_tables.md").write_text("\n".join(md) + "\n")
    (out / "ballroom_summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print("\n".join(md))
    print(
        f"\nwrote {out / 'ballroom_tables.md'} and {out / 'ballroom_summary.json'}", file=sys.stderr
    )
    if a.json:
        from tests.benchmarks.record import write

        title = "Choreography on the ballroom data (k-fold CV by piece)"
        write(a.json, "tests.benchmarks.eval_ballroom", title, headline(summary), summary)
    return 0


def headline(summary: dict) -> list[dict]:
    """APS of every scenario and control, recognition and majority rate per dance."""
    from tests.benchmarks.record import figure

    figs = []
    for name, d in summary["dances"].items():
        ev = d["eval"]
        tag = f"{name} ({ev['n_pieces']} pieces, {ev['n_bars']} bars)"
        for group in ("scenarios", "controls"):
            for k, v in ev[group].items():
                if v["aps"] is not None:
                    figs.append(
                        figure(
                            f"{tag}: APS, {k}",
                            v["aps"],
                            digits=3,
                            readme=name == "W" and k == "single_best",
                        )
                    )
        figs.append(figure(f"{tag}: recognition rate", ev["recognition_rate"], digits=3))
        figs.append(figure(f"{tag}: majority-figure rate", ev["majority_rate"], digits=3))
    return figs


if __name__ == "__main__":
    sys.exit(main())
