"""Motion quality of the figure models against held-out real dance (``l2d eval --motion``).

k-fold cross-validation by pieces: the figure models H^d are trained on the other folds;
each held-out piece with motion and music beats is generated with its *true* bar units and
bar times (the comparison isolates the motion from the figure choice) at the corpus fps,
grounded as ``l2d synth`` grounds it (unless ``ground=False``), and scored with
:mod:`.dance_metrics` against the held-out real motion: per-clip metrics, FID_k / FID_g /
Div against the real set, and the real-vs-real floor.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from learn2dance.offline.corpus.format import Corpus
from learn2dance.offline.evaluation.dance_metrics import DanceClip, clip_metrics, motion_report
from learn2dance.realtime.motion.kinematics import forward_kinematics

if TYPE_CHECKING:
    from learn2dance.realtime.motion.grounding import GroundingSettings


def piece_beats(piece: Any) -> np.ndarray:
    """The piece's music beats (s): its annotated beats, else tracked in its audio."""
    if piece.beats is not None and len(piece.beats):
        return np.asarray(piece.beats)[:, 0]
    from learn2dance.realtime.beats.offline import track_offline

    y, sr = piece.load_audio()
    return track_offline(y, sr, meter=piece.meter).beats


def evaluate_motion(
    corpus: Corpus,
    synthesize: Callable[..., tuple[np.ndarray, np.ndarray]],
    *,
    folds: int = 4,
    seed: int = 0,
    n_states: int = 5,
    ground: bool = True,
    segment_s: float = 5.0,
    progress: Callable[[str], None] | None = None,
    grounding: GroundingSettings | None = None,
) -> dict[str, Any]:
    """The motion report of :func:`~.dance_metrics.motion_report` over all held-out pieces,
    with ``per_piece`` metrics (real and generated) and the settings. ``synthesize`` is
    :func:`learn2dance.offline.synthesis.synth.synthesize_motion` (passed in: evaluation and
    synthesis are sibling layers). ``grounding``: the generated motion's
    ``GroundingSettings`` (default: the product's, ``generated_settings()``)."""
    from learn2dance.offline.training.figure_models import train_figure_models
    from learn2dance.realtime.motion.figure_models import (
        DEFAULT_BEAT_ACCENT,
        DEFAULT_DEVIATION_SMOOTH,
        FigureModels,
    )
    from learn2dance.realtime.motion.grounding import (
        can_ground,
        generated_settings,
        ground_motion,
    )

    say = progress or (lambda _s: None)
    settings = generated_settings() if grounding is None else grounding
    pieces = [p for p in corpus.pieces if p.has_motion and (p.has_audio or p.beats is not None)]
    labels = sorted({u for p in pieces for u in p.bar_unit_labels()})
    real: list[DanceClip] = []
    gen: list[DanceClip] = []
    rows = []
    for k in range(folds):
        test = pieces[k::folds]
        if not test:
            continue
        ids = {p.id for p in test}
        train = corpus.subset([p.id for p in pieces if p.id not in ids])
        meta, arr = train_figure_models(train, labels, n_states=n_states, seed=seed)
        fm = FigureModels.from_model(meta, arr)
        say(f"fold {k + 1}/{folds}: trained on {len(train.pieces)} pieces")
        for p in test:
            m = p.load_motion()
            beats = piece_beats(p)
            units = p.bar_unit_labels()
            t_end = min(m.start_s + (m.n_frames - 1) / m.fps, p.bar_times[-1])
            ft = np.arange(p.bar_times[0], t_end + 1e-9, 1.0 / m.fps)
            rng = np.random.default_rng([seed, k, len(rows)])
            root, ang = synthesize(
                fm, units, p.bar_times, ft, rng, meter=p.meter, beats=beats,
                accent=DEFAULT_BEAT_ACCENT, smooth=DEFAULT_DEVIATION_SMOOTH,
            )  # fmt: skip
            if ground and can_ground(fm.skeleton):
                root, ang = ground_motion(fm.skeleton, root, ang, m.fps, settings)
            pr, _ = forward_kinematics(m.skeleton, m.root_pos, m.angles)
            pg, _ = forward_kinematics(fm.skeleton, root, ang)
            real.append(DanceClip(pr, m.fps, m.skeleton, beats, p.id, m.start_s))
            gen.append(DanceClip(pg, m.fps, fm.skeleton, beats, p.id, float(ft[0])))
            rows.append(
                {"piece": p.id, "real": clip_metrics(real[-1]), "generated": clip_metrics(gen[-1])}
            )
            say(
                f"  {p.id}: BAS real {rows[-1]['real']['bas']:.3f} gen {rows[-1]['generated']['bas']:.3f}"
            )
    rep = motion_report(real, gen, segment_s=segment_s)
    rep.update({"folds": folds, "seed": seed, "ground": ground, "per_piece": rows})
    return rep


METRIC_ROWS = (
    ("FID_k", "distribution", "fid_k"),
    ("FID_g", "distribution", "fid_g"),
    ("Div_k", "distribution", "div_k"),
    ("Div_g", "distribution", "div_g"),
    ("BAS (Bailando)", None, "bas"),
    ("kinematic beats / music beat", None, "kin_beats_per_beat"),
    ("lowest foot height, median (cm)", None, "lowest_foot_median_cm"),
    ("lowest foot height, p90 (cm)", None, "lowest_foot_p90_cm"),
    ("foot height at contact (cm)", None, "foot_height_contact_cm"),
    ("foot skating ratio", None, "foot_skating"),
    ("jerk (m/s^3)", None, "jerk"),
)


def metric_table(rep: dict[str, Any]) -> list[tuple[str, float, float, float]]:
    """(metric, generated, real, real-vs-real floor) rows; the floor is NaN where it does
    not apply (per-clip metrics), real is the real set's own value (Div over real)."""
    out = []
    for name, where, key in METRIC_ROWS:
        if where == "distribution":
            g = rep["distribution"][key]
            if key.startswith("fid"):
                r, f = 0.0, rep["real_vs_real"][key]
            else:
                r, f = rep["distribution"][key + "_real"], float("nan")
        else:
            g, r, f = rep["generated"][key], rep["real"][key], float("nan")
        out.append((name, float(g), float(r), float(f)))
    return out


def format_metric_table(rep: dict[str, Any]) -> str:
    """The metric table as Markdown."""
    lines = [
        "| metric | generated | real | real-vs-real floor |",
        "|---|---|---|---|",
    ]
    for name, g, r, f in metric_table(rep):
        fs = "" if np.isnan(f) else f"{f:.3f}"
        lines.append(f"| {name} | {g:.3f} | {r:.3f} | {fs} |")
    return "\n".join(lines)


def plot_motion_report(rep: dict[str, Any], out: Any) -> Any:
    """PNG: FIDs against the floor, and per-piece lowest foot height and BAS, real vs
    generated."""
    from pathlib import Path

    from learn2dance.offline.evaluation.plots import _plt

    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    d, f = rep["distribution"], rep["real_vs_real"]
    x = np.arange(2)
    axes[0].bar(x - 0.2, [d["fid_k"], d["fid_g"]], 0.4, label="generated vs real")
    axes[0].bar(x + 0.2, [f["fid_k"], f["fid_g"]], 0.4, label="real vs real (floor)")
    axes[0].set_xticks(x, ["FID_k", "FID_g"])
    axes[0].legend(fontsize=8)
    axes[0].set_title("Frechet distances (lower is better)")
    pp = rep["per_piece"]
    names = [r["piece"] for r in pp]
    for ax, key, title in (
        (axes[1], "lowest_foot_median_cm", "lowest foot height, median (cm)"),
        (axes[2], "bas", "BAS (Bailando, sigma 50 ms)"),
    ):
        xi = np.arange(len(pp))
        ax.bar(xi - 0.2, [r["real"][key] for r in pp], 0.4, label="real")
        ax.bar(xi + 0.2, [r["generated"][key] for r in pp], 0.4, label="generated")
        ax.set_xticks(xi, names, rotation=90, fontsize=7)
        ax.set_title(title)
        ax.legend(fontsize=8)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
