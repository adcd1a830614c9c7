"""The streaming bar features' per-frame arithmetic, compiled with numba: the CSCC static
frame from audio (the window, then, after the FFT, the semitone filterbank, the log and
the DCT), the Δ / Δ² regression and the measure models' per-frame log-emissions
(:class:`~.streaming_features.StreamingBarScorer`).

At a few frames per block the cost of the numpy formulas of
:mod:`~learn2dance.realtime.choreography.cscc` and
:meth:`~learn2dance.realtime.choreography.scoring.MeasureScorer.frame_log_emissions` was
their call overhead and the dense products with mostly-zero filter weights, not the
arithmetic. These are the same formulas (the filterbank over its nonzero bins only, the
DCT as a product with its basis); sums may round differently, so the features agree with
the training code to float rounding, which ``tests/realtime/engine/test_feature_kernels.py``
checks against those functions.

Every function has an explicit signature: it is compiled when this module is imported
(never in the audio callback; cached on disk as :mod:`~learn2dance.realtime.beats.kernels`
explains)."""

from __future__ import annotations

import math

import numpy as np

from learn2dance.realtime.beats.kernels import _jit

__all__ = [
    "dct_basis",
    "deltas",
    "frame_emissions",
    "static_from_spectrum",
    "window_frames",
]


def dct_basis(n_in: int, n_out: int) -> np.ndarray:
    """The orthonormal DCT-II as a matrix (n_in, n_out): ``x @ basis`` equals
    ``scipy.fft.dct(x, type=2, norm="ortho")[..., :n_out]`` to rounding."""
    from scipy.fft import dct

    return np.ascontiguousarray(dct(np.eye(n_in), type=2, norm="ortho", axis=1)[:, :n_out])


@_jit("void(f8[::1], i8[::1], f8[::1], f8[:, ::1])")
def window_frames(seg, starts, window, frames):  # pragma: no cover (compiled)
    """``frames[i, :len(window)] = seg[starts[i] + j] * window[j]`` (zero where
    ``starts[i] + j`` lies outside ``seg``); the rest of each row is left as it is (the
    zero padding of the FFT)."""
    n, w = seg.shape[0], window.shape[0]
    for i in range(starts.shape[0]):
        s = starts[i]
        for j in range(w):
            k = s + j
            frames[i, j] = seg[k] * window[j] if 0 <= k < n else 0.0


@_jit("void(c16[:, ::1], i8, i8[::1], i8[::1], f8[:, ::1], f8, f8[:, ::1], f8[:, ::1], f8[::1])")
def static_from_spectrum(spec, b0, lo, hi, weights, eps, basis, out, power):  # pragma: no cover
    """CSCC static frames from their spectra ``spec`` (k, n_fft // 2 + 1): the power of
    bins ``b0 + b``, each filter ``f``'s sum over its bins ``lo[f]:hi[f]`` weighted by
    ``weights[f, b]`` (filters, bins), ``log(energy + eps)``, times the DCT ``basis``
    (filters, n_out) into ``out`` (k, n_out). ``power``: scratch of ``weights.shape[1]``
    floats."""
    n_f, n_bins = weights.shape
    n_out = basis.shape[1]
    for i in range(spec.shape[0]):
        for b in range(n_bins):
            z = spec[i, b0 + b]
            power[b] = z.real * z.real + z.imag * z.imag
        for c in range(n_out):
            out[i, c] = 0.0
        for f in range(n_f):
            acc = 0.0
            for b in range(lo[f], hi[f]):
                acc += power[b] * weights[f, b]
            le = math.log(acc + eps)
            for c in range(n_out):
                out[i, c] += le * basis[f, c]


@_jit("void(f8[:, ::1], i8, f8[:, ::1], f8[:, ::1])")
def deltas(c, width, d1, out):  # pragma: no cover (compiled)
    """``out = [c, Δc, Δ²c]`` (n, 3 D) of the static frames ``c`` (n, D): the regression
    formula of :func:`~learn2dance.realtime.choreography.cscc.delta` (edges replicated),
    applied twice; ``d1`` (n, D) scratch."""
    n, dim = c.shape
    norm = 0.0
    for r in range(1, width + 1):
        norm += r * r
    norm *= 2.0
    for t in range(n):
        for d in range(dim):
            out[t, d] = c[t, d]
            acc = 0.0
            for r in range(1, width + 1):
                acc += r * (c[min(t + r, n - 1), d] - c[max(t - r, 0), d])
            d1[t, d] = acc / norm
            out[t, dim + d] = d1[t, d]
    for t in range(n):
        for d in range(dim):
            acc = 0.0
            for r in range(1, width + 1):
                acc += r * (d1[min(t + r, n - 1), d] - d1[max(t - r, 0), d])
            out[t, 2 * dim + d] = acc / norm


@_jit("void(f8[:, ::1], f8[::1], f8[::1], f8[:, ::1], f8[::1], f8[::1], f8[::1], f8[:, :, ::1])")
def frame_emissions(feats, mean, std, w, const, x, lp, out):  # pragma: no cover (compiled)
    """Per-frame, per-state log emission densities of raw features ``feats`` (T, D) into
    ``out`` (T, N, S): the features normalised by ``mean`` / ``std``; component ``k`` of
    mixture ``j`` (``k = j N S + unit``) scores ``const[k] - 0.5 sum_d (x_d^2 w[d, k] +
    x_d w[D + d, k])``; the mixtures are combined by log-sum-exp (all -inf stays -inf,
    NaN stays NaN). ``x`` (D,) and ``lp`` (K,) are scratch."""
    n_t, dim = feats.shape
    n_s = out.shape[2]
    n_u = out.shape[1] * n_s
    n_k = lp.shape[0]
    n_mix = n_k // n_u
    for t in range(n_t):
        for d in range(dim):
            x[d] = (feats[t, d] - mean[d]) / std[d]
        for k in range(n_k):
            lp[k] = 0.0
        for d in range(dim):  # the products row by row (contiguous in k)
            x2 = x[d] * x[d]
            for k in range(n_k):
                lp[k] += x2 * w[d, k] + x[d] * w[dim + d, k]
        for k in range(n_k):
            lp[k] = const[k] - 0.5 * lp[k]
        for u in range(n_u):
            mx = lp[u]
            for j in range(1, n_mix):
                v = lp[j * n_u + u]
                if math.isnan(mx) or math.isnan(v):
                    mx = np.nan
                elif v > mx:
                    mx = v
            if n_mix == 1 or math.isnan(mx):
                out[t, u // n_s, u % n_s] = mx
                continue
            fin = mx if math.isfinite(mx) else 0.0
            acc = 0.0
            for j in range(n_mix):
                acc += math.exp(lp[j * n_u + u] - fin)
            out[t, u // n_s, u % n_s] = fin + math.log(acc) if acc > 0.0 else -np.inf
