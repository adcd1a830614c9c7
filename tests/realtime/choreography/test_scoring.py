"""realtime.scoring equals hmmlearn's score(); measure model training (topology, policy)."""

from __future__ import annotations

import numpy as np
import pytest
from hmmlearn.hmm import GMMHMM

from learn2dance.offline.training.measure_models import (
    MeasureModelSettings,
    left_to_right_transmat,
    pack,
    topology_mask,
    train_measure_models,
    train_one,
)


def _bars(rng, centre, n, d=6, lo=25, hi=40):
    return [centre + rng.standard_normal((int(rng.integers(lo, hi)), d)) for _ in range(n)]


def test_scorer_equals_hmmlearn_with_padding(rng):
    d = 6
    data = {
        "a": _bars(rng, 0.0, 8, d),
        "b": _bars(rng, 2.0, 1, d, 3, 4),
        "c": _bars(rng, -1.0, 3, d),
    }
    tm = train_measure_models(
        data, ["a", "b", "c"], MeasureModelSettings(n_states=4, n_mix=2), seed=3
    )
    # models differ in states/mixtures: padding must not change the scores
    assert len({(h.n_components, h.n_mix) for h in tm.models}) > 1
    test = _bars(rng, 0.5, 4, d, 10, 30) + [rng.standard_normal((5, d)) * 30]  # far away too
    got = tm.scorer.score_bars(test)
    for i, x in enumerate(test):
        z = (x - tm.scorer.feat_mean) / tm.scorer.feat_std
        for j, h in enumerate(tm.models):
            h.implementation = "log"
            want = h.score(z)
            assert got[i, j] == pytest.approx(want, rel=1e-9, abs=1e-6)
    np.testing.assert_allclose(tm.scorer.score_bar(test[0]), got[0])


def test_scorer_on_handmade_hmmlearn_model(rng):
    h = GMMHMM(
        n_components=3, n_mix=2, covariance_type="diag", init_params="", implementation="log"
    )
    h.n_features = 4
    h.startprob_ = np.array([1.0, 0, 0])
    h.transmat_ = left_to_right_transmat(3)
    h.weights_ = np.array([[0.3, 0.7], [0.5, 0.5], [1.0, 0.0]])
    h.means_ = rng.standard_normal((3, 2, 4))
    h.covars_ = rng.uniform(0.2, 2.0, (3, 2, 4))
    sc = pack([h], np.zeros(4), np.ones(4))
    for n in (1, 2, 7, 40):
        x = rng.standard_normal((n, 4))
        assert sc.score_bar(x)[0] == pytest.approx(h.score(x), rel=1e-10, abs=1e-8)


def test_topology_zeros_stay_zero(rng):
    bars = _bars(rng, 0.0, 6) + [b + 3 for b in _bars(rng, 0.0, 6)]
    h, info = train_one(bars, MeasureModelSettings(n_states=5, n_mix=2, n_iter=6), seed=0)
    mask = topology_mask(5)
    assert np.all(h.transmat_[~mask] == 0.0)  # exactly zero
    assert np.allclose(h.transmat_.sum(1), 1.0)
    assert info["iterations"] >= 2  # EM really ran
    assert not np.allclose(h.transmat_[mask], left_to_right_transmat(5)[mask])  # and learned
    sc = pack([h], np.zeros(6), np.ones(6))
    assert np.all(np.isneginf(sc.log_transmat[0][~mask]))


def test_known_models_are_recovered(rng):
    """Sample bars from three known left-to-right HMMs, train, recover them."""
    d, s = 4, 3
    true_means = rng.normal(0, 3, (3, s, d))
    gens = []
    for k in range(3):
        g = GMMHMM(n_components=s, n_mix=1, covariance_type="diag", init_params="")
        g.n_features = d
        g.startprob_ = np.eye(s)[0]
        # states share the bar roughly evenly, as positions in a musical bar do
        g.transmat_ = np.array([[0.92, 0.07, 0.01], [0, 0.92, 0.08], [0, 0, 1.0]])
        g.weights_ = np.ones((s, 1))
        g.means_ = true_means[k][:, None, :]
        g.covars_ = np.full((s, 1, d), 0.5)
        gens.append(g)

    def sample(k, n, seed):
        return [gens[k].sample(40, random_state=seed + i)[0] for i in range(n)]

    data = {f"u{k}": sample(k, 15, 100 * k) for k in range(3)}
    tm = train_measure_models(
        data, ["u0", "u1", "u2"], MeasureModelSettings(n_states=3, n_mix=1, n_iter=15), seed=1
    )
    # classification of fresh samples
    test = [(k, b) for k in range(3) for b in sample(k, 10, 5000 + 100 * k)]
    pred = tm.scorer.score_bars([b for _, b in test]).argmax(1)
    assert np.mean(pred == [k for k, _ in test]) >= 0.95
    # the learned state means (back in feature units) match the true ones, in order
    for k, h in enumerate(tm.models):
        learned = h.means_[:, 0, :] * tm.scorer.feat_std + tm.scorer.feat_mean
        assert np.max(np.abs(learned - true_means[k])) < 0.6


def test_few_examples_policy_never_crashes(rng):
    data = {"many": _bars(rng, 0.0, 10), "one": _bars(rng, 1.0, 1, lo=2, hi=3), "none": []}
    tm = train_measure_models(
        data, ["many", "one", "none"], MeasureModelSettings(n_states=4, n_mix=3), seed=0
    )
    info = {i["unit"]: i for i in tm.info}
    assert info["many"]["n_mix"] >= 2 and info["many"]["n_states"] == 4
    assert info["one"]["n_mix"] == 1 and info["one"]["n_states"] == 2  # 2 frames -> 2 states
    assert info["none"]["flags"] == ["backoff"]
    out = tm.scorer.score_bars(_bars(rng, 0.0, 3))
    assert np.all(np.isfinite(out))


def test_fast_forward_falls_back_when_it_would_underflow(rng):
    """A frame far from the only reachable state but close to an unreachable one makes the
    rescaled linear forward pass underflow; the scorer must recompute it in the log domain."""
    h = GMMHMM(
        n_components=4, n_mix=1, covariance_type="diag", init_params="", implementation="log"
    )
    h.n_features = 2
    h.startprob_ = np.eye(4)[0]
    h.transmat_ = left_to_right_transmat(4)
    h.weights_ = np.ones((4, 1))
    h.means_ = np.array([[[0.0, 0.0]], [[1.0, 1.0]], [[2.0, 2.0]], [[60.0, 60.0]]])
    h.covars_ = np.full((4, 1, 2), 0.05)
    sc = pack([h, h], np.zeros(2), np.ones(2))
    x = np.array([[60.0, 60.0], [1.0, 1.0], [2.0, 2.0]])
    want = h.score(x)
    assert np.isfinite(want) and want < -1e4
    got = sc.score_bars([x, rng.standard_normal((9, 2))])
    assert got[0, 0] == pytest.approx(want, rel=1e-9)
    np.testing.assert_allclose(sc._score_chunk([x]), sc._score_chunk_log([x]), rtol=1e-12)
