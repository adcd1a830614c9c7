"""The trained choreography model at run time (no hmmlearn / scikit-learn needed).

``DanceModel.load(model_dir)`` reads a directory written by ``l2d train``
(see ``learn2dance.offline.training.train`` for the layout), validates it and exposes:

- ``labels`` (N bar units, model order), ``figures`` (unit -> (figure, part, n_bars)),
  ``meter`` / ``meters`` / ``unit_meters``;
- ``features`` (:class:`FeatureSettings`) and ``sample_rate`` (Hz);
- ``scorer`` (:class:`MeasureScorer`): ``score_bars(list of (frames, 36)) -> (T, N)``;
- ``log_A`` (N, N), ``log_start`` (N,): the figure transition model (bigram);
- for an n-gram with n > 2 (``l2d train --ngram N``): ``state_label`` (S,),
  ``state_log_A`` (S, S), ``state_log_start`` (S,), its expanded first-order form (states
  = the (n-1)-label histories seen in training, each emitting its last label), which
  :meth:`DanceModel.decode` and the live engine decode with; None for a bigram;
- ``groups`` (N, N) bool: ``groups[j, i]`` = l_i in G_j;
- ``figure_models_meta`` / ``figure_models_arrays``: the motion models' section
  (``meta["figure_models"]`` and the ``figure_models`` array group), and
  ``figure_models``: the :class:`~learn2dance.realtime.motion.figure_models.FigureModels`
  built from them (on first use); None when the model has none;
- :meth:`DanceModel.decoding_states`: the :class:`DecodingStates` the live decoder runs
  over (the labels of a bigram, the expanded histories of an n-gram, their meter masks,
  their scores and the hold figure).

The one model class of training (``l2d train`` writes the directory), synthesis
(``l2d synth``) and the live engine (``l2d live``), all loading it with
:meth:`DanceModel.load`.

Every problem raises :class:`ModelError` naming the file and the field.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from learn2dance.realtime.beats.tracker import tempo_prior_kwargs
from learn2dance.realtime.choreography.cscc import FeatureSettings, bar_cscc
from learn2dance.realtime.choreography.decoding import METER_PENALTY, decode, restrict
from learn2dance.realtime.choreography.scoring import ARRAY_NAMES, MeasureScorer
from learn2dance.realtime.errors import ModelError, ParameterError
from learn2dance.realtime.modeldir import load_model_dir
from learn2dance.realtime.motion.figure_models import FigureModels

KIND = "learn2dance.choreography"
CHOREO_VERSION = 1


#: meters the beat tracker follows (``realtime.beats``)
TRACKED_METERS = (2, 3, 4)


def trackable_meters(meters: Any) -> tuple[int, ...]:
    """The meters among ``meters`` that the beat tracker can follow, sorted."""
    return tuple(sorted({int(m) for m in meters if int(m) in TRACKED_METERS}))


def penalty_of_mask(mask: np.ndarray | None) -> np.ndarray | None:
    """(N,) log-emission offsets of a meter's unit mask: 0 for the units danced in the
    bar's meter, ``-METER_PENALTY`` for the others (they are then chosen only where the
    transition model allows nothing else). None when there is no mask or it is empty."""
    if mask is None:
        return None
    mask = np.asarray(mask, bool)
    if not mask.any():
        return None
    return np.where(mask, 0.0, -METER_PENALTY)


@dataclass(frozen=True)
class DecodingStates:
    """The state space the live decoder runs over (:meth:`DanceModel.decoding_states`).

    A bigram's states are its N labels; an n-gram's (n > 2) are its S expanded
    (n-1)-label histories, state ``s`` dancing ``labels[s]`` (the label
    ``state_label[s]`` of the model).

    labels : S labels, one per state; log_trans (S, S); log_start (S,); groups (S, S) bool
    scorer : the model's measure models (scores the N labels; :meth:`score` maps to states)
    state_label : (S,) label index of each state; None for a bigram (states = labels)
    meter_masks : meter -> (S,) bool, the states danced in that meter, for a model trained
        in several meters the tracker follows; None otherwise
    """

    labels: list[str]
    log_trans: np.ndarray
    log_start: np.ndarray
    groups: np.ndarray
    scorer: Any
    state_label: np.ndarray | None = None
    meter_masks: dict[int, np.ndarray] | None = None

    def score(self, feats: np.ndarray) -> np.ndarray:
        """One bar's CSCC frames (frames, 36) -> (S,) log-likelihoods of the states."""
        b = self.scorer.score_bar(feats)
        return b if self.state_label is None else b[self.state_label]

    def score_bars(self, bars: list[np.ndarray]) -> np.ndarray:
        """T bars (each (frames, 36)) -> (T, S) log-likelihoods of the states."""
        b = self.scorer.score_bars(bars)
        return b if self.state_label is None else b[:, self.state_label]

    def meter_mask(self, meter: int | None) -> np.ndarray | None:
        """(S,) bool: the states danced in ``meter``. None for single-meter models, or a
        meter with no states."""
        if self.meter_masks is None or meter is None:
            return None
        mask = self.meter_masks.get(int(meter))
        return mask if mask is not None and mask.any() else None

    def meter_penalty(self, meter: int | None) -> np.ndarray | None:
        """(S,) offsets added to a bar's log-emissions (:func:`penalty_of_mask` of
        :meth:`meter_mask`; the rule ``l2d synth`` applies too). None for single-meter
        models, or a meter with no states."""
        return penalty_of_mask(self.meter_mask(meter))

    def hold_label(self) -> str:
        """The figure danced while the beat lock is lost: a label containing ``HOLD`` if
        the model has one, else the most likely start figure."""
        for lab in self.labels:
            if "HOLD" in lab.upper():
                return lab
        return self.labels[int(np.argmax(self.log_start))]


@dataclass
class DanceModel:
    """A loaded choreography model (see module docstring)."""

    path: Path
    meta: dict[str, Any]
    labels: list[str]
    features: FeatureSettings
    scorer: MeasureScorer
    log_A: np.ndarray
    log_start: np.ndarray
    groups: np.ndarray
    figure_models_meta: dict[str, Any] | None = None
    figure_models_arrays: dict[str, np.ndarray] | None = None
    state_label: np.ndarray | None = None
    state_log_A: np.ndarray | None = None
    state_log_start: np.ndarray | None = None

    # ------------------------------------------------------------------ properties
    def states(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The decoding state space ``(state_label (S,), log_A (S, S), log_start (S,))``:
        the labels themselves for a bigram, the expanded histories for n > 2."""
        if self.state_label is None:
            return np.arange(self.n_labels), self.log_A, self.log_start
        return self.state_label, self.state_log_A, self.state_log_start

    @property
    def n_labels(self) -> int:
        return len(self.labels)

    @property
    def sample_rate(self) -> int:
        return self.features.sample_rate

    @property
    def meter(self) -> int:
        return int(self.meta["meter"])

    @property
    def meters(self) -> list[int]:
        return [int(m) for m in self.meta.get("meters", [self.meter])]

    @property
    def unit_meters(self) -> dict[str, list[int]]:
        return {u: [int(m) for m in v] for u, v in self.meta.get("unit_meters", {}).items()}

    @property
    def figures(self) -> dict[str, tuple[str, int, int]]:
        return {u: (str(v[0]), int(v[1]), int(v[2])) for u, v in self.meta["figures"].items()}

    def index(self, label: str) -> int:
        try:
            return self.labels.index(label)
        except ValueError:
            raise ParameterError(
                f"unknown figure / bar unit {label!r}; the model has {self.labels}"
            ) from None

    def meter_mask(self, meter: int) -> np.ndarray:
        """(N,) bool: the bar units danced in ``meter`` (beats per bar) in training. Pass it
        to :func:`learn2dance.realtime.choreography.decoding.restrict` to keep, e.g., 3/4 figures out
        of 4/4 music. All True when the model lists no unit meters."""
        um = self.unit_meters
        if not um:
            return np.ones(self.n_labels, bool)
        return np.array([int(meter) in um.get(u, []) for u in self.labels])

    @property
    def tracked_meters(self) -> tuple[int, ...]:
        """The model's meters the beat tracker follows (:func:`trackable_meters`)."""
        return trackable_meters(self.meters)

    def meter_penalty(self, meter: int | None) -> np.ndarray | None:
        """(N,) offsets to add to the log-emissions of a bar in ``meter``
        (:func:`penalty_of_mask` of :meth:`meter_mask`) for a model trained in several
        trackable meters (``l2d synth``, as the live engine); None otherwise."""
        if meter is None or len(self.tracked_meters) < 2:
            return None
        return penalty_of_mask(self.meter_mask(int(meter)))

    def allowed(self, prev: str | int, nxt: str | int) -> bool:
        """Whether the transition model allows ``prev -> nxt`` (labels or indices)."""
        i = prev if isinstance(prev, (int, np.integer)) else self.index(prev)
        j = nxt if isinstance(nxt, (int, np.integer)) else self.index(nxt)
        return bool(np.isfinite(self.log_A[i, j]))

    @property
    def tempo_prior(self) -> tuple[float, float] | None:
        """(BPM, octaves): the beat tempo the figures were trained at, as a tracker prior
        (``model.json["training"]["tempo_bpm"]``, written by ``l2d train``); None for a
        model without it (older models: the tracker's default prior is used)."""
        t = (self.meta.get("training") or {}).get("tempo_bpm") or {}
        try:
            bpm, octv = float(t["prior_bpm"]), float(t["prior_octaves"])
        except (KeyError, TypeError, ValueError):
            return None
        if not (20.0 <= bpm <= 400.0 and 0.0 < octv <= 2.0):
            return None
        return bpm, octv

    @property
    def multi_meter(self) -> bool:
        """Trained in several meters the tracker follows (e.g. the demo corpus: 3/4 and
        4/4): the tracker then estimates the meter among them and each bar is danced with
        the figures of its meter."""
        return len(self.tracked_meters) > 1

    @property
    def source(self) -> str:
        """The model directory, for messages."""
        return str(self.path)

    @cached_property
    def figure_models(self) -> FigureModels | None:
        """The dance figure models (built from ``figure_models_meta`` / ``_arrays`` on
        first use); None when the model has none."""
        if self.figure_models_meta is None or self.figure_models_arrays is None:
            return None
        return FigureModels.from_model(
            self.figure_models_meta, self.figure_models_arrays, str(self.path / "model.json")
        )

    def tracker_kwargs(self, use_prior: bool = True) -> dict[str, float]:
        """Tempo-prior arguments for ``BeatTracker`` / ``track_offline`` (empty when the
        model has none, or ``use_prior`` is False: the tracker's default prior)."""
        return tempo_prior_kwargs(self.tempo_prior if use_prior else None)

    def decoding_states(self) -> DecodingStates:
        """The state space the live decoder runs over (:class:`DecodingStates`)."""
        sl = self.state_label
        masks = None
        if self.multi_meter:
            masks = {}
            for m in self.meters:
                mask = np.asarray(self.meter_mask(m), bool)
                masks[m] = mask if sl is None else mask[sl]
        if sl is None:  # a bigram: the decoding states are the labels
            return DecodingStates(
                list(self.labels),
                np.asarray(self.log_A, float),
                np.asarray(self.log_start, float),
                np.asarray(self.groups, dtype=bool),
                self.scorer,
                meter_masks=masks,
            )
        sl = np.asarray(sl, np.intp)
        return DecodingStates(  # an n-gram (n > 2): its expanded histories
            [self.labels[k] for k in sl],
            np.asarray(self.state_log_A, float),
            np.asarray(self.state_log_start, float),
            np.asarray(self.groups, dtype=bool)[np.ix_(sl, sl)],
            self.scorer,
            state_label=sl,
            meter_masks=masks,
        )

    # ------------------------------------------------------------------ use
    def score_bars(self, bars: list[np.ndarray]) -> np.ndarray:
        """log b_t(j) of T bars (each (frames, 36) CSCC) -> (T, N)."""
        return self.scorer.score_bars(bars)

    def bar_features(self, segment: np.ndarray, sr: int, **kw: Any) -> np.ndarray:
        """CSCC of one bar with this model's settings (see ``features.bar_cscc``)."""
        return bar_cscc(segment, sr, self.features, **kw)

    def decode(
        self, log_b: np.ndarray, mode: str = "single_best", seed: int = 0, meter: int | None = None
    ) -> list[str]:
        """Decode a figure (bar unit) label per bar with one of the five decoders.

        meter : if given, only the units danced in that meter in training are used
            (:meth:`meter_mask` + ``decoding.restrict``); default: all units (the paper)."""
        sl, log_A, log_start = self.states()
        log_b = np.asarray(log_b, float)[:, sl]
        groups = self.groups[np.ix_(sl, sl)]
        if meter is not None:
            log_b, log_A, log_start = restrict(log_b, log_A, log_start, self.meter_mask(meter)[sl])
        path = decode(mode, log_b, log_A, log_start, groups=groups, seed=seed)
        return [self.labels[sl[i]] for i in path]

    # ------------------------------------------------------------------ loading
    @classmethod
    def load(cls, model_dir: str | Path) -> DanceModel:
        """Load and validate a model directory written by ``l2d train``: the one way
        training, synthesis and the live engine load a model. Every problem raises
        :class:`ModelError` naming the file and the field."""
        d = Path(model_dir)
        meta, arrays = load_model_dir(d)
        mj = d / "model.json"
        labels = _check_header(meta, mj)
        n = len(labels)
        feats = _load_features(meta, mj)
        _check_array_groups(meta, arrays, d)
        mm_file = d / meta["arrays"]["measure_models"]
        scorer = _load_scorer(arrays["measure_models"], mm_file, n, feats)
        tr_file = d / meta["arrays"]["transitions"]
        log_A, log_start = _load_transitions(arrays["transitions"], tr_file, labels)
        groups = _load_groups(arrays["exchangeable"], d / meta["arrays"]["exchangeable"], n)
        fm_meta = meta.get("figure_models")
        fm_arr = arrays.get("figure_models")
        if (fm_meta is None) != (fm_arr is None):
            raise ModelError(
                mj, "field 'figure_models' and array group 'figure_models' go together"
            )
        st = _load_states(arrays["transitions"], n, tr_file)
        model = cls(d, meta, labels, feats, scorer, log_A, log_start, groups, fm_meta, fm_arr, *st)
        _ = model.figure_models  # built (and checked) now, not seconds into the show
        return model


def _load_groups(ex: dict[str, np.ndarray], ex_file: Path, n: int) -> np.ndarray:
    """The exchangeable groups (N, N): bool, or integers 0 / 1."""
    g = np.asarray(ex["groups"])
    if g.shape != (n, n):
        raise ModelError(ex_file, f"groups must be ({n}, {n}), got {g.shape}")
    if g.dtype != bool and not (g.dtype.kind in "iu" and np.isin(g, (0, 1)).all()):
        raise ModelError(ex_file, f"groups must be a bool (N, N) array, got dtype {g.dtype}")
    return g.astype(bool)


def _check_header(meta: dict[str, Any], mj: Path) -> list[str]:
    """Validate model.json's kind, version, labels and meters; return the labels."""
    if meta.get("kind") != KIND:
        raise ModelError(mj, f"field 'kind' must be {KIND!r}, got {meta.get('kind')!r}")
    if meta.get("choreo_version") != CHOREO_VERSION:
        raise ModelError(
            mj,
            f"field 'choreo_version' {meta.get('choreo_version')!r} is not supported ({CHOREO_VERSION})",
        )
    for k in ("labels", "features", "meter", "meters", "unit_meters", "figures"):
        if k not in meta:
            raise ModelError(mj, f"missing field {k!r}")
    labels = meta["labels"]
    if not isinstance(labels, list) or not labels or not all(isinstance(x, str) for x in labels):
        raise ModelError(mj, "field 'labels' must be a non-empty list of strings")
    if len(set(labels)) != len(labels):
        raise ModelError(mj, "field 'labels' has duplicates")
    _check_meters(meta, mj, labels)
    return labels


def _load_features(meta: dict[str, Any], mj: Path) -> FeatureSettings:
    try:
        feats = FeatureSettings.from_dict(meta["features"])
    except ParameterError as e:
        raise ModelError(mj, f"field 'features': {e}") from e
    if meta.get("sample_rate", feats.sample_rate) != feats.sample_rate:
        raise ModelError(mj, "field 'sample_rate' disagrees with features.sample_rate")
    return feats


def _check_array_groups(meta: dict[str, Any], arrays: dict[str, Any], d: Path) -> None:
    """The array groups (and their arrays) a choreography model needs are all there."""
    groups_needed = {
        "measure_models": ARRAY_NAMES,
        "transitions": ("log_A", "log_start"),
        "exchangeable": ("groups",),
    }
    for g, names in groups_needed.items():
        f = d / meta.get("arrays", {}).get(g, f"{g}.npz")
        if g not in arrays:
            raise ModelError(f, f"array group {g!r} missing from model.json 'arrays'")
        for k in names:
            if k not in arrays[g]:
                raise ModelError(f, f"missing array {k!r}")


def _load_scorer(
    arrays: dict[str, np.ndarray], mm_file: Path, n: int, feats: FeatureSettings
) -> MeasureScorer:
    try:
        scorer = MeasureScorer.from_arrays(arrays)
    except ParameterError as e:
        raise ModelError(mm_file, str(e)) from e
    if scorer.n_models != n:
        raise ModelError(mm_file, f"has {scorer.n_models} models but model.json lists {n} labels")
    if scorer.n_features != feats.n_features:
        raise ModelError(
            mm_file,
            f"models use {scorer.n_features} features, settings give {feats.n_features}",
        )
    return scorer


def _load_transitions(
    tr: dict[str, np.ndarray], tr_file: Path, labels: list[str]
) -> tuple[np.ndarray, np.ndarray]:
    """The bigram ``log_A`` (N, N) and ``log_start`` (N,), validated."""
    n = len(labels)
    log_A = np.asarray(tr["log_A"], float)
    log_start = np.asarray(tr["log_start"], float)
    if log_A.shape != (n, n) or log_start.shape != (n,):
        raise ModelError(
            tr_file,
            f"log_A must be ({n}, {n}) and log_start ({n},), got {log_A.shape}, {log_start.shape}",
        )
    if np.any(np.isnan(log_A)) or np.any(np.isnan(log_start)) or np.any(log_A > 1e-9):
        raise ModelError(tr_file, "log_A / log_start contain NaN or probabilities > 1")
    if not np.all(np.isfinite(log_A).any(axis=1)):
        bad = labels[int(np.nonzero(~np.isfinite(log_A).any(axis=1))[0][0])]
        raise ModelError(tr_file, f"log_A: unit {bad!r} has no allowed successor (dead end)")
    if not np.allclose(np.exp(log_A).sum(1), 1.0, atol=1e-6) or not np.isclose(
        np.exp(log_start).sum(), 1.0, atol=1e-6
    ):
        raise ModelError(tr_file, "log_A rows and log_start must each sum to probability 1")
    return log_A, log_start


#: beats per bar a model may record: the corpus format's range (docs/corpus-format.md)
METER_RANGE = (1, 16)


def _is_meter(m: Any) -> bool:
    lo, hi = METER_RANGE
    return isinstance(m, int) and not isinstance(m, bool) and lo <= m <= hi


def _check_meters(meta: dict[str, Any], mj: Path, labels: list[str]) -> None:
    """Validate model.json's 'meter', 'meters', 'unit_meters' and 'figures' fields."""
    lo, hi = METER_RANGE
    want = f"an integer number of beats per bar ({lo}-{hi})"
    if not _is_meter(meta["meter"]):
        raise ModelError(mj, f"field 'meter' must be {want}, got {meta['meter']!r}")
    meters = meta.get("meters", [meta["meter"]])
    if not isinstance(meters, list) or not meters or not all(_is_meter(m) for m in meters):
        raise ModelError(mj, f"field 'meters' must be a non-empty list of {want}, got {meters!r}")
    if meta["meter"] not in meters:  # 'meter' is the most common of the trained 'meters'
        raise ModelError(
            mj, f"field 'meter' ({meta['meter']}) is not one of field 'meters' {meters}"
        )
    um = meta["unit_meters"]
    if (
        not isinstance(um, dict)
        or not set(labels) <= set(um)
        or not all(isinstance(v, list) and all(_is_meter(m) for m in v) for v in um.values())
    ):
        raise ModelError(
            mj, f"field 'unit_meters' must map each unit of 'labels' to a list of {want}"
        )
    figs = meta["figures"]
    if not isinstance(figs, dict):
        raise ModelError(mj, "field 'figures' must map each unit to [figure, part, n_bars]")
    for u in labels:
        v = figs.get(u)
        if (
            not isinstance(v, list)
            or len(v) != 3
            or not isinstance(v[0], str)
            or not all(isinstance(x, int) and not isinstance(x, bool) for x in v[1:])
        ):
            raise ModelError(mj, f"field 'figures.{u}' must be [figure, part, n_bars], got {v!r}")


def _load_states(tr: dict[str, np.ndarray], n: int, f: Path) -> tuple:
    """The optional expanded n-gram arrays of ``transitions.npz``, validated."""
    names = ("state_label", "state_log_A", "state_log_start")
    have = [k in tr for k in names]
    if not any(have):
        return (None, None, None)
    if not all(have):
        raise ModelError(f, f"needs all of {names} or none, has {[k for k in names if k in tr]}")
    sl = np.asarray(tr["state_label"])
    la = np.asarray(tr["state_log_A"], float)
    ls = np.asarray(tr["state_log_start"], float)
    m = sl.shape[0] if sl.ndim == 1 else -1
    if m < 1 or not np.issubdtype(sl.dtype, np.integer) or sl.min() < 0 or sl.max() >= n:
        raise ModelError(f, f"state_label must be (S,) integers in 0..{n - 1}")
    if la.shape != (m, m) or ls.shape != (m,):
        raise ModelError(
            f,
            f"state_log_A must be ({m}, {m}) and state_log_start ({m},), got {la.shape}, "
            f"{ls.shape}",
        )
    if np.any(np.isnan(la)) or np.any(la > 1e-9) or not np.isfinite(la).any(axis=1).all():
        raise ModelError(f, "state_log_A has NaN, probabilities > 1 or a dead-end state")
    if not np.allclose(np.exp(la).sum(1), 1.0, atol=1e-6) or not np.isclose(
        np.exp(ls).sum(), 1.0, atol=1e-6
    ):
        raise ModelError(f, "state_log_A rows and state_log_start must each sum to 1")
    return (sl.astype(np.intp), la, ls)
