"""Decoders on tiny lattices against brute-force enumeration of all paths."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from learn2dance.realtime.choreography import decoding as dec
from learn2dance.realtime.errors import ParameterError

NEG = -np.inf


def _lattice(rng, t=5, n=4):
    log_b = rng.normal(0, 3, (t, n))
    a = rng.uniform(0.1, 1, (n, n))
    a[0, 2] = a[1, 1] = a[n - 1, 0] = a[2, n - 1] = 0.0  # forbidden transitions
    a /= a.sum(1, keepdims=True)
    with np.errstate(divide="ignore"):
        log_a = np.log(a)
    s = rng.uniform(0.1, 1, n)
    s[1] = 0.0
    with np.errstate(divide="ignore"):
        log_s = np.log(s / s.sum())
    return log_b, log_a, log_s


def _score(path, log_b, log_a, log_s):
    v = log_s[path[0]] + log_b[0, path[0]]
    for k in range(1, len(path)):
        v += log_a[path[k - 1], path[k]] + log_b[k, path[k]]
    return v


def _allowed(path, log_a, log_s):
    return np.isfinite(log_s[path[0]]) and all(
        np.isfinite(log_a[a, b]) for a, b in zip(path[:-1], path[1:], strict=False)
    )


def _brute_best(log_b, log_a, log_s):
    t, n = log_b.shape
    best = max(itertools.product(range(n), repeat=t), key=lambda p: _score(p, log_b, log_a, log_s))
    return np.array(best), _score(best, log_b, log_a, log_s)


@pytest.mark.parametrize("seed", range(6))
def test_single_best_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    log_b, log_a, log_s = _lattice(rng)
    path, score = dec.viterbi(log_b, log_a, log_s)
    bp, bs = _brute_best(log_b, log_a, log_s)
    assert score == pytest.approx(bs, abs=1e-9)
    np.testing.assert_array_equal(path, bp)
    assert _allowed(path, log_a, log_s)


def _likely_reference(log_b, log_a, log_s, choices):
    """Likely path with an explicit choice table choices[t][j] in {0, 1} (0: best)."""
    t, n = log_b.shape
    phi = log_s + log_b[0]
    psi = np.zeros((t, n), int)
    for k in range(1, t):
        cand = phi[:, None] + log_a
        new = np.empty(n)
        for j in range(n):
            order = np.argsort(-cand[:, j], kind="stable")
            i1, i2 = order[0], order[1]
            pick = i2 if choices[k][j] and np.isfinite(cand[i2, j]) else i1
            psi[k, j] = pick
            new[j] = cand[pick, j] + log_b[k, j]
        phi = new
    return tuple(dec.backtrack(psi, int(np.argmax(phi))))


@pytest.mark.parametrize("seed", [0, 9])
def test_likely_paths_are_the_enumerated_ones(seed):
    rng = np.random.default_rng(seed)
    log_b, log_a, log_s = _lattice(rng, t=3, n=3)
    t, n = log_b.shape
    possible = set()
    for bits in itertools.product((0, 1), repeat=(t - 1) * n):
        ch = [None] + [bits[k * n : (k + 1) * n] for k in range(t - 1)]
        possible.add(_likely_reference(log_b, log_a, log_s, ch))
    seen = set()
    for seed in range(200):
        p = dec.likely(log_b, log_a, log_s, seed)
        assert tuple(p) in possible
        assert _allowed(p, log_a, log_s)
        seen.add(tuple(p))
    assert len(seen) >= 2  # it does vary
    assert tuple(dec.viterbi(log_b, log_a, log_s)[0]) in possible
    np.testing.assert_array_equal(
        dec.likely(log_b, log_a, log_s, 5), dec.likely(log_b, log_a, log_s, 5)
    )


def test_likely_never_takes_a_forbidden_transition():
    # only one allowed predecessor per state: the likely path must equal Viterbi
    log_b = np.random.default_rng(0).normal(size=(6, 3))
    log_a = np.full((3, 3), NEG)
    log_a[0, 1] = log_a[1, 2] = log_a[2, 0] = 0.0
    log_s = np.log(np.ones(3) / 3)
    for seed in range(20):
        p = dec.likely(log_b, log_a, log_s, seed)
        assert _allowed(p, log_a, log_s)


def _exchangeable_reference(log_b, log_a, log_s, groups, rng):
    """The paper's 4-step procedure with brute-force Viterbi for every (re-)decoding."""
    t, n = log_b.shape
    path = list(_brute_best(log_b, log_a, log_s)[0])
    for k in range(t):
        i1 = path[k]
        cand = [i for i in range(n) if (groups[i1, i] or i == i1)]
        prev_ok = np.isfinite(log_s) if k == 0 else np.isfinite(log_a[path[k - 1]])
        cand = [i for i in cand if prev_ok[i]]
        if len(cand) <= 1:
            continue
        sc = log_b[k, cand] - log_b[k, cand].max()
        p = np.exp(sc) / np.exp(sc).sum()
        i_star = cand[int(rng.choice(len(cand), p=p))]
        if i_star == i1:
            continue
        path[k] = i_star
        if k + 1 < t:
            rest = list(_brute_best(log_b[k + 1 :], log_a, log_a[i_star])[0])
            path[k + 1 :] = rest
    return np.array(path)


@pytest.mark.parametrize("seed", range(5))
def test_exchangeable_matches_brute_force_procedure(seed):
    rng = np.random.default_rng(100 + seed)
    log_b, log_a, log_s = _lattice(rng, t=5, n=4)
    log_b /= 3.0  # comparable acoustic scores so that replacements happen
    groups = np.zeros((4, 4), bool)
    groups[0, 1] = groups[1, 0] = groups[2, 3] = groups[3, 2] = groups[0, 3] = True
    changed = 0
    for s in range(10):
        got = dec.exchangeable(log_b, log_a, log_s, groups, seed=np.random.default_rng([seed, s]))
        want = _exchangeable_reference(
            log_b, log_a, log_s, groups, np.random.default_rng([seed, s])
        )
        np.testing.assert_array_equal(got, want)
        assert _allowed(got, log_a, log_s)
        changed += int(np.any(got != dec.single_best(log_b, log_a, log_s)))
    assert changed > 0
    np.testing.assert_array_equal(
        dec.exchangeable(log_b, log_a, log_s, groups, seed=3),
        dec.exchangeable(log_b, log_a, log_s, groups, seed=3),
    )


def test_exchangeable_without_groups_is_single_best():
    rng = np.random.default_rng(1)
    log_b, log_a, log_s = _lattice(rng)
    np.testing.assert_array_equal(
        dec.exchangeable(log_b, log_a, log_s, np.zeros((4, 4), bool), seed=0),
        dec.single_best(log_b, log_a, log_s),
    )


def test_acoustic_and_figure_only():
    rng = np.random.default_rng(2)
    log_b, log_a, log_s = _lattice(rng, t=6)
    np.testing.assert_array_equal(dec.acoustic_only(log_b), log_b.argmax(1))
    walks = [dec.figure_only(400, log_a, log_s, seed=s) for s in range(3)]
    for w in walks:
        assert _allowed(w, log_a, log_s)
    np.testing.assert_array_equal(
        dec.figure_only(50, log_a, log_s, 9), dec.figure_only(50, log_a, log_s, 9)
    )
    # empirical transition frequencies follow the bigram
    w = dec.figure_only(20000, log_a, log_s, seed=4)
    c = np.zeros((4, 4))
    np.add.at(c, (w[:-1], w[1:]), 1)
    np.testing.assert_allclose(c / c.sum(1, keepdims=True), np.exp(log_a), atol=0.03)


def test_decode_dispatch_and_errors():
    rng = np.random.default_rng(3)
    log_b, log_a, log_s = _lattice(rng)
    g = np.zeros((4, 4), bool)
    for m in dec.DECODERS:
        p = dec.decode(m, log_b, log_a, log_s, groups=g, seed=1)
        assert p.shape == (5,)
    with pytest.raises(ParameterError):
        dec.decode("nope", log_b, log_a, log_s)
    with pytest.raises(ParameterError):
        dec.viterbi(log_b, log_a[:3], log_s)


def test_viterbi_step_composes_to_viterbi():
    rng = np.random.default_rng(4)
    log_b, log_a, log_s = _lattice(rng, t=7)
    phi = dec.viterbi_init(log_s, log_b[0])
    psi = np.zeros((7, 4), int)
    for k in range(1, 7):
        phi, psi[k] = dec.viterbi_step(phi, log_a, log_b[k])
    np.testing.assert_array_equal(
        dec.backtrack(psi, int(phi.argmax())), dec.single_best(log_b, log_a, log_s)
    )


def test_restrict_keeps_decoding_inside_the_allowed_set():
    rng = np.random.default_rng(5)
    log_b, log_a, log_s = _lattice(rng, t=6)
    ok = np.array([True, False, True, True])
    lb, la, ls = dec.restrict(log_b, log_a, log_s, ok)
    np.testing.assert_allclose(np.exp(la[ok][:, ok]).sum(1)[np.isfinite(la[ok][:, ok]).any(1)], 1.0)
    for mode in dec.DECODERS:
        p = dec.decode(mode, lb, la, ls, groups=np.ones((4, 4), bool), seed=2)
        assert ok[p].all(), mode
        if mode != "acoustic_only":  # the only decoder that ignores transitions
            assert _allowed(p, log_a, log_s), mode
    # no allowed path at all -> unchanged inputs
    only = np.array([False, True, False, False])  # state 1 cannot follow itself
    out = dec.restrict(log_b, log_a, log_s, only)
    assert out[0] is log_b


def test_likely_never_follows_a_partial_path_of_the_wrong_meter():
    # figure 0 is danced in the bar's meter, 1 and 2 are not (METER_PENALTY on their
    # emissions, as multi-meter models score a bar): the second-best predecessor of every
    # figure runs through a wrong-meter bar, so the likely path keeps to figure 0
    pen = dec.METER_PENALTY
    log_b = np.tile([0.0, -pen, -pen], (8, 1))
    log_a = np.zeros((3, 3))
    log_s = np.log(np.ones(3) / 3)
    for seed in range(20):
        assert dec.likely(log_b, log_a, log_s, seed).tolist() == [0] * 8
