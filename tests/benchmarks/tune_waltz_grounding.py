"""Choose grounding settings on the Waltz DEV split (never on the held-out test pieces).

    python -m tests.benchmarks.tune_waltz_grounding RAW_CORPUS DEV_MODEL --out build/dev/tune
        [--variant NAME=key:value,key:value ...] [--json FILE]

RAW_CORPUS is a Waltz import without grounding (``l2d corpus ballroom ../shared/data/ballroom
build/waltz_raw --dance W --no-ground``). DEV_MODEL is the model that
``python -m tests.benchmarks.eval_waltz_motion build/waltz --dev --out build/dev/base``
trains (``build/dev/base/model``): the test pieces (every 4th piece with music and
motion) are left out entirely, every 3rd of the others is a dev piece, and the model is
trained on the rest. Each dev song is danced once by ``synth(..., ground=False)`` (cached);
then, for each variant of :class:`~learn2dance.realtime.motion.grounding.GroundingSettings`,
the generated motion *and* the raw real motion (as the import would ground it) are
grounded with that variant and scored as the held-out benchmark scores them (our FK, not
the independent BVH reader: the choice is relative). The real-vs-real floor uses the
non-test real pieces. The model was trained on data grounded with the default settings;
the held-out benchmark retrains on data imported with the chosen ones.

``--real-as-imported``: RAW_CORPUS is the grounded import (``build/waltz``) and the real
motion is scored as imported (only the generated motion is grounded by the variant, as
every key had the ``gen_`` prefix): for generation settings, with the real data as the
held-out benchmark sees it. ``--seeds 0,1,2``: each variant is danced with each
``synth`` seed and its figures are the means over the seeds (the spread is printed and
kept in the record's details). ``--mean-path``: DEV_MODEL's figure models without their
``root_dev`` arrays (a copy in ``--out``): every bar of a figure travels the unit's mean
path, the generation before each bar drew its own travel (the same draws otherwise).
``--folds 3``: cross-validation instead of the one dev split: every non-test piece is a
dev piece, danced by the model of its fold (every 3rd non-test piece; trained on the
corpus without the test pieces and the fold's, in ``--out/fold{i}``; DEV_MODEL is not
used). Thirteen dev songs instead of five: the figures the decoder picks, and with them
how far the dancer travels, vary less with the split.
``--true-figures``: ``l2d eval --motion`` instead of ``synth``: 3-fold CV over the
non-test pieces (a corpus without the test pieces in ``--out/nontest``), each held-out
piece danced with its own labelled bars and figures, so the figure models and the
grounding are measured without the decoder's choice of figures; the variant's keys are
:func:`~learn2dance.realtime.motion.grounding.generated_settings` fields (MODEL is not
used).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _parse_variant(text: str) -> tuple[str, dict]:
    name, _, body = text.partition("=")
    kw: dict = {}
    for item in filter(None, body.split(",")):
        k, _, v = item.partition(":")
        if v.lower() in ("true", "false"):
            kw[k] = v.lower() == "true"
        else:
            try:
                kw[k] = float(v)
            except ValueError:  # a word: synth's mode
                kw[k] = v
    return name, kw


def test_ids(corpus) -> set[str]:  # noqa: ANN001
    """The held-out test pieces of ``eval_waltz_motion`` (every 4th with music and motion)."""
    from tests.benchmarks.eval_waltz_motion import usable_pieces

    return {p.id for p in usable_pieces(corpus)[::4]}


def dev_split(corpus) -> tuple[list, list]:  # noqa: ANN001
    """(dev pieces, all non-test pieces with music and motion), as ``eval_waltz_motion --dev``."""
    from tests.benchmarks.eval_waltz_motion import usable_pieces

    test = test_ids(corpus)
    rest = [p for p in usable_pieces(corpus) if p.id not in test]
    return rest[::3], rest


def fold_models(corpus_dir: Path, corpus, rest: list, folds: int, out: Path) -> list:  # noqa: ANN001
    """``--folds K``: the non-test pieces in ``K`` folds (every K-th), one model per fold
    trained (``l2d train``, cached in ``out / "fold{i}"``) on the corpus without the test
    pieces and the fold's; returns ``[(model dir, the fold's pieces, its cache dir)]``."""
    from tests.benchmarks.eval_waltz_motion import _run, _write_subset

    test = test_ids(corpus)
    plan = []
    for i in range(folds):
        held = rest[i::folds]
        gone = test | {p.id for p in held}
        work = out / f"fold{i}"
        model = work / "model"
        if not (model / "model.json").is_file():
            _write_subset(
                corpus_dir, work / "train_corpus", [p.id for p in corpus.pieces if p.id not in gone]
            )
            _run(["train", str(work / "train_corpus"), "-o", str(model)])
        plan.append((model, held, work))
    return plan


def nontest_corpus(corpus_dir: Path, corpus, out: Path):  # noqa: ANN001, ANN201
    """``--true-figures``: the corpus without the test pieces (written once to
    ``out / "nontest"``), loaded."""
    from learn2dance.offline.corpus.format import load_corpus
    from tests.benchmarks.eval_waltz_motion import _write_subset

    test = test_ids(corpus)
    sub = out / "nontest"
    if not (sub / "corpus.json").is_file():
        _write_subset(corpus_dir, sub, [p.id for p in corpus.pieces if p.id not in test])
    return load_corpus(sub)


def true_figure_report(nontest, settings: dict, seed: int) -> dict:  # noqa: ANN001
    """``--true-figures``: ``evaluate_motion`` (3 folds) on the non-test corpus with the
    generated motion grounded by ``generated_settings()`` changed by ``settings``."""
    import dataclasses

    from learn2dance.offline.evaluation.motion_eval import evaluate_motion
    from learn2dance.offline.synthesis.synth import synthesize_motion
    from learn2dance.realtime.motion.grounding import generated_settings

    cfg = dataclasses.replace(generated_settings(), **settings)
    rep = evaluate_motion(nontest, synthesize_motion, folds=3, seed=seed, grounding=cfg)
    rep["fid_k_dimensions"] = []  # evaluate_motion keeps no clips to compare per dimension
    return rep


def _clip(skel, root, ang, fps, piece, start_s):  # noqa: ANN001, ANN202
    from learn2dance.offline.evaluation.dance_metrics import DanceClip
    from learn2dance.realtime.motion.kinematics import forward_kinematics

    pos, _ = forward_kinematics(skel, root, ang)
    return DanceClip(pos, fps, skel, piece.beats[:, 0], piece.id, start_s)


def _mean_report(reps: list[dict]) -> dict:
    """The per-seed reports' numbers averaged (the record's figures), with the FID_k spread
    and the per-seed reports kept."""
    if len(reps) == 1:
        return reps[0]

    def avg(parts: list) -> object:
        if isinstance(parts[0], dict):
            return {k: avg([x[k] for x in parts]) for k in parts[0] if k in parts[-1]}
        if isinstance(parts[0], (int, float)) and not isinstance(parts[0], bool):
            return float(np.mean(parts))
        return parts[0]

    out = {
        k: avg([r[k] for r in reps]) for k in ("generated", "real", "distribution", "real_vs_real")
    }
    out["fid_k_dimensions"] = reps[0]["fid_k_dimensions"]
    out["fid_k_seed_sd"] = float(np.std([r["distribution"]["fid_k"] for r in reps]))
    out["per_seed"] = reps
    return out


def mean_path_model(model: Path, out: Path) -> Path:
    """A copy of model directory ``model`` in ``out / "model_mean_path"`` whose figure
    models have no ``root_dev`` (each bar travels its unit's mean path)."""
    from learn2dance.realtime.modeldir import load_model_dir, save_model_dir

    meta, arrays = load_model_dir(model)
    fm = {k: v for k, v in arrays["figure_models"].items() if not k.endswith("_root_dev")}
    dst = out / "model_mean_path"
    save_model_dir(dst, meta, {**arrays, "figure_models": fm})
    return dst


#: variant keys that are ``synth`` generation keywords (the rest: GroundingSettings fields,
#: applied to both sets, or prefixed ``gen_`` (``gen_root_follow``) to the generated motion
#: only; ``ground`` (False: no grounding at all) and ``post_sigma_s`` (a zero-phase
#: Gaussian smoothing of the generated angles and root, seconds, before grounding))
GEN_KEYS = ("accent", "smooth", "variation", "envelope", "mode", "bars")


def _generated(model: Path, dev: list, out: Path, gen_kw: dict | None = None) -> dict:
    """Per dev piece: the ungrounded generated (skeleton, root, angles, fps)."""
    from learn2dance.offline.synthesis.synth import synth
    from learn2dance.realtime.motion.bvh import read_bvh

    gen = {}
    # a variant without a mode key is the single best path (the records' baseline; synth's
    # own default is DEFAULT_MODE), cached without a mode tag
    gen_kw = {k: v for k, v in (gen_kw or {}).items() if (k, v) != ("mode", "best")}
    # no dot in the stem: with_suffix(".bvh") would cut "variation0.7" to "variation0"
    tag = "".join(
        f"_{k}{v}" if isinstance(v, str) else f"_{k}{v:g}" for k, v in sorted(gen_kw.items())
    ).replace(".", "p")
    synth_kw = {"mode": "best", **{k: v for k, v in gen_kw.items() if k != "bars"}}
    for p in dev:
        stem = out / f"synth_raw_{p.id}{tag}"
        if not stem.with_suffix(".bvh").is_file():
            bars = {}
            if gen_kw.get("bars") == "labelled":  # the piece's own bars, not tracked ones
                bars["bars_file"] = out / f"bars_{p.id}.json"
                bars["bars_file"].write_text(json.dumps({"bars": list(map(float, p.bar_times))}))
            synth(model, p.audio_file, stem, ground=False, **synth_kw, **bars)
        m = read_bvh(stem.with_suffix(".bvh"), units="cm")
        gen[p.id] = (m.skeleton, m.root_pos, m.angles, 1.0 / m.frame_time)
    return gen


def _smooth(x: np.ndarray, sigma_frames: float) -> np.ndarray:
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(x, sigma_frames, axis=0, mode="nearest") if sigma_frames > 0 else x


def score(
    settings: dict,
    corpus,  # noqa: ANN001
    gen: dict,
    dev: list,
    rest: list,
    seg: float,
    real_as_imported: bool = False,
) -> dict:
    """The benchmark's metrics with both sets grounded by ``settings`` (the real set as
    imported if ``real_as_imported``)."""
    from learn2dance.offline.evaluation.dance_metrics import motion_report
    from learn2dance.realtime.motion.grounding import GroundingSettings, ground_motion
    from tests.benchmarks.eval_waltz_motion import kinetic_gap

    settings = dict(settings)
    on = settings.pop("ground", True)
    post = settings.pop("post_sigma_s", 0.0)
    gen_only = {k[4:]: settings.pop(k) for k in list(settings) if k.startswith("gen_")}
    cfg = GroundingSettings(**settings)
    gen_cfg = GroundingSettings(**{**settings, **gen_only})

    def grounded(sk, root, ang, fps, c=cfg):  # noqa: ANN001, ANN202
        return ground_motion(sk, root, ang, fps, c) if on else (root, ang)

    real = []
    for p in rest:
        m = p.load_motion()
        root, ang = m.root_pos, m.angles
        if not real_as_imported:
            root, ang = grounded(m.skeleton, root, ang, m.fps)
        real.append(_clip(m.skeleton, root, ang, m.fps, p, m.start_s))
    clips = []
    span = {c.piece: (c.start_s, c.start_s + (c.positions.shape[0] - 1) / c.fps) for c in real}
    for p in dev:
        sk, root, ang, fps = gen[p.id]
        if post > 0:  # unwrapped first: a 360-degree jump is no motion
            flat = np.unwrap(ang.reshape(ang.shape[0], -1), period=360.0, axis=0)
            root, ang = _smooth(root, post * fps), _smooth(flat, post * fps).reshape(ang.shape)
        root, ang = grounded(sk, root, ang, fps, gen_cfg)
        t = np.arange(root.shape[0]) / fps
        keep = (t >= span[p.id][0] - 1e-9) & (t <= span[p.id][1] + 1e-9)
        clips.append(_clip(sk, root[keep], ang[keep], fps, p, float(t[keep][0])))
    dev_ids = {p.id for p in dev}
    real_dev = [c for c in real if c.piece in dev_ids]
    rep = motion_report(real_dev, clips, segment_s=seg)
    rep["real_vs_real"] = motion_report(real, real[:1], segment_s=seg)["real_vs_real"]
    rep["fid_k_dimensions"] = kinetic_gap(real_dev, clips, seg)[:8]
    return rep


def _line(name: str, rep: dict) -> str:
    g, r, d, f = rep["generated"], rep["real"], rep["distribution"], rep["real_vs_real"]
    return (
        f"{name:<14} FID_k {d['fid_k']:6.2f} (floor {f['fid_k']:5.2f}, x{d['fid_k'] / f['fid_k']:4.1f})"
        f"  FID_g {d['fid_g']:5.2f}  skate {g['foot_skating']:.3f}/{r['foot_skating']:.3f}"
        f"  jerk {g['jerk']:4.0f}/{r['jerk']:4.0f}  BAS {g['bas']:.3f} kb/b {g['kin_beats_per_beat']:.2f}"
        f"  foot med/p90 {g['lowest_foot_median_cm']:.2f}/{g['lowest_foot_p90_cm']:.2f} cm"
    )


def _record(path: str, reports: dict, argv: list[str] | None) -> None:
    from tests.benchmarks.record import figure, write

    figs = []
    for name, rep in reports.items():
        g, r, d, f = rep["generated"], rep["real"], rep["distribution"], rep["real_vs_real"]
        figs += [
            figure(f"{name}: FID_k / real-vs-real floor", d["fid_k"] / f["fid_k"], digits=3),
            figure(f"{name}: foot skating, generated", g["foot_skating"], digits=3),
            figure(f"{name}: foot skating, real", r["foot_skating"], digits=3),
            figure(f"{name}: jerk, generated", g["jerk"], "m/s^3", digits=3),
            figure(f"{name}: BAS, generated", g["bas"], digits=3),
        ]
    title = "Waltz dev split: grounding and generation settings (test pieces not used)"
    write(path, "tests.benchmarks.tune_waltz_grounding", title, figs, reports, argv)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("raw_corpus")
    ap.add_argument("model")
    ap.add_argument("--out", default="build/dev/tune")
    ap.add_argument("--segment", type=float, default=5.0)
    ap.add_argument("--variant", action="append", default=[], help="NAME=key:value,...")
    ap.add_argument("--json", help="write all variants' reports here")
    ap.add_argument("--seeds", default="0", help="synth seeds, comma-separated (default 0)")
    ap.add_argument(
        "--real-as-imported",
        action="store_true",
        help="RAW_CORPUS is the grounded import; score its real motion as imported",
    )
    ap.add_argument(
        "--mean-path", action="store_true", help="the model without root_dev (mean paths)"
    )
    ap.add_argument(
        "--true-figures",
        action="store_true",
        help="l2d eval --motion (labelled bars and figures, 3 folds) on the non-test pieces",
    )
    ap.add_argument(
        "--folds",
        type=int,
        default=0,
        help="K >= 2: every non-test piece is a dev piece, danced by a model trained without "
        "its fold (MODEL is then ignored; the fold models are trained in --out)",
    )
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    seeds = [int(x) for x in a.seeds.split(",")]

    from learn2dance.offline.corpus.format import load_corpus

    t0 = time.time()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    corpus = load_corpus(a.raw_corpus)
    dev, rest = dev_split(corpus)
    if a.folds >= 2:
        plan = fold_models(Path(a.raw_corpus), corpus, rest, a.folds, out)
        dev = rest
    else:
        plan = [(Path(a.model), dev, out)]
    if a.mean_path:
        plan = [(mean_path_model(m, w), held, w) for m, held, w in plan]
    if a.true_figures:
        nontest = nontest_corpus(Path(a.raw_corpus), corpus, out)
        print("dev: 3-fold CV over the non-test pieces, labelled bars and figures", file=sys.stderr)
    else:
        print(f"dev pieces {[p.id for p in dev]}; real pool {len(rest)} pieces", file=sys.stderr)
    reports = {}
    for text in a.variant or ["default="]:
        name, kw = _parse_variant(text)
        gen_kw = {k: kw.pop(k) for k in GEN_KEYS if k in kw}
        reps = []
        for seed in seeds:  # seed 0 is synth's default: no tag, the cache of a plain run
            if a.true_figures:
                reps.append(true_figure_report(nontest, kw, seed))
                continue
            gk = {**gen_kw, "seed": seed} if seed else gen_kw
            gen = {}
            for model, held, work in plan:
                gen.update(_generated(model, held, work, gk))
            reps.append(score(kw, corpus, gen, dev, rest, a.segment, a.real_as_imported))
        rep = _mean_report(reps)
        reports[name] = {"settings": kw, "seeds": seeds, **rep}
        spread = f"  (FID_k sd over seeds {rep['fid_k_seed_sd']:.2f})" if len(reps) > 1 else ""
        print(_line(name, rep) + spread, flush=True)
        for row in rep["fid_k_dimensions"][:5]:
            print(
                f"    {row['joint']:>12} {row['feature']:<9} gap {row['mean_gap']:+6.2f} "
                f"std x{row['std_ratio']:4.2f} share {row['share']:.3f}",
                flush=True,
            )
    if a.json:
        _record(a.json, reports, argv)
    print(f"total {time.time() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
