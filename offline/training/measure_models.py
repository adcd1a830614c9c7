"""Musical measure models H^m (Section III-A-1): one left-to-right GMM-HMM per bar unit.

Each model h_j^m is an hmmlearn ``GMMHMM`` with diagonal covariances, trained with
Baum-Welch on the CSCC matrices ``F^{m_t}`` of the bars that co-occur with bar unit l_j.

Topology: left-to-right, ``a_ik != 0`` only for ``k = i, i+1, i+2`` (the skip accounts for
shorter bars); the chain starts in state 0. Initial transition rows put 0.5 / 0.35 / 0.15 on
stay / next / skip (renormalised at the last states). EM keeps every zero exactly zero
(expected counts of a forbidden transition are zero and hmmlearn's Dirichlet prior is 1,
i.e. no pseudo-count); a row of a state EM never visits keeps its initial values.

Features are z-normalised with the training set's global mean and standard deviation
(stored in the model) before training and scoring; variances are floored at ``var_floor``
(normalised units, so a fraction of the global variance) after every EM iteration.

Initialisation: every bar is cut into S equal parts (uniform segmentation); the frames of
state i seed its M mixture means (a seeded k-means of a few iterations) and variances.

Policy for bar units with few examples (never a crash):

- mixtures ``M_j = min(M, max(1, n_frames_j // (S_j * min_frames_per_component)))``: a
  unit with little data gets fewer mixtures, down to one Gaussian per state;
- states ``S_j = min(S, shortest bar length in frames)``;
- a unit with no training bar with audio (it occurs only in pieces without audio) gets a
  copy of the *background model*, one HMM trained on all training bars (flag
  ``"backoff"``), so it stays decodable but is never favoured by the music;
- if EM fails numerically, the initial (segmental) parameters are kept (flag
  ``"em_failed"``).

Training runs inside ``threadpool_limits(1)`` (the machine is shared; the per-unit fits
are small).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from hmmlearn.hmm import GMMHMM
from threadpoolctl import threadpool_limits

from learn2dance.realtime.choreography.scoring import MeasureScorer
from learn2dance.realtime.errors import ParameterError

_TOPOLOGY_INIT = (0.5, 0.35, 0.15)


@dataclass(frozen=True)
class MeasureModelSettings:
    """n_states : states per HMM (S); n_mix : Gaussians per state (M);
    n_iter : max EM iterations; tol : stop when the log-likelihood gain per frame is
    below this (nats); var_floor : variance floor (normalised feature units);
    min_frames_per_component : frames needed per Gaussian before another mixture is used."""

    n_states: int = 4
    n_mix: int = 2
    n_iter: int = 8
    tol: float = 1e-3
    var_floor: float = 1e-2
    min_frames_per_component: int = 20

    def __post_init__(self) -> None:
        for k in ("n_states", "n_mix", "n_iter", "min_frames_per_component"):
            v = getattr(self, k)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ParameterError(f"measure model setting {k} must be an int >= 1, got {v!r}")
        if not self.var_floor > 0:
            raise ParameterError(f"var_floor must be > 0, got {self.var_floor}")
        if not self.tol >= 0:
            raise ParameterError(f"tol must be >= 0, got {self.tol}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class _LRGMMHMM(GMMHMM):
    """GMMHMM whose parameters are set by the caller: ``_init`` only prepares the priors
    (hmmlearn's own ``_init`` runs k-means on all data regardless of ``init_params``)."""

    def _init(self, X: np.ndarray, lengths: Any = None) -> None:
        self._check_and_set_n_features(X)
        self._init_covar_priors()
        self._fix_priors_shape()


def left_to_right_transmat(n_states: int) -> np.ndarray:
    """(S, S) initial transition matrix: non-zero only at k = i, i+1, i+2."""
    a = np.zeros((n_states, n_states))
    for i in range(n_states):
        for d, p in enumerate(_TOPOLOGY_INIT):
            if i + d < n_states:
                a[i, i + d] = p
        a[i] /= a[i].sum()
    return a


def topology_mask(n_states: int) -> np.ndarray:
    """(S, S) bool: the allowed transitions (k - i in {0, 1, 2})."""
    i, k = np.indices((n_states, n_states))
    return (k - i >= 0) & (k - i <= 2)


def _kmeans(x: np.ndarray, k: int, rng: np.random.Generator, iters: int = 8) -> np.ndarray:
    """A few Lloyd iterations from k distinct random frames; returns (k, D) centres."""
    if x.shape[0] <= k:
        c = x[rng.choice(x.shape[0], size=k, replace=True)]
        return c + 1e-3 * rng.standard_normal(c.shape)
    c = x[rng.choice(x.shape[0], size=k, replace=False)].copy()
    for _ in range(iters):
        d = ((x[:, None, :] - c[None]) ** 2).sum(-1)
        lab = d.argmin(1)
        for j in range(k):
            sel = x[lab == j]
            if sel.shape[0]:
                c[j] = sel.mean(0)
    return c


def _segmental_init(
    bars: list[np.ndarray], n_states: int, n_mix: int, var_floor: float, rng: np.random.Generator
) -> dict[str, np.ndarray]:
    d = bars[0].shape[1]
    per_state: list[list[np.ndarray]] = [[] for _ in range(n_states)]
    for b in bars:
        cuts = np.linspace(0, b.shape[0], n_states + 1).round().astype(int)
        for s in range(n_states):
            seg = b[cuts[s] : max(cuts[s + 1], cuts[s] + 1)] if cuts[s] < b.shape[0] else b[-1:]
            per_state[s].append(seg)
    means = np.zeros((n_states, n_mix, d))
    covars = np.zeros((n_states, n_mix, d))
    allx = np.concatenate(bars)
    gvar = np.maximum(allx.var(0), var_floor)
    for s in range(n_states):
        x = np.concatenate(per_state[s])
        means[s] = _kmeans(x, n_mix, rng)
        v = x.var(0) if x.shape[0] > 1 else gvar
        covars[s] = np.maximum(v, var_floor)[None]
    return {
        "startprob": np.eye(n_states)[0],
        "transmat": left_to_right_transmat(n_states),
        "weights": np.full((n_states, n_mix), 1.0 / n_mix),
        "means": means,
        "covars": covars,
    }


def _params_ok(h: GMMHMM) -> bool:
    return bool(
        np.all(np.isfinite(h.means_))
        and np.all(np.isfinite(h.covars_))
        and np.all(h.covars_ > 0)
        and np.all(np.isfinite(h.weights_))
        and np.all(np.isfinite(h.transmat_))
        and np.allclose(h.transmat_.sum(1), 1.0)
        and np.allclose(h.weights_.sum(1), 1.0)
    )


def _repair(h: GMMHMM, prev: dict[str, np.ndarray]) -> None:
    """Restore what EM left degenerate from ``prev``: transition rows of states never
    visited, mixture weights of such states, and means / variances of unused Gaussians."""
    tm = h.transmat_.copy()
    bad_rows = ~np.isfinite(tm).all(1) | ~np.isclose(tm.sum(1), 1.0)
    tm[bad_rows] = prev["transmat"][bad_rows]
    h.transmat_ = tm
    w = h.weights_.copy()
    bad_w = ~np.isfinite(w).all(1) | ~np.isclose(w.sum(1), 1.0)
    w[bad_w] = prev["weights"][bad_w]
    h.weights_ = w
    bad_c = ~np.isfinite(h.means_).all(2) | ~np.isfinite(h.covars_).all(2)
    h.means_ = np.where(bad_c[..., None], prev["means"], h.means_)
    h.covars_ = np.where(bad_c[..., None], prev["covars"], h.covars_)


def _initial_model(
    s: int, m: int, n_features: int, init: dict[str, np.ndarray], seed: int
) -> _LRGMMHMM:
    """A left-to-right GMM-HMM with ``s`` states of ``m`` mixtures set to ``init``; its
    ``fit`` runs one EM iteration (the loop of :func:`_fit_em` drives it)."""
    h = _LRGMMHMM(
        n_components=s,
        n_mix=m,
        covariance_type="diag",
        n_iter=1,
        tol=0.0,
        params="tmcw",
        init_params="",
        random_state=int(seed) % (2**32),
        implementation="scaling",
    )
    h.n_features = n_features
    h.startprob_ = init["startprob"]
    h.transmat_ = init["transmat"]
    h.weights_ = init["weights"]
    h.means_ = init["means"]
    h.covars_ = init["covars"]
    return h


def _fit_em(
    h: _LRGMMHMM,
    x: np.ndarray,
    lens: np.ndarray,
    settings: MeasureModelSettings,
    flags: list[str],
) -> tuple[int, float]:
    """Baum-Welch one iteration at a time until the gain per frame falls below
    ``settings.tol`` (an iteration that fails or leaves non-finite parameters is undone
    and flagged ``em_failed``). Returns (iterations, final log-likelihood)."""
    n_frames = int(lens.sum())
    prev_ll = -np.inf
    it = 0
    ll = float("nan")
    for _it in range(1, settings.n_iter + 1):
        it = _it
        snap = {
            "transmat": h.transmat_.copy(),
            "weights": h.weights_.copy(),
            "means": h.means_.copy(),
            "covars": h.covars_.copy(),
        }
        try:
            try:
                with np.errstate(divide="ignore", invalid="ignore"):  # repaired below
                    h.fit(x, lens)
            except ValueError:  # "forward pass failed with underflow": retry in log domain
                h.implementation = "log"
                with np.errstate(divide="ignore", invalid="ignore"):
                    h.fit(x, lens)
            _repair(h, snap)
            h.covars_ = np.maximum(h.covars_, settings.var_floor)
            if not _params_ok(h):
                raise FloatingPointError("non-finite parameters")
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            h.transmat_, h.weights_ = snap["transmat"], snap["weights"]
            h.means_, h.covars_ = snap["means"], snap["covars"]
            flags.append("em_failed")
            break
        ll = float(h.monitor_.history[-1]) if h.monitor_.history else float("nan")
        if np.isfinite(prev_ll) and (ll - prev_ll) / n_frames < settings.tol:
            break
        prev_ll = ll
    return it, ll


def train_one(
    bars: list[np.ndarray],
    settings: MeasureModelSettings,
    seed: int,
) -> tuple[GMMHMM, dict[str, Any]]:
    """Train one left-to-right diag GMM-HMM on normalised bars (each (frames, D)).

    Returns the hmmlearn model and an info dict (states, mixtures, examples, frames,
    iterations, final log-likelihood per frame, flags).
    """
    if not bars:
        raise ParameterError("train_one needs at least one bar")
    rng = np.random.default_rng(seed)
    lens = np.array([b.shape[0] for b in bars])
    n_frames = int(lens.sum())
    s = int(min(settings.n_states, max(1, lens.min())))
    m = int(min(settings.n_mix, max(1, n_frames // (s * settings.min_frames_per_component))))
    init = _segmental_init(bars, s, m, settings.var_floor, rng)
    h = _initial_model(s, m, bars[0].shape[1], init, seed)
    x = np.concatenate(bars)
    flags: list[str] = []
    it, ll = _fit_em(h, x, lens, settings, flags)
    h.implementation = "log"  # robust scoring for whoever uses the hmmlearn object
    # the topology zeros are structural: enforce them bit-exactly (they are already zero)
    h.transmat_ = np.where(topology_mask(s), h.transmat_, 0.0)
    info = {
        "n_states": s,
        "n_mix": m,
        "n_examples": len(bars),
        "n_frames": n_frames,
        "iterations": it,
        "loglik_per_frame": round(ll / n_frames, 4) if np.isfinite(ll) else None,
        "flags": flags,
    }
    return h, info


@dataclass
class TrainedMeasureModels:
    """The result of :func:`train_measure_models`: a scorer plus per-unit summaries."""

    scorer: MeasureScorer
    info: list[dict[str, Any]]
    models: list[GMMHMM]


def pack(models: list[GMMHMM], feat_mean: np.ndarray, feat_std: np.ndarray) -> MeasureScorer:
    """Pad a list of hmmlearn diag GMMHMMs into one :class:`MeasureScorer`."""
    n = len(models)
    s_max = max(h.n_components for h in models)
    m_max = max(h.n_mix for h in models)
    d = models[0].means_.shape[2]
    means = np.zeros((n, s_max, m_max, d))
    covars = np.ones((n, s_max, m_max, d))
    logw = np.full((n, s_max, m_max), -np.inf)
    logt = np.full((n, s_max, s_max), -np.inf)
    logs = np.full((n, s_max), -np.inf)
    with np.errstate(divide="ignore"):
        for j, h in enumerate(models):
            s, m = h.n_components, h.n_mix
            means[j, :s, :m] = h.means_
            covars[j, :s, :m] = h.covars_
            logw[j, :s, :m] = np.log(h.weights_)
            logt[j, :s, :s] = np.log(h.transmat_)
            logs[j, :s] = np.log(h.startprob_)
    return MeasureScorer(
        means, covars, logw, logt, logs, feat_mean.astype(float), feat_std.astype(float)
    )


def train_measure_models(
    bars_by_unit: dict[str, list[np.ndarray]],
    units: list[str],
    settings: MeasureModelSettings | None = None,
    *,
    seed: int = 0,
    progress: Callable[[int, int, str], None] | None = None,
) -> TrainedMeasureModels:
    """Train H^m: one HMM per bar unit in ``units`` (the model's label order).

    bars_by_unit : unit label -> list of raw CSCC bar matrices (frames, D); units absent or
        with an empty list get the background model (see the module policy).
    progress : optional callback ``(done, total, unit)``.
    """
    settings = settings or MeasureModelSettings()
    allbars = [b for u in units for b in bars_by_unit.get(u, [])]
    if not allbars:
        raise ParameterError("no training bars with audio: cannot train measure models")
    allx = np.concatenate(allbars)
    mean = allx.mean(0)
    std = np.maximum(allx.std(0), 1e-6)
    norm = {u: [(b - mean) / std for b in bars_by_unit.get(u, [])] for u in units}
    models: list[GMMHMM | None] = []
    infos: list[dict[str, Any]] = []
    background: tuple[GMMHMM, dict[str, Any]] | None = None
    with threadpool_limits(1):
        for j, u in enumerate(units):
            if norm[u]:
                h, info = train_one(norm[u], settings, seed * 100003 + j)
            else:
                if background is None:
                    pooled = [b for v in units for b in norm[v]]
                    background = train_one(pooled, settings, seed * 100003 + len(units))
                h = background[0]
                info = dict(background[1], n_examples=0, n_frames=0, flags=["backoff"])
            info["unit"] = u
            models.append(h)
            infos.append(info)
            if progress is not None:
                progress(j + 1, len(units), u)
    scorer = pack([h for h in models if h is not None], mean, std)
    return TrainedMeasureModels(scorer, infos, [h for h in models if h is not None])
