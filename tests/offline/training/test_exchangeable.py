"""Exchangeable figures model: DTW, affinity, NJW spectral clustering, silhouette, G."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.offline.training.exchangeable import (
    affinity,
    cluster_bars,
    dtw_matrix,
    dtw_score,
    groups_from_clusterings,
    pair_precision_recall,
)


def _dtw_reference(a, b):
    n, m = len(a), len(b)
    cost = np.linalg.norm(a[:, None] - b[None], axis=2)
    acc = np.full((n + 1, m + 1), np.inf)
    ln = np.zeros((n + 1, m + 1))
    acc[0, 0] = 0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            opts = [
                (acc[i - 1, j - 1], ln[i - 1, j - 1]),
                (acc[i - 1, j], ln[i - 1, j]),
                (acc[i, j - 1], ln[i, j - 1]),
            ]
            v, l_ = min(opts)
            acc[i, j] = v + cost[i - 1, j - 1]
            ln[i, j] = l_ + 1
    return acc[n, m] / ln[n, m]


def test_dtw_by_hand():
    a = np.array([[0.0], [1.0], [2.0]])
    b = np.array([[0.0], [1.0], [1.0], [2.0]])
    assert dtw_score(a, b) == 0.0  # b is a time-warped copy of a
    # every frame of x is 1 away from every frame of y: cost 1 per step
    assert dtw_score(np.zeros((2, 2)), np.array([[1.0, 0.0]] * 3)) == pytest.approx(1.0)
    assert dtw_score(a, a + 0.5) == pytest.approx(0.5)


def test_dtw_matches_reference_and_is_symmetric(rng):
    bars = [rng.standard_normal((int(rng.integers(3, 9)), 3)) for _ in range(5)]
    s = dtw_matrix(bars)
    assert np.allclose(s, s.T) and np.all(np.diag(s) == 0)
    for i in range(5):
        for j in range(5):
            if i != j:
                assert s[i, j] == pytest.approx(_dtw_reference(bars[i], bars[j]), rel=1e-12)


def test_affinity():
    s = np.array([[0.0, 1.0], [1.0, 0.0]])
    y = affinity(s)
    assert y[0, 0] == 0 and y[1, 1] == 0 and y[0, 1] == pytest.approx(np.exp(-1))
    assert affinity(s, scale=2.0)[0, 1] == pytest.approx(np.exp(-0.5))


def _clustered_bars(rng, k, per, d=5):
    protos = [rng.normal(0, 2, (20, d)) for _ in range(k)]
    bars, truth = [], []
    for c in range(k):
        for _ in range(per):
            n = int(rng.integers(16, 25))
            bars.append(
                protos[c][np.linspace(0, 19, n).round().astype(int)]
                + 0.3 * rng.standard_normal((n, d))
            )
            truth.append(c)
    order = rng.permutation(len(bars))
    return [bars[i] for i in order], np.array(truth)[order]


@pytest.mark.parametrize("k", [2, 3, 5])
def test_silhouette_picks_the_true_number_of_clusters(k):
    rng = np.random.default_rng(k)
    bars, truth = _clustered_bars(rng, k, 6)
    cl = cluster_bars(bars, seed=0)
    assert cl.k == k
    assert cl.silhouette == max(cl.scores.values())
    # same partition up to renaming
    for c in range(k):
        assert len(set(cl.labels[truth == c])) == 1
    assert len(set(cl.labels)) == k


def test_groups_from_clusterings():
    labels = ["A", "B", "C", "D"]
    cl = [(["A", "B", "A", "C"], np.array([0, 0, 1, 1])), (["D", "D", "B"], np.array([0, 0, 1]))]
    g = groups_from_clusterings(cl, labels)
    want = np.zeros((4, 4), bool)
    want[0, 1] = want[1, 0] = want[0, 2] = want[2, 0] = True  # D only with itself, B alone
    np.testing.assert_array_equal(g, want)
    pr = pair_precision_recall(g, labels, [["A", "B"], ["C", "D"]])
    assert pr["precision"] == 0.5 and pr["recall"] == 0.5


def test_tiny_pieces_do_not_crash(rng):
    assert cluster_bars([rng.standard_normal((5, 3))]).k == 1
    assert cluster_bars([rng.standard_normal((5, 3)) for _ in range(3)]).labels.shape == (3,)
