"""The live beat tracker's per-frame arithmetic, compiled with numba (``@njit``).

At about 100 frames per second the tracker's cost was the Python / numpy call overhead of
many small array operations per frame, not the arithmetic. Each function here does one
stage of a frame in one call: the windowing of the ring buffer, the onset front end's
features from a spectrum, the network front end's log-mel features, one GRU layer, the
downbeat evidence's network frame (those features and the GRU step in one call), the beat
activation MLP and one step of the beat filter. The arithmetic is that of the plain
numpy formulas they replace (the same operations in the same order per element; sums and
products over an axis may round differently), checked in
``tests/realtime/beats/test_kernels.py``.

Every function has an explicit signature, so it is compiled when this module is imported
(never in the audio callback) and a call with other argument types raises ``TypeError``
instead of compiling. The machine code is cached next to this file (``__pycache__``) or,
where that folder is read-only, in numba's user cache (``NUMBA_CACHE_DIR``); with no
writable cache at all it is compiled at every import.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "MODE_EVIDENCE",
    "MODE_FORGET",
    "MODE_PREDICT",
    "beat_confidence",
    "beat_filter_step",
    "autocorrelation",
    "comb_loglik_into",
    "comb_score",
    "comb_weights",
    "downbeat_frame",
    "gru_layer",
    "logmel_features",
    "mlp_activation",
    "network_step",
    "onset_features",
    "reblock",
    "row_ranges",
    "window_frame",
]

#: beat filter step modes: observation update / prediction only / prediction and the
#: progressive forgetting of the phase in long silence
MODE_EVIDENCE, MODE_PREDICT, MODE_FORGET = 0, 1, 2


def _jit(signature: str, **kw):
    """``numba.njit(signature, cache=True)``, without the cache where no cache folder is
    writable (numba raises RuntimeError at decoration then)."""

    def wrap(fn):
        try:
            return numba.njit(signature, cache=True, **kw)(fn)
        except RuntimeError:  # pragma: no cover - read-only package and no user cache
            return numba.njit(signature, cache=False, **kw)(fn)

    return wrap


def row_ranges(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row of ``w`` (rows, cols): the first and one past the last nonzero column
    (``lo == hi`` for an all-zero row), so a product with ``w`` can skip the zeros."""
    nz = np.asarray(w) != 0
    any_nz = nz.any(axis=1)
    lo = np.where(any_nz, nz.argmax(axis=1), 0).astype(np.int64)
    hi = np.where(any_nz, nz.shape[1] - nz[:, ::-1].argmax(axis=1), 0).astype(np.int64)
    return lo, hi


@_jit("f8(f4[::1], i8, f4[::1], f4[::1])")
def window_frame(ring, w, window, frame):  # pragma: no cover (compiled)
    """``frame`` = the ring's samples oldest first (the oldest sits at write index ``w``)
    times ``window``; returns the frame's energy (sum of squares)."""
    n = ring.shape[0]
    e = 0.0
    for i in range(n - w):
        v = ring[w + i] * window[i]
        frame[i] = v
        e += v * v
    for i in range(w):
        v = ring[i] * window[n - w + i]
        frame[n - w + i] = v
        e += v * v
    return e


@_jit("UniTuple(i8, 4)(f4[::1], i8, f4[::1], i8, i8, i8, f4[::1], f4[:, ::1], f8[::1])")
def reblock(x, i, ring, w, fill, hop, window, frames, energy):  # pragma: no cover (compiled)
    """Re-blocking into a fixed hop: samples ``x[i:]`` go into the ring buffer (write
    index ``w``, ``fill`` samples since the last frame), non-finite ones as 0, all clipped
    to [-1, 1]; every ``hop`` samples the window
    (:func:`window_frame`) goes into the next row of ``frames`` and its energy into
    ``energy``. Stops when ``x`` is used up or ``frames`` is full; returns
    ``(frames written, i, w, fill)``."""
    n, k = ring.shape[0], 0
    while i < x.shape[0] and k < frames.shape[0]:
        v = x[i]
        if not math.isfinite(v):
            v = np.float32(0.0)
        ring[w] = min(max(v, np.float32(-1.0)), np.float32(1.0))
        i += 1
        w = w + 1 if w + 1 < n else 0
        fill += 1
        if fill == hop:
            fill = 0
            energy[k] = window_frame(ring, w, window, frames[k])
            k += 1
    return k, i, w, fill


@_jit("f4(f4[:, ::1], i8[::1], i8[::1], i8, f4[::1])", fastmath=True)
def _row_dot(w, lo, hi, b, x):  # pragma: no cover (compiled)
    """Row ``b`` of ``w`` times ``x``, over the nonzero columns ``lo[b]:hi[b]``."""
    m = np.float32(0.0)
    for k in range(lo[b], hi[b]):
        m += w[b, k] * x[k]
    return m


@_jit(
    "UniTuple(f8, 2)(c8[::1], f4[::1], f4[:, ::1], i8[::1], i8[::1], f4[::1], f4[::1], "
    "i8, i8, f4[:, ::1], i8, f4[::1])",
    fastmath=True,
)
def onset_features(
    spec, mag, fb, lo, hi, prev, diff, bass_lo, bass_hi, cm_t, c0, chroma
):  # pragma: no cover (compiled)
    """The onset front end's frame from its spectrum ``spec``: ``mag`` = ``|spec|``;
    per mel band (filterbank ``fb``, nonzero columns ``lo:hi``) the log level
    ``log1p(1e4 mel)``, its half-wave-rectified rise over ``prev`` into ``diff`` (and the
    level into ``prev``); ``chroma`` = ``mag[c0:c0 + n] @ cm_t``. Returns ``(odf, bass)``:
    the mean of ``diff`` and ``log1p(1e8 sum(mag[bass_lo:bass_hi] ** 2))``."""
    for k in range(mag.shape[0]):
        re, im = spec[k].real, spec[k].imag
        mag[k] = math.sqrt(re * re + im * im)
    nb = fb.shape[0]
    total = 0.0
    for b in range(nb):
        lg = np.float32(math.log1p(_row_dot(fb, lo, hi, b, mag) * np.float32(1.0e4)))
        d = lg - prev[b]
        if d < 0.0:
            d = np.float32(0.0)
        diff[b] = d
        total += d
        prev[b] = lg
    e = np.float32(0.0)
    for k in range(bass_lo, bass_hi):
        e += mag[k] * mag[k]
    chroma[:] = 0.0
    for k in range(cm_t.shape[0]):
        v = mag[c0 + k]
        for c in range(cm_t.shape[1]):
            chroma[c] += cm_t[k, c] * v
    return total / nb, math.log1p(1.0e8 * e)


@_jit("void(f4[::1], f4[:, ::1], i8[::1], i8[::1], f4[::1], f4[::1])", fastmath=True)
def logmel_features(mag, fb, lo, hi, prev, feat):  # pragma: no cover (compiled)
    """The beat network's input frame: ``log1p(1000 mel)`` per band of ``fb`` into
    ``feat[:n]``, its half-wave-rectified rise over ``prev`` into ``feat[n:]`` (and the
    bands into ``prev``)."""
    nb = fb.shape[0]
    for b in range(nb):
        v = np.float32(math.log1p(_row_dot(fb, lo, hi, b, mag) * np.float32(1000.0)))
        feat[b] = v
        d = v - prev[b]
        feat[nb + b] = d if d > 0.0 else np.float32(0.0)
        prev[b] = v


@_jit(
    "void(f4[::1], f4[:, ::1], f4[:, ::1], f4[::1], f4[::1], f4[::1], f4[::1], f4[::1])",
    fastmath=True,
)
def gru_layer(x, w_ih, w_hh, b_ih, b_hh, h, gi, gh):  # pragma: no cover (compiled)
    """One step of a GRU layer (PyTorch's equations, gate order r, z, n), state ``h``
    updated in place: ``gi = W_ih x + b_ih``, ``gh = W_hh h + b_hh``,
    ``r, z = sigmoid(gi + gh)``, ``n = tanh(gi_n + r gh_n)``, ``h' = n + z (h - n)``;
    ``gi`` and ``gh`` (3H,) are scratch."""
    H = h.shape[0]
    for j in range(3 * H):
        s = np.float32(0.0)
        for i in range(x.shape[0]):
            s += w_ih[j, i] * x[i]
        gi[j] = s + b_ih[j]
        s = np.float32(0.0)
        for i in range(H):
            s += w_hh[j, i] * h[i]
        gh[j] = s + b_hh[j]
    for j in range(H):
        r = np.float32(1.0 / (1.0 + math.exp(-(gi[j] + gh[j]))))
        z = np.float32(1.0 / (1.0 + math.exp(-(gi[H + j] + gh[H + j]))))
        n = np.float32(math.tanh(gi[2 * H + j] + r * gh[2 * H + j]))
        h[j] = n + (h[j] - n) * z


@_jit(
    "void(f4[::1], f4[::1], f4[::1], f4[::1], i8[:, ::1], f4[::1], f4[::1], f4[:, ::1], "
    "f4[::1], f8[::1])",
    fastmath=True,
)
def network_step(
    features, mean, inv_std, weights, layout, state, scratch, out_w, out_b, probs
):  # pragma: no cover (compiled)
    """One frame of the beat network (``network.BeatNetwork``): ``x = (features - mean)
    * inv_std`` through the GRU layers (:func:`gru_layer`; layer l's input size, hidden
    size, the offsets of its ``W_ih``, ``W_hh``, ``b_ih``, ``b_hh`` in ``weights`` and of
    its state in ``state`` are ``layout[l]``), then ``probs = softmax(out_w h + out_b)``.
    ``scratch`` holds the input, the gates and the logits."""
    n0 = features.shape[0]
    x = scratch[:n0]
    for i in range(n0):
        x[i] = (features[i] - mean[i]) * inv_std[i]
    for row in range(layout.shape[0]):
        n_in, H, o_ih, o_hh, o_bi, o_bh, o_h = layout[row]
        w_ih = weights[o_ih : o_ih + 3 * H * n_in].reshape((3 * H, n_in))
        w_hh = weights[o_hh : o_hh + 3 * H * H].reshape((3 * H, H))
        h = state[o_h : o_h + H]
        gi = scratch[n0 : n0 + 3 * H]
        gh = scratch[n0 + 3 * H : n0 + 6 * H]
        gru_layer(
            x, w_ih, w_hh, weights[o_bi : o_bi + 3 * H], weights[o_bh : o_bh + 3 * H], h, gi, gh
        )
        x = h
    nc = out_w.shape[0]
    logits = scratch[scratch.shape[0] - nc :]
    for c in range(nc):
        s = np.float32(0.0)
        for i in range(x.shape[0]):
            s += out_w[c, i] * x[i]
        logits[c] = s + out_b[c]
    zmax = logits.max()
    tot = np.float32(0.0)
    for c in range(nc):
        e = np.float32(math.exp(logits[c] - zmax))
        probs[c] = e
        tot += e
    for c in range(nc):
        probs[c] = np.float32(probs[c]) / tot


@_jit(
    "void(f4[::1], f4[:, ::1], i8[::1], i8[::1], f4[::1], f4[::1], f4[::1], f4[::1], f4[::1], "
    "i8[:, ::1], f4[::1], f4[::1], f4[:, ::1], f4[::1], f8[::1], f8[::1], f8[::1], i8, b1)",
    fastmath=True,
)
def downbeat_frame(
    mag,
    fb,
    lo,
    hi,
    prev,
    feat,
    mean,
    inv_std,
    weights,
    layout,
    state,
    scratch,
    out_w,
    out_b,
    probs,
    pd,
    pb,
    slot,
    quiet,
):  # pragma: no cover (compiled)
    """One frame of the network's downbeat evidence (``downbeat_net.NetworkDownbeats``):
    :func:`logmel_features` of ``mag`` into ``feat``, :func:`network_step` on them (state
    kept, probabilities into ``probs``), then ``pd[slot], pb[slot] = p(downbeat),
    p(beat)``, both 0 in a ``quiet`` frame. One call instead of two and the glue."""
    logmel_features(mag, fb, lo, hi, prev, feat)
    network_step(feat, mean, inv_std, weights, layout, state, scratch, out_w, out_b, probs)
    pd[slot] = 0.0 if quiet else probs[2]
    pb[slot] = 0.0 if quiet else probs[1]


@_jit(
    "f8(f4[::1], f8, f8[::1], i8, i8, i8, f8[:, ::1], f8[::1], f8[::1], f8, f8, f8, f8[::1])",
    fastmath=True,
)
def mlp_activation(
    diff48, level, ring, p, ctx, group, w1, b1, w2, b2, calib_k, calib_b, h
):  # pragma: no cover (compiled)
    """The learned beat activation of one frame (``activation.LearnedActivation``): the
    flux bands averaged in groups of ``group``, divided by ``level``, ``log1p``; written
    at ring slots ``p`` and ``p + ctx`` (the newest-first window is slots ``p`` ..
    ``p + ctx - 1``); ``h = tanh(window @ w1 + b1)``, ``z = calib_k (h . w2 + b2) +
    calib_b``; returns ``sigmoid(z)`` clipped to [0.01, 0.99] (0.01 for z <= -50)."""
    n = diff48.shape[0] // group
    inv_g = 1.0 / group
    inv_l = 1.0 / max(level, 1e-6)
    for k in range(n):
        s = 0.0
        for j in range(group):
            s += diff48[k * group + j] * inv_g
        v = math.log1p(s * inv_l)
        ring[p * n + k] = v
        ring[(p + ctx) * n + k] = v
    h[:] = 0.0
    for i in range(ctx * n):
        v = ring[p * n + i]
        for j in range(h.shape[0]):
            h[j] += v * w1[i, j]
    z = 0.0
    for j in range(h.shape[0]):
        z += math.tanh(h[j] + b1[j]) * w2[j]
    z = calib_k * (z + b2) + calib_b
    a = 1.0 / (1.0 + math.exp(-z)) if z > -50.0 else 0.0
    return 0.01 if a < 0.01 else (0.99 if a > 0.99 else a)


@_jit("f8(f8[::1])", fastmath=True)
def _sum(x):  # pragma: no cover (compiled)
    """Sum in any order (vectorised)."""
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i]
    return s


@_jit("void(f8[::1], f8[::1], i8[::1], i8[::1], f8[:, ::1], f8[::1], f8[::1], f8[::1], f8)")
def _predict(fwd, new, first, last, trans, tn, prior, comb_w, c):  # pragma: no cover
    """``new[s] = fwd[s - 1]``, then ``new[first] = fwd[last] @ trans`` (the first state
    of each tempo), each times ``prior[s] * comb_w[s] * c`` (in that order)."""
    K = first.shape[0]
    tn[:] = 0.0
    for i in range(K):
        v = fwd[last[i]]
        for j in range(K):
            tn[j] += v * trans[i, j]
    for s in range(1, new.shape[0]):
        new[s] = fwd[s - 1] * prior[s] * comb_w[s] * c
    for k in range(K):
        a = first[k]
        new[a] = tn[k] * prior[a] * comb_w[a] * c


@_jit("void(f8[::1], i8[::1], i8[::1], f8)")
def _forget(new, first, intervals, r):  # pragma: no cover (compiled)
    """Each state keeps ``1 - r`` of its mass; its tempo's mean mass times ``r`` is added
    (the phase is forgotten at rate ``r``, the tempo kept)."""
    for k in range(first.shape[0]):
        a, tau = first[k], intervals[k]
        tot = 0.0
        for s in range(a, a + tau):
            tot += new[s]
        add = tot / tau * r
        for s in range(a, a + tau):
            new[s] = new[s] * (1.0 - r) + add


@_jit("i8(f8[::1], f8, f8)")
def _normalise_argmax(x, scale, floor):  # pragma: no cover (compiled)
    """``x = x * scale + floor``; returns the index of the first maximum."""
    m0 = m1 = m2 = m3 = -np.inf  # four running maxima (exact in any order)
    n4 = x.shape[0] - x.shape[0] % 4
    for s in range(0, n4, 4):
        v0, v1 = x[s] * scale + floor, x[s + 1] * scale + floor
        v2, v3 = x[s + 2] * scale + floor, x[s + 3] * scale + floor
        x[s], x[s + 1], x[s + 2], x[s + 3] = v0, v1, v2, v3
        m0, m1, m2, m3 = max(m0, v0), max(m1, v1), max(m2, v2), max(m3, v3)
    for s in range(n4, x.shape[0]):
        x[s] = x[s] * scale + floor
        m0 = max(m0, x[s])
    m = max(max(m0, m1), max(m2, m3))
    for s in range(x.shape[0]):
        if x[s] == m:
            return s
    return 0


@_jit(
    "i8(f8[::1], f8[::1], i8, f8, i8[::1], i8[::1], f8[:, ::1], f8[::1], f8[::1], "
    "f8[::1], i8[::1], f8, i8[::1], f8[::1], f8)"
)
def beat_filter_step(
    fwd, new, mode, act, first, last, trans, prior, comb_w, tn, beat_idx, lam, intervals, init, mix
):  # pragma: no cover (compiled)
    """One step of the beat filter (``tracker.BeatTracker``) from ``fwd`` into ``new``;
    returns the most probable state (the first of equal ones).

    Prediction: the phase advances one state (``new[s] = fwd[s - 1]``), the tempo changes
    at beat boundaries (``new[first] = fwd[last] @ trans``), times ``prior`` and ``comb_w``. Then by ``mode``: with
    :data:`MODE_EVIDENCE` the observation (every state times ``(1 - act) / (lam - 1)``,
    the ``beat_idx`` states times ``act`` over that); :data:`MODE_PREDICT` none;
    :data:`MODE_FORGET` none and the phase forgotten at a rate ``act`` (each state keeps
    ``1 - act`` of its mass, and ``act`` times the mean mass of its tempo, whose states are
    ``first[k]`` .. ``first[k] + intervals[k] - 1``, is added). Then normalised to
    ``1 - mix`` plus ``mix`` spread evenly (back to ``init`` if the mass is not positive
    and finite).
    """
    if mode == MODE_EVIDENCE:
        nb = (1.0 - act) / (lam - 1.0)
        _predict(fwd, new, first, last, trans, tn, prior, comb_w, nb)
        ab = act / nb
        for s in beat_idx:
            new[s] *= ab
    else:
        _predict(fwd, new, first, last, trans, tn, prior, comb_w, 1.0)
    if mode == MODE_FORGET:
        _forget(new, first, intervals, act)
    tot = _sum(new)
    if not (tot > 0.0 and math.isfinite(tot)):
        new[:] = init
        tot = 1.0
    return _normalise_argmax(new, (1.0 - mix) / tot, mix / new.shape[0])


@_jit("UniTuple(f8, 2)(f8[::1], f8[::1], f8[::1], i8, f8)")
def beat_confidence(p, frac_of, tau_of, best, fps):  # pragma: no cover (compiled)
    """``(mass, bpm)``: the probability mass of the states within 0.08 of state ``best``'s
    phase fraction (circularly) and within 8% of its period, and their mean tempo
    ``60 fps / tau`` weighted by ``p`` (divided by ``max(mass, 1e-12)``)."""
    f0, t0 = frac_of[best], tau_of[best]
    mass, acc = 0.0, 0.0
    for s in range(p.shape[0]):
        d = abs(frac_of[s] - f0)
        d = min(d, 1.0 - d)
        if d < 0.08 and abs(tau_of[s] / t0 - 1.0) < 0.08:
            mass += p[s]
            acc += p[s] * (60.0 * fps / tau_of[s])
    return mass, acc / max(mass, 1e-12)


@_jit("void(f8[::1], i8, i8[::1], f8[::1])")
def comb_score(r, n, intervals, score):  # pragma: no cover (compiled)
    """The comb score per beat period (``tracker.comb_loglik``) from the autocorrelation
    ``r`` of ``n`` samples (lags 0 .. r.size - 1, ``r[0] > 0``; the lags up to 4 periods
    + 1 are read): ``u[l] = r[l] / r[0] / max(1 - l / n, 0.25)`` (normalised, unbiased),
    ``um[l] = max(u[l-1], u[l], u[l+1])``; the score of period ``tau`` is the mean of
    ``um[m tau]`` over m = 1..4 with ``m tau < n - 2``, weighted ``1 / m`` (0 without
    any)."""
    for k in range(intervals.shape[0]):
        num, wsum = 0.0, 0.0
        for m in range(1, 5):
            lag = m * intervals[k]
            if lag < n - 2:
                v = -np.inf
                for j in range(lag - 1, lag + 2):
                    v = max(v, r[j] / r[0] / max(1.0 - j / n, 0.25))
                num += v * (1.0 / m)
                wsum += 1.0 / m
        score[k] = num / max(wsum, 1e-9) if wsum > 0 else 0.0


@_jit("void(f8[::1], f8[::1])")
def autocorrelation(x, r):  # pragma: no cover (compiled)
    """``r[l] = sum_i x[i] x[i + l]`` for the lags ``l < r.size`` (``r.size <= x.size``)."""
    n = x.shape[0]
    r[:] = 0.0
    for i in range(n):
        v = x[i]
        for lag in range(min(r.shape[0], n - i)):
            r[lag] += v * x[i + lag]


@_jit("void(f8[::1], i8[::1], f8, f8[::1], f8[::1])")
def comb_loglik_into(x, intervals, scale, r, ll):  # pragma: no cover (compiled)
    """``tracker.comb_loglik`` of ``x`` (``x.size >= 8``, centred in place): into ``ll``
    ``scale * (score - max score)`` of :func:`comb_score` on the autocorrelation (the lags
    up to ``r.size - 1``, ``r`` scratch), all 0 when ``x`` has no energy."""
    n = x.shape[0]
    mean = 0.0
    for i in range(n):
        mean += x[i]
    mean /= n
    for i in range(n):
        x[i] -= mean
    rr = r[: min(n, r.shape[0])]
    autocorrelation(x, rr)
    if rr[0] <= 1e-12:
        ll[:] = 0.0
        return
    comb_score(rr, n, intervals, ll)
    top = ll.max()
    for k in range(ll.shape[0]):
        ll[k] = scale * (ll[k] - top)


@_jit("void(f8[::1], i8, i8, i8[::1], i8[::1], f8, f8[::1], f8[::1], f8[::1], f8[::1])")
def comb_weights(ring, k, n, first, intervals, scale, x, r, ll, comb_w):  # pragma: no cover
    """The comb tempo weights per state, ``exp(ll)`` of its tempo, from the last ``n``
    values of the activation ring ``ring`` (the oldest at index ``k``);
    :func:`comb_loglik_into` with ``x`` (``ring.size``), ``r`` and ``ll`` scratch."""
    L = ring.shape[0]
    xs = x[:n]
    for i in range(n):
        xs[i] = ring[(k + L - n + i) % L]
    comb_loglik_into(xs, intervals, scale, r, ll)
    for t in range(first.shape[0]):
        e = math.exp(ll[t])
        for s in range(first[t], first[t] + intervals[t]):
            comb_w[s] = e
