"""Train the choreography models (H^m, X, F, and H^d when available) from a corpus and
write a model directory.

Model directory (``realtime/modelio``): ``model.json`` holds

- ``schema`` / ``schema_version`` (modelio), ``kind = "learn2dance.choreography"``,
  ``choreo_version``;
- ``features``: :class:`~learn2dance.realtime.choreography.cscc.FeatureSettings` (frame, hop, rate);
- ``sample_rate`` (Hz the features are computed at), ``meter`` (most common beats per
  bar), ``meters`` (all), ``unit_meters`` ({unit: [meters it was danced in]});
- ``labels``: the bar units (``Piece.bar_unit_labels()``) in model order (index j of every
  array), ``figures`` ({unit: [figure label, part, n_bars]});
- ``measure_models`` (settings + per-unit info), ``transitions`` (n-gram summary),
  ``exchangeable`` ({unit: G_j}, per-piece k and silhouette), ``training`` (summary:
  pieces, bars, seconds of audio, unit counts, majority unit, timings, notes),
  ``figure_models`` (the motion models' section, when trained);

and the arrays: ``measure_models.npz`` (:mod:`~learn2dance.realtime.choreography.scoring` layout),
``transitions.npz`` (``log_A``, ``log_start``, counts), ``exchangeable.npz`` (``groups``
(N, N) uint8) and ``figure_models.npz``.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from learn2dance.offline.corpus.format import Corpus, Piece, split_unit_label
from learn2dance.offline.training.exchangeable import (
    Clustering,
    cluster_bars,
    group_lists,
    groups_from_clusterings,
)
from learn2dance.offline.training.measure_models import MeasureModelSettings, train_measure_models
from learn2dance.offline.training.transitions import NGramModel
from learn2dance.realtime.choreography.cscc import FeatureSettings, bar_features, cscc, frame_times
from learn2dance.realtime.choreography.scoring import MeasureScorer
from learn2dance.realtime.errors import CorpusError, ParameterError
from learn2dance.realtime.modeldir import check_finite, save_model_dir

KIND = "learn2dance.choreography"
CHOREO_VERSION = 1

Progress = Callable[[str], None]


def _tempo_summary(corpus: Any) -> dict[str, float] | None:
    from learn2dance.realtime.beats.tracker import tempo_prior_from_bars

    if not corpus.pieces:
        return None
    durs = [np.diff(np.asarray(p.bar_times, float)) for p in corpus.pieces]
    meters = [np.full(len(d), p.meter) for d, p in zip(durs, corpus.pieces, strict=True)]
    # labelled beats where every piece has them (a 2-beat figure makes a half bar, whose
    # duration would read as double tempo), else bar durations / meter
    beats = [p.beats for p in corpus.pieces]
    ivs = None
    if all(b is not None and len(b) > 1 for b in beats):
        ivs = np.concatenate([np.diff(np.asarray(b, float)[:, 0]) for b in beats])
    return tempo_prior_from_bars(np.concatenate(durs), np.concatenate(meters), beat_intervals_s=ivs)


@dataclass(frozen=True)
class TrainSettings:
    """All training options (stored in model.json["training"]["settings"])."""

    features: FeatureSettings = field(default_factory=FeatureSettings)
    measure: MeasureModelSettings = field(default_factory=MeasureModelSettings)
    ngram_order: int = 2
    smoothing: float = 0.0
    start_alpha: float = 1.0
    affinity_scale: float = 1.0
    k_min: int = 2
    k_max: int = 12
    seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["features"] = self.features.to_dict()
        d["measure"] = self.measure.to_dict()
        return d


def unit_order(units: set[str] | list[str]) -> list[str]:
    """Sort bar units by figure label, then part."""

    def key(u: str) -> tuple[str, int, int]:
        return split_unit_label(u)

    return sorted(set(units), key=key)


class FeatureCache:
    """Per-piece bar features ``F^{m_t}``, computed once per run and reused by every fold.

    ``get(piece)`` returns the list of T bar matrices (frames, 36), or None for a piece
    without audio. ``seconds`` is the total audio analysed, ``elapsed`` the time spent.
    """

    def __init__(self, settings: FeatureSettings, progress: Progress | None = None) -> None:
        self.settings = settings
        self.progress = progress
        self._bars: dict[str, list[np.ndarray] | None] = {}
        self.seconds = 0.0
        self.elapsed = 0.0

    def get(self, piece: Piece) -> list[np.ndarray] | None:
        key = str(piece.dir)
        if key not in self._bars:
            if not piece.has_audio:
                self._bars[key] = None
                if self.progress:
                    self.progress(f"piece {piece.id}: no audio, skipped for the music models")
            else:
                t0 = time.perf_counter()
                y, sr = piece.load_audio(sr=self.settings.sample_rate)
                f = cscc(y, sr, self.settings)
                self._bars[key] = bar_features(
                    f, frame_times(len(f), self.settings), piece.bar_times
                )
                self.seconds += y.size / sr
                self.elapsed += time.perf_counter() - t0
                if self.progress:
                    self.progress(f"features {piece.id}: {piece.n_bars} bars, {y.size / sr:.1f} s")
        return self._bars[key]


class ClusterCache:
    """Per-piece exchangeable clusterings (depend only on the piece), computed once."""

    def __init__(self, scale: float, k_range: tuple[int, int], seed: int) -> None:
        self.scale, self.k_range, self.seed = scale, k_range, seed
        self._c: dict[str, Clustering] = {}
        self.elapsed = 0.0

    def get(self, piece: Piece, bars: list[np.ndarray]) -> Clustering:
        key = str(piece.dir)
        if key not in self._c:
            t0 = time.perf_counter()
            self._c[key] = cluster_bars(
                bars, k_range=self.k_range, scale=self.scale, seed=self.seed
            )
            self.elapsed += time.perf_counter() - t0
        return self._c[key]


@dataclass
class TrainedChoreography:
    """In-memory result of :func:`train_choreography` (what the model files hold)."""

    labels: list[str]
    scorer: MeasureScorer
    ngram: NGramModel
    groups: np.ndarray  # (N, N) bool
    measure_info: list[dict[str, Any]]
    clusterings: dict[str, dict[str, Any]]
    summary: dict[str, Any]


def train_choreography(
    corpus: Corpus,
    settings: TrainSettings | None = None,
    *,
    features: FeatureCache | None = None,
    clusters: ClusterCache | None = None,
    progress: Progress | None = None,
) -> TrainedChoreography:
    """Train H^m, X and F on every piece of ``corpus``.

    Labels = all bar units of all pieces (pieces without audio still inform F and the
    label set; their units get back-off measure models if they never occur with audio).
    """
    settings = settings or TrainSettings()
    features = features or FeatureCache(settings.features, progress)
    clusters = clusters or ClusterCache(
        settings.affinity_scale, (settings.k_min, settings.k_max), settings.seed
    )
    t_start = time.perf_counter()
    if not corpus.pieces:
        raise CorpusError(corpus.dir, "pieces", "no pieces to train on")
    labels = unit_order({u for p in corpus.pieces for u in p.bar_unit_labels()})
    notes: list[str] = []
    t0 = time.perf_counter()
    bars_by_unit, n_audio_bars = _bars_by_unit(corpus, labels, features, notes)
    t_feat = time.perf_counter() - t0
    if n_audio_bars == 0:
        raise CorpusError(corpus.dir, "pieces", "no piece has audio: cannot train the music models")
    t0 = time.perf_counter()
    groups, cinfo, n_clustered = _exchangeable_groups(corpus, labels, features, clusters)
    t_x = time.perf_counter() - t0
    if progress:
        progress(f"exchangeable groups from {n_clustered} pieces ({t_x:.1f} s)")
    t0 = time.perf_counter()

    def _mm_progress(done: int, total: int, unit: str) -> None:
        if progress and (done == total or done % 5 == 0):
            progress(f"measure models {done}/{total}")

    tm = train_measure_models(
        bars_by_unit, labels, settings.measure, seed=settings.seed, progress=_mm_progress
    )
    t_mm = time.perf_counter() - t0
    ng = NGramModel(
        labels,
        n=settings.ngram_order,
        smoothing=settings.smoothing,
        start_alpha=settings.start_alpha,
    )
    ng.fit([p.bar_unit_labels() for p in corpus.pieces])
    counts = Counter(u for p in corpus.pieces for u in p.bar_unit_labels())
    audio_counts = {u: len(v) for u, v in bars_by_unit.items()}
    summary = {
        "pieces": [p.id for p in corpus.pieces],
        "pieces_with_audio": sum(1 for p in corpus.pieces if p.has_audio),
        "bars": int(sum(counts.values())),
        "bars_with_audio": n_audio_bars,
        "unit_counts": {u: int(counts[u]) for u in labels},
        "unit_audio_counts": audio_counts,
        "majority_unit": max(labels, key=lambda u: (counts[u], -labels.index(u))),
        # the beat tempo the figures were danced at: the live tracker's prior
        "tempo_bpm": _tempo_summary(corpus),
        "seconds": {
            "features": round(t_feat, 3),
            "exchangeable": round(t_x, 3),
            "measure_models": round(t_mm, 3),
            "total": round(time.perf_counter() - t_start, 3),
        },
        "notes": notes,
    }
    return TrainedChoreography(labels, tm.scorer, ng, groups, tm.info, cinfo, summary)


def _bars_by_unit(
    corpus: Corpus, labels: list[str], features: FeatureCache, notes: list[str]
) -> tuple[dict[str, list[np.ndarray]], int]:
    """The CSCC bar features of every piece with audio, grouped by bar unit, and their
    number; a piece without audio gets a note."""
    bars_by_unit: dict[str, list[np.ndarray]] = {u: [] for u in labels}
    n_audio_bars = 0
    for p in corpus.pieces:
        bars = features.get(p)
        if bars is None:
            notes.append(f"piece {p.id}: no audio; used for transitions only")
            continue
        units = p.bar_unit_labels()
        for u, b in zip(units, bars, strict=False):
            bars_by_unit[u].append(b)
        n_audio_bars += len(bars)
    return bars_by_unit, n_audio_bars


def _exchangeable_groups(
    corpus: Corpus, labels: list[str], features: FeatureCache, clusters: ClusterCache
) -> tuple[np.ndarray, dict[str, dict[str, Any]], int]:
    """X: the exchangeable groups (N, N) from the per-piece clusterings of the pieces with
    audio, each clustered piece's ``{k, silhouette}`` (by piece id) and their number."""
    clist: list[tuple[list[str], np.ndarray]] = []
    cinfo: dict[str, dict[str, Any]] = {}
    for p in corpus.pieces:
        bars = features.get(p)
        if bars is None:
            continue
        c = clusters.get(p, bars)
        clist.append((p.bar_unit_labels(), c.labels))
        cinfo[p.id] = {
            "k": c.k,
            "silhouette": None if not np.isfinite(c.silhouette) else round(c.silhouette, 4),
        }
    return groups_from_clusterings(clist, labels), cinfo, len(clist)


def model_files(
    corpus: Corpus, trained: TrainedChoreography, settings: TrainSettings
) -> tuple[dict[str, Any], dict[str, dict[str, np.ndarray]]]:
    """The ``(meta, arrays)`` of a model directory for ``trained``."""
    labels = trained.labels
    meters = Counter(p.meter for p in corpus.pieces)
    unit_meters: dict[str, set[int]] = {u: set() for u in labels}
    for p in corpus.pieces:
        for u in p.bar_unit_labels():
            unit_meters[u].add(p.meter)
    meta: dict[str, Any] = {
        "kind": KIND,
        "choreo_version": CHOREO_VERSION,
        "corpus": corpus.name,
        "features": settings.features.to_dict(),
        "sample_rate": settings.features.sample_rate,
        "meter": int(max(meters, key=lambda m: (meters[m], -m))),
        "meters": sorted(int(m) for m in meters),
        "unit_meters": {u: sorted(v) for u, v in unit_meters.items()},
        "labels": labels,
        "figures": {u: list(split_unit_label(u)) for u in labels},
        "measure_models": {
            "settings": settings.measure.to_dict(),
            "units": trained.measure_info,
            "feature_normalisation": "z-score with the training set's feat_mean / feat_std",
        },
        "transitions": trained.ngram.summary(),
        "exchangeable": {
            "groups": group_lists(trained.groups, labels),
            "pieces": trained.clusterings,
            "affinity_scale": settings.affinity_scale,
            "k_range": [settings.k_min, settings.k_max],
        },
        "training": dict(trained.summary, settings=settings.to_dict()),
    }
    arrays = {
        "measure_models": trained.scorer.to_arrays(),
        "transitions": trained.ngram.to_arrays(),
        "exchangeable": {"groups": trained.groups.astype(np.uint8)},
    }
    return meta, arrays


def train_figure_section(
    corpus: Corpus, labels: list[str], seed: int, progress: Progress | None = None
) -> tuple[dict[str, Any], dict[str, np.ndarray]] | None:
    """Call ``learn2dance.offline.training.figure_models.train_figure_models`` when it exists
    (the motion models H^d); None (with a progress note) when absent or no motion."""
    import importlib

    try:
        figure_training = importlib.import_module("learn2dance.offline.training.figure_models")
    except ModuleNotFoundError as e:
        if e.name and e.name.endswith("figure_training"):
            if progress:
                progress(
                    "figure models: learn2dance.offline.training.figure_models not installed, skipped"
                )
            return None
        raise
    if not any(p.has_motion for p in corpus.pieces):
        if progress:
            progress("figure models: no piece has motion, skipped")
        return None

    def _p(done: int, total: int, unit: str) -> None:
        if progress and (done == total or done % 5 == 0):
            progress(f"figure models {done}/{total}")

    return figure_training.train_figure_models(corpus, labels, seed=seed, progress=_p)


def train(
    corpus: Corpus,
    out_dir: str | Path,
    settings: TrainSettings | None = None,
    *,
    figure_models: bool = True,
    progress: Progress | None = None,
) -> Path:
    """Train every model on ``corpus`` and write the model directory ``out_dir``."""
    settings = settings or TrainSettings()
    if settings.ngram_order < 2:
        raise ParameterError(f"ngram order must be >= 2, got {settings.ngram_order}")
    t0 = time.perf_counter()
    trained = train_choreography(corpus, settings, progress=progress)
    meta, arrays = model_files(corpus, trained, settings)
    if figure_models:
        t1 = time.perf_counter()
        fm = train_figure_section(corpus, trained.labels, settings.seed, progress)
        if fm is not None:
            meta["figure_models"], arrays["figure_models"] = fm
            meta["training"]["seconds"]["figure_models"] = round(time.perf_counter() - t1, 3)
        else:
            meta["training"]["notes"].append("figure models not trained")
    else:
        meta["training"]["notes"].append("figure models not trained (skipped on request)")
    meta["training"]["seconds"]["all"] = round(time.perf_counter() - t0, 3)
    check_model_arrays(arrays, out_dir)
    return save_model_dir(out_dir, meta, arrays)


def check_model_arrays(arrays: dict[str, dict[str, np.ndarray]], out_dir: str | Path) -> None:
    """Refuse a model with NaN or infinite numbers (the last line of defence against a
    corpus that slipped through validation): :func:`~learn2dance.realtime.modeldir.check_finite`
    on every array, the rule the loader applies (``-inf`` only in log-probability arrays)."""
    for group, arrs in arrays.items():
        for name, v in arrs.items():
            check_finite(
                Path(out_dir) / f"{group}.npz",
                name,
                v,
                advice="refusing to write the model; check the corpus with `l2d corpus check`",
            )
