"""Figure transition model: n-gram counts, the no-unseen-transition rule, dead ends."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.offline.training.transitions import NGramModel
from learn2dance.realtime.choreography import decoding as dec
from learn2dance.realtime.errors import ParameterError

LABELS = ["A", "B", "C", "D#1/2", "D#2/2", "E"]
SEQS = [
    ["A", "B", "C", "A", "B"],
    ["A", "D#1/2", "D#2/2", "C", "E"],
    ["B", "C", "A", "D#1/2", "D#2/2"],
]


def test_bigram_counts_and_unseen_rule():
    m = NGramModel(LABELS).fit(SEQS)
    i = {lab: k for k, lab in enumerate(LABELS)}
    c = m.bigram_counts_
    assert c[i["A"], i["B"]] == 2 and c[i["A"], i["D#1/2"]] == 2 and c[i["B"], i["C"]] == 2
    assert c[i["C"], i["A"]] == 2 and c[i["C"], i["E"]] == 1 and c.sum() == 12
    p = np.exp(m.log_A_)
    np.testing.assert_allclose(p.sum(1), 1.0)
    assert p[i["A"], i["B"]] == pytest.approx(0.5)
    assert p[i["C"], i["E"]] == pytest.approx(1 / 3)
    # never seen -> impossible
    assert np.isneginf(m.log_A_[i["A"], i["C"]])
    assert not m.allowed("B", "A") and m.allowed("B", "C")
    assert np.isneginf(m.log_A_[i["D#1/2"], [i["A"], i["B"], i["C"], i["E"]]]).all()


def test_dead_end_gets_start_distribution():
    m = NGramModel(LABELS).fit(SEQS)
    assert m.dead_ends_ == ["E"]  # E only ends a piece
    i = LABELS.index("E")
    np.testing.assert_allclose(m.log_A_[i], m.log_start_)
    # every row has a successor: a long walk never dead-ends
    assert np.isfinite(m.log_A_).any(1).all()
    assert dec.figure_only(500, m.log_A_, m.log_start_, seed=0).shape == (500,)


def test_start_distribution_policy():
    m = NGramModel(LABELS, start_alpha=1.0).fit(SEQS)
    p = np.exp(m.log_start_)
    # starts: A twice, B once, plus one pseudo-count per figure-initial unit (A B C D#1/2 E)
    want = np.array([3, 2, 1, 1, 0, 1]) / 8
    np.testing.assert_allclose(p, want)
    assert np.isneginf(m.log_start_[LABELS.index("D#2/2")])  # never start mid-figure
    m0 = NGramModel(LABELS, start_alpha=0.0).fit(SEQS)
    np.testing.assert_allclose(np.exp(m0.log_start_), [2 / 3, 1 / 3, 0, 0, 0, 0])


def test_smoothing_allows_everything():
    m = NGramModel(LABELS, smoothing=0.5).fit(SEQS)
    assert np.isfinite(m.log_A_).all()
    np.testing.assert_allclose(np.exp(m.log_A_).sum(1), 1.0)


def test_decoded_paths_use_only_seen_bigrams(rng):
    m = NGramModel(LABELS).fit(SEQS)
    log_b = rng.normal(0, 5, (30, len(LABELS)))
    seen = {(a, b) for s in SEQS for a, b in zip(s[:-1], s[1:], strict=False)} | {
        ("E", x) for x in LABELS
    }
    for mode in dec.DECODERS:
        if mode == "acoustic_only":
            continue
        p = dec.decode(mode, log_b, m.log_A_, m.log_start_, groups=np.ones((6, 6), bool), seed=1)
        lab = [LABELS[k] for k in p]
        assert all((a, b) in seen for a, b in zip(lab[:-1], lab[1:], strict=False)), mode


def test_trigram_expansion():
    seqs = [["A", "B", "C", "A", "B", "A"], ["C", "B", "C", "A"]]
    m = NGramModel(["A", "B", "C"], n=3).fit(seqs)
    tri = {tuple(s[k : k + 3]) for s in seqs for k in range(len(s) - 2)}
    ex = m.expanded()
    lab = ["A", "B", "C"]
    rng = np.random.default_rng(0)
    log_b = rng.normal(0, 2, (25, 3))[:, ex["state_label"]]
    for seed in range(5):
        path = dec.likely(log_b, ex["log_A"], ex["log_start"], seed)
        labels = [lab[ex["state_label"][s]] for s in path]
        for k in range(len(labels) - 2):
            h = tuple(labels[k : k + 3])
            # a seen history continues only as seen; unseen histories back off to the bigram
            if h[:2] in {t[:2] for t in tri}:
                assert h in tri
    # n = 2 expansion is the bigram itself
    m2 = NGramModel(["A", "B", "C"]).fit(seqs)
    np.testing.assert_array_equal(m2.expanded()["log_A"], m2.log_A_)


def test_bad_settings():
    with pytest.raises(ParameterError):
        NGramModel(LABELS, n=1)
    with pytest.raises(ParameterError):
        NGramModel(LABELS).fit([["A", "Z"]])
