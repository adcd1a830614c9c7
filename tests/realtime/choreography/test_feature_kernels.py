"""The compiled CSCC and emission kernels of the streaming bar features equal the numpy
formulas the training uses (cscc._static, cscc._with_deltas, MeasureScorer's
normalise + frame_log_emissions), to float rounding."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.realtime.choreography import cscc as fx
from learn2dance.realtime.choreography.feature_kernels import dct_basis, deltas
from learn2dance.realtime.choreography.scoring import MeasureScorer
from learn2dance.realtime.engine.streaming_features import StaticFrames


@pytest.mark.parametrize("n_frames", [1, 7, 33, 70])
def test_static_frames_equal_the_training_formula(n_frames: int) -> None:
    settings = fx.FeatureSettings()
    rng = np.random.default_rng(n_frames)
    y = (0.2 * rng.standard_normal(60000)).astype(np.float32)
    # the first and last frames reach outside the segment (zeros there, as in training)
    centres = np.arange(n_frames) * settings.hop_length + 300
    centres[-1] = y.size - 100
    want = fx._static(y.astype(np.float64), centres, settings)
    got = StaticFrames(settings, batch=16).static(y, centres)
    assert got.shape == want.shape == (n_frames, settings.n_ceps)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-11)


def test_static_frames_of_silence_are_the_floor() -> None:
    settings = fx.FeatureSettings()
    got = StaticFrames(settings).static(np.zeros(9000, np.float32), np.array([4000, 4512]))
    want = fx._static(np.zeros(9000), np.array([4000, 4512]), settings)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-11)


def test_dct_basis_is_scipy_dct() -> None:
    from scipy.fft import dct

    x = np.random.default_rng(1).standard_normal((5, 60))
    want = dct(x, type=2, norm="ortho", axis=1)[:, :12]
    np.testing.assert_allclose(x @ dct_basis(60, 12), want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 12])
def test_deltas_equal_the_regression_formula(n: int) -> None:
    c = np.random.default_rng(n).standard_normal((n, 12))
    out = np.empty((n, 36))
    deltas(c, fx.DELTA_WIDTH, np.empty_like(c), out)
    np.testing.assert_array_equal(out, fx._with_deltas(c))  # same sums, same order


def _scorer(mixtures: int, padded: bool) -> MeasureScorer:
    rng = np.random.default_rng(mixtures)
    n, s, d = 4, 3, 36
    lw = np.log(np.full((n, s, mixtures), 1.0 / mixtures))
    if padded:  # a unit with a padded (unreachable) state: all its mixtures -inf
        lw[1, 2] = -np.inf
    tm = np.log(np.full((n, s, s), 1.0 / s))
    return MeasureScorer(
        means=rng.normal(0, 1.0, (n, s, mixtures, d)),
        covars=rng.uniform(0.5, 2.0, (n, s, mixtures, d)),
        log_weights=lw,
        log_transmat=tm,
        log_startprob=np.log(np.full((n, s), 1.0 / s)),
        feat_mean=rng.normal(0, 1, d),
        feat_std=rng.uniform(1, 5, d),
    )


@pytest.mark.parametrize(("mixtures", "padded"), [(1, False), (2, False), (3, True)])
def test_compiled_emissions_equal_numpy(mixtures: int, padded: bool) -> None:
    sc = _scorer(mixtures, padded)
    feats = np.random.default_rng(7).normal(0, 3, (9, 36))
    want = sc.frame_log_emissions(sc.normalise(feats))
    got = sc.raw_frame_log_emissions(feats)
    assert got.shape == want.shape
    np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
    fin = np.isfinite(want)
    assert padded == (not fin.all())
    np.testing.assert_allclose(got[fin], want[fin], rtol=1e-11, atol=1e-9)


def test_compiled_emissions_reject_a_wrong_shape() -> None:
    from learn2dance.realtime.errors import ParameterError

    with pytest.raises(ParameterError, match="bar features must be"):
        _scorer(2, False).raw_frame_log_emissions(np.zeros((3, 12)))
