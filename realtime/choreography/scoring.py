"""Emission scores ``b_t(j) = log P(F^{m_t} | h_j^m)`` (eq. 10) without hmmlearn.

The musical measure models H^m (one left-to-right HMM with diagonal-covariance Gaussian
mixture emissions per figure / bar unit) are stored as padded arrays so that all figures
are scored at once:

===================  =====================  ==============================================
array                shape                  meaning
===================  =====================  ==============================================
``means``            (N, S, M, D)           mixture means (normalised feature units)
``covars``           (N, S, M, D)           diagonal variances (normalised units), > 0
``log_weights``      (N, S, M)              log mixture weights; -inf for padded mixtures
``log_transmat``     (N, S, S)              log state transitions; -inf where a_ik = 0
``log_startprob``    (N, S)                 log initial state probabilities
``feat_mean``        (D,)                   feature normalisation: x' = (x - mean) / std
``feat_std``         (D,)
===================  =====================  ==============================================

N figures, S = max states, M = max mixtures, D feature dimension. A model with fewer states
or mixtures is padded: padded states have -inf start and transition probabilities (they are
never reached) and padded mixtures have -inf log weight.

The log-likelihood of a bar is the forward algorithm (the total probability over all state
paths, as hmmlearn's ``score``), computed with per-step rescaling in the log domain so no
underflow occurs however small the emission densities are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from learn2dance.realtime.errors import ParameterError

_LOG_2PI = float(np.log(2.0 * np.pi))
#: the fast forward pass rescales the forward variables every this many frames; if they
#: underflow in between, the bar is recomputed in the log domain, so this setting trades
#: speed only, never accuracy
_RENORM = 4
ARRAY_NAMES = (
    "means",
    "covars",
    "log_weights",
    "log_transmat",
    "log_startprob",
    "feat_mean",
    "feat_std",
)


@dataclass
class MeasureScorer:
    """Vectorised log-likelihood of bars under N left-to-right diag-GMM HMMs."""

    means: np.ndarray
    covars: np.ndarray
    log_weights: np.ndarray
    log_transmat: np.ndarray
    log_startprob: np.ndarray
    feat_mean: np.ndarray
    feat_std: np.ndarray

    def __post_init__(self) -> None:
        if self.means.ndim != 4:
            raise ParameterError(
                f"measure model array 'means' must have 4 dimensions (N, S, M, D), got shape "
                f"{self.means.shape}"
            )
        n, s, m, d = self.means.shape
        shapes = {
            "covars": (n, s, m, d),
            "log_weights": (n, s, m),
            "log_transmat": (n, s, s),
            "log_startprob": (n, s),
            "feat_mean": (d,),
            "feat_std": (d,),
        }
        for k, shp in shapes.items():
            if getattr(self, k).shape != shp:
                raise ParameterError(
                    f"measure model array {k!r} must have shape {shp}, got {getattr(self, k).shape}"
                )
        if not np.all(self.covars > 0) or not np.all(np.isfinite(self.covars)):
            raise ParameterError("measure model covars must be finite and > 0")
        if not np.all(self.feat_std > 0):
            raise ParameterError("measure model feat_std must be > 0")
        for k in ("means", "feat_mean"):
            if not np.all(np.isfinite(getattr(self, k))):
                raise ParameterError(f"measure model array {k!r} contains NaN or inf")
        # precomputed terms of the Gaussian log density (quadratic expansion)
        # components ordered (M, N, S): each mixture's block is contiguous, so the
        # log-sum over mixtures is a few elementwise operations on (T, N*S) slices
        k = n * s * m
        cov = np.moveaxis(self.covars, 2, 0).reshape(k, d)
        mu = np.moveaxis(self.means, 2, 0).reshape(k, d)
        prec = 1.0 / cov
        self._w = np.ascontiguousarray(np.vstack([prec.T, -2.0 * (mu * prec).T]))  # (2D, K)
        const = -0.5 * (d * _LOG_2PI + np.log(cov).sum(1) + (mu * mu * prec).sum(1))
        with np.errstate(invalid="ignore"):
            self._const = const + np.moveaxis(self.log_weights, 2, 0).reshape(k)  # (K,)
        self._trans = np.exp(self.log_transmat)  # (N, S, S)
        self._shape = (n, s, m)
        self._kernel_args: tuple[np.ndarray, ...] | None = None  # raw_frame_log_emissions

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> MeasureScorer:
        missing = [k for k in ARRAY_NAMES if k not in arrays]
        if missing:
            raise ParameterError(f"measure model arrays lack {missing}")
        return cls(**{k: np.asarray(arrays[k], dtype=np.float64) for k in ARRAY_NAMES})

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in ARRAY_NAMES}

    @property
    def n_models(self) -> int:
        return int(self.means.shape[0])

    @property
    def n_features(self) -> int:
        return int(self.means.shape[3])

    # ------------------------------------------------------------------ scoring
    def frame_log_emissions(self, x: np.ndarray) -> np.ndarray:
        """Per-frame, per-state log emission densities of normalised frames.

        x : (T, D) normalised features -> (T, N, S); -inf for padded states.
        """
        q = np.hstack([x * x, x]) @ self._w  # (T, K): sum_d (x^2 prec - 2 x mu prec)
        lp = self._const[None, :] - 0.5 * q
        n, s, m = self._shape
        t = x.shape[0]
        lp = lp.reshape(t, m, n * s)
        if m == 1:
            return lp[:, 0].reshape(t, n, s)
        with np.errstate(invalid="ignore", divide="ignore"):
            mx = lp[:, 0].copy()
            for j in range(1, m):
                np.maximum(mx, lp[:, j], out=mx)
            fin = np.where(np.isfinite(mx), mx, 0.0)
            acc = np.exp(lp[:, 0] - fin)
            for j in range(1, m):
                acc += np.exp(lp[:, j] - fin)
            out = fin + np.log(acc)
        return out.reshape(t, n, s)

    def raw_frame_log_emissions(self, feats: np.ndarray) -> np.ndarray:
        """:meth:`frame_log_emissions` of raw features (T, D), normalised here, in one
        compiled call (:func:`~.feature_kernels.frame_emissions`; the live path's few
        frames per block). The kernels' module is imported at the first call."""
        from learn2dance.realtime.choreography.feature_kernels import frame_emissions

        f = np.ascontiguousarray(feats, dtype=np.float64)
        if f.ndim != 2 or f.shape[1] != self.n_features:
            raise ParameterError(f"bar features must be (frames, {self.n_features}), got {f.shape}")
        n, s, m = self._shape
        out = np.empty((f.shape[0], n, s))
        if self._kernel_args is None:
            self._kernel_args = (
                np.ascontiguousarray(self.feat_mean, dtype=np.float64),
                np.ascontiguousarray(self.feat_std, dtype=np.float64),
                np.ascontiguousarray(self._w, dtype=np.float64),
                np.ascontiguousarray(self._const, dtype=np.float64),
                np.empty(f.shape[1]),
                np.empty(n * s * m),
            )
        frame_emissions(f, *self._kernel_args, out)
        return out

    def normalise(self, feats: np.ndarray) -> np.ndarray:
        f = np.asarray(feats, dtype=np.float64)
        if f.ndim != 2 or f.shape[1] != self.n_features:
            raise ParameterError(f"bar features must be (frames, {self.n_features}), got {f.shape}")
        return (f - self.feat_mean) / self.feat_std

    def score_bar(self, feats: np.ndarray) -> np.ndarray:
        """log P(F | h_j) for one bar. feats: (frames, D) raw CSCC -> (N,) float64."""
        return self.score_bars([feats])[0]

    def score_bars(self, bars: list[np.ndarray], chunk: int = 256) -> np.ndarray:
        """log P(F^{m_t} | h_j^m) for T bars -> (T, N). Bars may differ in length."""
        if len(bars) == 0:
            return np.zeros((0, self.n_models))
        out = np.empty((len(bars), self.n_models))
        for c0 in range(0, len(bars), chunk):
            out[c0 : c0 + chunk] = self._score_chunk(bars[c0 : c0 + chunk])
        return out

    def _score_chunk(self, bars: list[np.ndarray]) -> np.ndarray:
        """Fast forward pass: emissions rescaled per (frame, model) by their maximum over
        states, then a scaled linear-domain recursion. Where that underflows (a model whose
        reachable states all lie > ~700 nats below its best state), the affected bars are
        recomputed with :meth:`_score_chunk_log`; the results agree to float rounding."""
        xs = [self.normalise(b) for b in bars]
        lens = np.array([x.shape[0] for x in xs])
        if np.any(lens == 0):
            raise ParameterError("a bar has no feature frames")
        order = np.argsort(-lens, kind="stable")  # longest first: active bars are a prefix
        xs_o = [xs[i] for i in order]
        lens_o = lens[order]
        emis = self.frame_log_emissions(np.concatenate(xs_o, axis=0))  # (sumT, N, S)
        offs = np.concatenate([[0], np.cumsum(lens_o)])
        nb = len(xs_o)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
            mx = emis.max(axis=2)  # (sumT, N)
            ok = np.isfinite(mx)
            mx = np.where(ok, mx, 0.0)
            e = np.exp(emis - mx[..., None])  # (sumT, N, S) in [0, 1]
            ll = np.add.reduceat(mx, offs[:-1], axis=0)  # (nb, N)
            a = np.exp(self.log_startprob)[None] * e[offs[:-1]]
            c = a.sum(axis=2)
            logc = np.log(c)
            a /= c[..., None]
            t_max = int(lens_o[0])
            ks = np.searchsorted(-lens_o, -np.arange(t_max), side="left").tolist()  # len > t
            starts = offs[:-1]
            trans = self._trans
            for t in range(1, t_max):
                k = ks[t]
                if k == nb:
                    a = np.matmul(a[:, :, None, :], trans)[:, :, 0, :] * e[starts + t]
                else:
                    a[:k] = np.matmul(a[:k, :, None, :], trans)[:, :, 0, :] * e[starts[:k] + t]
                if t % _RENORM == 0:  # rescale every few steps (values stay far from 0)
                    c = a[:k].sum(axis=2)
                    logc[:k] += np.log(c)
                    a[:k] /= c[..., None]
            logc += np.log(a.sum(axis=2))
            ll += logc
        bad = ~np.isfinite(ll).all(axis=1)
        if np.any(bad):
            ll[bad] = self._forward_log([xs_o[i] for i in np.nonzero(bad)[0]])
        out = np.empty_like(ll)
        out[order] = ll
        out[~np.isfinite(out)] = -np.inf
        return out

    def _score_chunk_log(self, bars: list[np.ndarray]) -> np.ndarray:
        """Reference forward pass entirely in the log domain (slower, never underflows)."""
        return self._forward_log([self.normalise(b) for b in bars])

    def _forward_log(self, xs: list[np.ndarray]) -> np.ndarray:
        lens = np.array([x.shape[0] for x in xs])
        if np.any(lens == 0):
            raise ParameterError("a bar has no feature frames")
        emis = self.frame_log_emissions(np.concatenate(xs, axis=0))  # (sumT, N, S)
        offs = np.concatenate([[0], np.cumsum(lens)])
        nb = len(xs)
        n, s, _ = self._shape
        t_max = int(lens.max())
        # gather per step: frame index of bar b at step t (clipped), mask of active bars
        ll = np.zeros((nb, n))
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            la = self.log_startprob[None] + emis[offs[:-1]]  # (nb, N, S)
            mx = la.max(axis=2)
            ll += mx
            a = np.exp(la - mx[..., None])
            for t in range(1, t_max):
                act = lens > t
                if not act.all():
                    idx = np.nonzero(act)[0]
                    a_act = a[idx]
                    e = emis[offs[idx] + t]
                else:
                    idx = None
                    a_act = a
                    e = emis[offs[:-1] + t]
                p = np.matmul(a_act[:, :, None, :], self._trans)[:, :, 0, :]
                la = np.log(p) + e
                mx = la.max(axis=2)
                a_new = np.exp(la - mx[..., None])
                if idx is None:
                    a = a_new
                    ll += mx
                else:
                    a[idx] = a_new
                    ll[idx] += mx
            ll += np.log(a.sum(axis=2))
        ll[~np.isfinite(ll)] = -np.inf
        return ll
