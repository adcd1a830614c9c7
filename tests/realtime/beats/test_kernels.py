"""The compiled per-frame kernels (``realtime/beats/kernels.py``) equal the plain numpy
formulas they replace, up to float round-off, on random inputs: the front ends' features,
the re-blocking, the beat network (and its downbeat frame), the activation MLP, the beat
filter step (all three modes and the reset of a dead filter), the autocorrelation, the
comb score and the beat confidence."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.fft import rfft

from learn2dance.realtime.beats import kernels as K
from learn2dance.realtime.beats.activation import LearnedActivation, default_path, features
from learn2dance.realtime.beats.frontend import (
    BeatStateSpace,
    OnsetFrontend,
    mel_filterbank,
    rfft_rows,
)
from learn2dance.realtime.beats.network import BeatNetwork
from learn2dance.realtime.beats.tracker import BeatTracker, comb_loglik
from tests.realtime.beats.test_neural import random_weights

RNG = np.random.default_rng(7)


def test_row_ranges_cover_every_nonzero():
    w = mel_filterbank(22050, 1024)
    lo, hi = K.row_ranges(w)
    cols = np.arange(w.shape[1])
    inside = (cols[None, :] >= lo[:, None]) & (cols[None, :] < hi[:, None])
    assert np.all(w[~inside] == 0) and np.all(hi > lo)


@pytest.mark.parametrize("sr", [22050, 44100])
def test_onset_features_equal_the_numpy_formula(sr):
    fe = OnsetFrontend(sr)
    spec = rfft(RNG.standard_normal(fe.n).astype(np.float32) * 0.1)
    prev = RNG.random(48).astype(np.float32)
    args = list(fe._onset_args)
    args[4] = prev.copy()
    odf, lb = K.onset_features(spec, *args)
    mag = np.abs(spec)
    lg = np.log1p(1e4 * (fe.fb.astype(np.float64) @ mag))
    d = np.maximum(lg - prev, 0.0)
    np.testing.assert_allclose(args[0], mag, rtol=1e-6)
    np.testing.assert_allclose(args[5], d, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(args[4], lg, rtol=1e-5)
    assert odf == pytest.approx(d.mean(), rel=1e-4)
    b = mag[fe.bass_lo : fe.bass_hi].astype(np.float64)
    assert lb == pytest.approx(np.log1p(1e8 * b @ b), rel=1e-5)
    np.testing.assert_allclose(args[10], fe.cm @ mag[fe.c0 : fe.c1], rtol=1e-5)


def test_logmel_features_equal_the_numpy_formula():
    fb = mel_filterbank(22050, 1024, 40, 30.0, 10000.0)
    lo, hi = K.row_ranges(fb)
    mag = RNG.random(513).astype(np.float32)
    prev = RNG.random(40).astype(np.float32)
    feat = np.zeros(80, np.float32)
    ref = np.log1p(1000.0 * (fb.astype(np.float64) @ mag))
    want_diff = np.maximum(ref - prev, 0.0)
    K.logmel_features(mag, fb, lo, hi, prev, feat)
    np.testing.assert_allclose(feat[:40], ref, rtol=1e-5)
    np.testing.assert_allclose(feat[40:], want_diff, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(prev, ref, rtol=1e-5)


@pytest.mark.parametrize("k, n", [(1, 1024), (3, 1024), (16, 2048), (2, 960)])
def test_rfft_rows_equal_scipy_rfft(k, n):
    """The front ends' FFT into their buffer gives scipy.fft.rfft's numbers exactly."""
    frames = RNG.standard_normal((k, n)).astype(np.float32)
    out = np.full((k, n // 2 + 1), np.nan, np.complex64)
    rfft_rows(frames, out)
    want = rfft(frames)
    assert out.dtype == want.dtype and np.array_equal(out, want)


def test_reblock_equals_a_plain_ring_buffer():
    n, hop = 64, 10
    win = RNG.random(n).astype(np.float32)
    x = RNG.standard_normal(257).astype(np.float32) * 2.0
    x[[5, 77]] = np.nan
    x[100] = np.inf
    ring = np.zeros(n, np.float32)
    frames = np.zeros((4, n), np.float32)
    energy = np.zeros(4)
    clean = np.clip(np.where(np.isfinite(x), x, 0.0), -1.0, 1.0).astype(np.float32)
    hist = np.zeros(n, np.float32)  # the last n samples, oldest first
    i, w, fill, t = 0, 0, 0, 0
    while i < x.size:
        k, i, w, fill = K.reblock(x, i, ring, w, fill, hop, win, frames, energy)
        for j in range(k):
            t += 1
            end = t * hop
            hist = np.concatenate([np.zeros(n, np.float32), clean])[end : end + n]
            np.testing.assert_allclose(frames[j], hist * win, rtol=1e-6)
            assert energy[j] == pytest.approx(float(np.sum((hist * win) ** 2.0)), rel=1e-5)
    assert t == x.size // hop and fill == x.size % hop


def _gru_numpy(net: BeatNetwork, F: np.ndarray) -> np.ndarray:
    """PyTorch's GRU equations, frame by frame, in float64."""
    hs = [np.zeros(w_hh.shape[1]) for _, w_hh, _, _ in net.layers]
    out = []
    for f in F:
        x = (f.astype(np.float64) - net.mean) * net.inv_std
        for i, (w_ih, w_hh, b_ih, b_hh) in enumerate(net.layers):
            H = w_hh.shape[1]
            gi, gh = w_ih @ x + b_ih, w_hh @ hs[i] + b_hh
            r = 1 / (1 + np.exp(-(gi[:H] + gh[:H])))
            z = 1 / (1 + np.exp(-(gi[H : 2 * H] + gh[H : 2 * H])))
            n = np.tanh(gi[2 * H :] + r * gh[2 * H :])
            hs[i] = (1 - z) * n + z * hs[i]
            x = hs[i]
        e = np.exp(net.out_w @ x + net.out_b)
        out.append(e / e.sum())
    return np.array(out)


@pytest.mark.parametrize("layers", [1, 2, 3])
def test_network_step_equals_the_gru_equations(layers):
    net = BeatNetwork(random_weights(3, hidden=12, layers=layers))
    F = RNG.random((40, 80)).astype(np.float32)
    np.testing.assert_allclose(net.run(F), _gru_numpy(net, F), rtol=1e-4, atol=1e-6)


def test_downbeat_frame_equals_the_logmel_and_gru_formulas():
    """The network's downbeat frame: log-mel features of each spectrum, the GRU step on
    them, ``p(downbeat)`` and ``p(beat)`` into the history slot (0 in a quiet frame)."""
    net = BeatNetwork(random_weights(5, hidden=12, layers=2))
    fb = mel_filterbank(22050, 1024, 40, 30.0, 10000.0)
    lo, hi = K.row_ranges(fb)
    prev, feat = np.zeros(40, np.float32), np.zeros(80, np.float32)
    pd, pb = np.full(8, -1.0), np.full(8, -1.0)
    mags = RNG.random((6, 513)).astype(np.float32)
    quiet = [False, False, True, False, False, False]
    ref_prev, F = np.zeros(40), []
    for mag in mags:
        m = np.log1p(1000.0 * (fb.astype(np.float64) @ mag))
        F.append(np.concatenate([m, np.maximum(m - ref_prev, 0.0)]))
        ref_prev = m
    want = _gru_numpy(net, np.asarray(F, np.float32))
    for t, (mag, q) in enumerate(zip(mags, quiet, strict=True)):
        K.downbeat_frame(mag, fb, lo, hi, prev, feat, *net.step_args, pd, pb, t, q)
        np.testing.assert_allclose(net.probs, want[t], rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(pd[:6], np.where(quiet, 0.0, want[:, 2]), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(pb[:6], np.where(quiet, 0.0, want[:, 1]), rtol=1e-4, atol=1e-6)
    assert (pd[6:] == -1.0).all() and (pb[6:] == -1.0).all()


def test_activation_step_equals_the_batch_formula():
    act = LearnedActivation.load(default_path(22050))
    d = RNG.random((50, 48)).astype(np.float32)
    lev = RNG.random(50) + 0.5
    live = [act(d[t], float(lev[t])) for t in range(50)]
    np.testing.assert_allclose(live, act.batch(features(d, lev, act.ctx)), rtol=1e-9)


def _filter_numpy(ss, fwd, comb, mode, act, init, mix):
    """The beat filter step as numpy array operations."""
    new = np.empty_like(fwd)
    new[1:] = fwd[:-1]
    new[ss.first] = fwd[ss.last] @ ss.trans
    new *= ss.frame_prior * comb
    if mode == K.MODE_EVIDENCE:
        nb = (1 - act) / (ss.obs_lambda - 1)
        new *= nb
        new[ss.beat_idx] *= act / nb
    if mode == K.MODE_FORGET:
        tm = np.add.reduceat(new, ss.first) / ss.intervals
        new = new * (1 - act) + act * tm[ss.tempo_of]
    s = new.sum()
    if not (s > 0 and np.isfinite(s)):
        new, s = init.copy(), 1.0
    return new * (1 - mix) / s + mix / new.size


@pytest.mark.parametrize("mode", [K.MODE_EVIDENCE, K.MODE_PREDICT, K.MODE_FORGET])
def test_beat_filter_step_equals_the_numpy_formula(mode):
    bt = BeatTracker(22050)
    ss = bt._ss
    fwd = RNG.random(ss.n_states)
    fwd /= fwd.sum()
    bt._comb_w[:] = RNG.random(ss.n_states) + 0.5
    new = np.empty_like(fwd)
    for act in (0.01, 0.3, 0.99):
        best = K.beat_filter_step(fwd, new, mode, act, *bt._filter_args)
        ref = _filter_numpy(ss, fwd, bt._comb_w, mode, act, bt._init_fwd, bt.mix)
        np.testing.assert_allclose(new, ref, rtol=1e-12)
        assert best == int(np.argmax(ref))
    dead = np.full(ss.n_states, np.nan)
    K.beat_filter_step(dead, new, mode, 0.3, *bt._filter_args)
    np.testing.assert_allclose(new, bt._init_fwd * (1 - bt.mix) + bt.mix / ss.n_states)


def _comb_numpy(r: np.ndarray, intervals: np.ndarray) -> np.ndarray:
    """The comb score as numpy array operations."""
    n = r.size
    r = r / r[0] / np.maximum(1.0 - np.arange(n) / n, 0.25)
    rm = np.maximum(np.maximum(r[:-2], r[1:-1]), r[2:])  # rm[l-1] = max r[l-1..l+1]
    lag = np.arange(1, 5)[:, None] * intervals[None, :]
    w = 1.0 / np.arange(1, 5)[:, None] * (lag < n - 2)
    vals = rm[np.minimum(lag, rm.size) - 1] * w
    ws = w.sum(axis=0)
    return np.where(ws > 0, vals.sum(axis=0) / np.maximum(ws, 1e-9), 0.0)


@pytest.mark.parametrize("n", [50, 300, 601])
def test_comb_score_equals_the_numpy_formula(n):
    ss = BeatStateSpace(100.0, min_bpm=55.0, max_bpm=215.0)
    r = RNG.standard_normal(n)
    r[0] = 5.0
    score = np.empty(ss.n_tempi)
    K.comb_score(r[: 4 * ss.intervals[-1] + 3], n, ss.intervals.astype(np.int64), score)
    np.testing.assert_allclose(score, _comb_numpy(r, ss.intervals), rtol=1e-12)


@pytest.mark.parametrize("n", [5, 100, 601])
def test_autocorrelation_equals_numpy_correlate(n):
    x = RNG.standard_normal(n)
    r = np.empty(min(n, 50))
    K.autocorrelation(x, r)
    np.testing.assert_allclose(r, np.correlate(x, x, "full")[n - 1 : n - 1 + r.size], rtol=1e-10)


@pytest.mark.parametrize("n", [7, 200, 601])
def test_comb_loglik_equals_the_fft_formula(n):
    ss = BeatStateSpace(100.0, min_bpm=55.0, max_bpm=215.0)
    x = RNG.random(n)
    ll = comb_loglik(x, ss, 1.5)
    if n < 8:
        assert np.all(ll == 0)
        return
    xc = x - x.mean()
    spec = np.fft.rfft(xc, 2048)
    r = np.fft.irfft(spec * np.conj(spec), 2048)[:n]
    score = _comb_numpy(r, ss.intervals)
    np.testing.assert_allclose(ll, 1.5 / 100.0 * 8.0 * (score - score.max()), atol=1e-12)


def test_comb_weights_equal_comb_loglik_per_state():
    bt = BeatTracker(22050)
    L = bt._acf_ring.size
    bt._acf_ring[:] = RNG.random(L)
    for acf_n in (L // 3, L + 123):
        bt._acf_n = acf_n
        bt._update_comb()
        k, n = acf_n % L, min(acf_n, L)
        x = np.concatenate([bt._acf_ring[k:], bt._acf_ring[:k]])[L - n :]
        ll = comb_loglik(x, bt._ss, bt.comb_strength)
        np.testing.assert_allclose(bt._comb_w, np.exp(ll)[bt._ss.tempo_of], rtol=1e-12)


def test_beat_confidence_equals_the_numpy_formula():
    ss = BeatStateSpace(100.0, min_bpm=55.0, max_bpm=215.0)
    p = RNG.random(ss.n_states)
    p /= p.sum()
    for best in (0, 1234, ss.n_states - 1):
        mass, bpm = K.beat_confidence(p, ss.frac_of, ss.tau_of, best, 100.0)
        d = np.abs(ss.frac_of - ss.frac_of[best])
        d = np.minimum(d, 1 - d)
        near = (d < 0.08) & (np.abs(ss.tau_of / ss.tau_of[best] - 1) < 0.08)
        assert mass == pytest.approx(p[near].sum(), rel=1e-12)
        want = (p[near] * 6000.0 / ss.tau_of[near]).sum() / p[near].sum()
        assert bpm == pytest.approx(want, rel=1e-12)


def test_wrong_argument_types_are_refused_not_compiled():
    with pytest.raises(TypeError):
        K.window_frame(np.zeros(8), 0, np.zeros(8), np.zeros(8))  # float64, not float32
