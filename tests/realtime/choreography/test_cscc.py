"""CSCC features (paper Section II-A): filter bank, DCT, deltas (eq. 1), bars, streaming."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.realtime.choreography.cscc import (
    FeatureSettings,
    bar_cscc,
    bar_features,
    context_samples,
    cscc,
    delta,
    frame_times,
    log_semitone_energies,
    semitone_filterbank,
    semitone_freqs,
)
from learn2dance.realtime.errors import ParameterError

SR = 22050


def _tone(freq: float, dur: float = 1.0, sr: int = SR) -> np.ndarray:
    t = np.arange(int(dur * sr)) / sr
    return 0.5 * np.sin(2 * np.pi * freq * t)


def test_semitone_centres_are_the_papers():
    f = semitone_freqs()
    assert f.shape == (60,)
    np.testing.assert_allclose(f[0], 16.35 * 2**4, rtol=1e-12)  # C4
    np.testing.assert_allclose(f[9], 16.35 * 2 ** (4 + 9 / 12), rtol=1e-12)  # A4
    np.testing.assert_allclose(f[-1], 16.35 * 2 ** (8 + 11 / 12), rtol=1e-12)  # B8
    assert 7890 < f[-1] < 7910
    np.testing.assert_allclose(np.diff(np.log2(f)), 1 / 12, rtol=1e-9)


def test_filterbank_triangles_peak_at_centres():
    s = FeatureSettings()
    fb = semitone_filterbank(s.sample_rate, s.n_fft)
    assert fb.shape == (60, s.n_fft // 2 + 1)
    freqs = np.arange(fb.shape[1]) * s.sample_rate / s.n_fft
    peak = freqs[fb.argmax(1)]
    # the peak bin is the bin nearest the centre (bins are 5.4 Hz apart)
    assert np.all(np.abs(peak - semitone_freqs()) <= s.sample_rate / s.n_fft)
    assert np.all(fb.max(1) > 0.5) and np.all(fb >= 0) and np.all(fb <= 1)
    # each filter is zero outside its neighbouring semitones
    assert np.all(fb[10][freqs < semitone_freqs()[9] - 1e-6] == 0)
    assert np.all(fb[10][freqs > semitone_freqs()[11] + 1e-6] == 0)


def test_pure_tone_lights_its_semitone():
    for k, f in [(9, 440.0), (0, 261.63), (31, semitone_freqs()[31])]:
        e = log_semitone_energies(_tone(f), SR)
        assert int(np.median(e[5:-5].argmax(1))) == k


def test_cscc_shape_frames_and_dct():
    s = FeatureSettings()
    y = _tone(523.25, 2.0)
    f = cscc(y, SR, s)
    assert f.shape == (1 + y.size // s.hop_length, 36)
    assert np.all(np.isfinite(f))
    # static part = first 12 orthonormal DCT-II coefficients of the log energies
    from scipy.fft import dct

    e = log_semitone_energies(y, SR, s)
    np.testing.assert_allclose(f[:, :12], dct(e, type=2, norm="ortho", axis=1)[:, :12], atol=1e-9)
    # deltas are formula (1) of the statics, delta-deltas of the deltas
    np.testing.assert_allclose(f[:, 12:24], delta(f[:, :12]), atol=1e-12)
    np.testing.assert_allclose(f[:, 24:], delta(f[:, 12:24]), atol=1e-12)


def test_delta_regression_formula():
    x = np.arange(20, dtype=float)[:, None] * np.array([[2.0, -1.0]])
    d = delta(x)
    np.testing.assert_allclose(d[2:-2], np.tile([2.0, -1.0], (16, 1)))
    # explicit formula at one frame: sum r x[n+r] / sum r^2 (r = -2..2)
    rng = np.random.default_rng(0)
    z = rng.standard_normal((9, 3))
    want = sum(r * z[4 + r] for r in range(-2, 3)) / 10.0
    np.testing.assert_allclose(delta(z)[4], want)


def test_settings_roundtrip_and_validation():
    s = FeatureSettings(sample_rate=32000, win_length=2048, n_fft=4096, hop_length=640)
    assert FeatureSettings.from_dict(s.to_dict()) == s
    assert s.to_dict()["n_features"] == 36
    with pytest.raises(ParameterError, match="too low"):
        FeatureSettings(sample_rate=16000)
    with pytest.raises(ParameterError):
        FeatureSettings(n_fft=1024, win_length=2048)
    with pytest.raises(ParameterError):
        FeatureSettings.from_dict({"kind": "mfcc"})


def test_resampled_input_matches_native_rate():
    y44 = _tone(440.0, 1.0, 44100)
    f = cscc(y44, 44100)
    assert f.shape[0] == 1 + SR // 512
    assert int(np.median(log_semitone_energies(y44, 44100)[5:-5].argmax(1))) == 9


def test_bar_features_split_by_frame_centres():
    s = FeatureSettings()
    feats = np.arange(100, dtype=float)[:, None].repeat(3, 1)
    times = frame_times(100, s)
    bars = np.array([0.0, 0.5, 1.0, 1.0001, 2.0])
    out = bar_features(feats, times, bars)
    assert len(out) == 4
    assert out[0][0, 0] == 0 and np.all(times[out[0][:, 0].astype(int)] < 0.5)
    assert np.all(times[out[1][:, 0].astype(int)] >= 0.5)
    assert out[2].shape[0] == 1  # a bar shorter than a hop still gets one frame
    assert sum(o.shape[0] for o in out) >= 86


def test_bar_cscc_equals_batch_with_context(rng):
    s = FeatureSettings()
    y = 0.3 * rng.standard_normal(SR * 6) + _tone(330.0, 6.0)
    f = cscc(y, SR, s)
    ref = bar_features(f, frame_times(len(f), s), np.array([0.0, 1.7, 3.4, 5.99]))
    ctx = context_samples(s)
    for t0, t1, r in zip([0.0, 1.7, 3.4], [1.7, 3.4, 5.99], ref, strict=False):
        a = max(0, int(t0 * SR) - ctx)
        b = min(y.size, int(t1 * SR) + ctx)
        g = bar_cscc(y[a:b], SR, s, segment_start_s=a / SR, bar_start_s=t0, bar_end_s=t1)
        assert g.shape == r.shape
        np.testing.assert_allclose(g, r, atol=1e-8)
    # without context only edge frames differ: the interior is identical
    a, b = int(1.7 * SR), int(3.4 * SR)
    g = bar_cscc(y[a:b], SR, s, segment_start_s=a / SR, bar_start_s=1.7, bar_end_s=3.4)
    bad = np.nonzero(np.abs(g - ref[1]).max(1) > 1e-8)[0]
    edge = (s.win_length // 2) // s.hop_length + 4 + 1
    assert np.all((bad < edge) | (bad >= len(g) - edge))
    assert len(bad) < len(g)


def test_non_finite_audio_is_zeroed():
    y = _tone(440.0)
    y[100:200] = np.nan
    assert np.all(np.isfinite(cscc(y, SR)))
