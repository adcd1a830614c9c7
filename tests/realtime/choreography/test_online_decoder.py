"""Online fixed-lag decoder: offline equality with full evidence, causality rules, lag."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from learn2dance.realtime.choreography import decoding
from learn2dance.realtime.choreography.online_decoder import (
    OnlineDecoder,
    constrained_best,
    likely_step,
    viterbi_step,
)
from learn2dance.realtime.errors import ParameterError


def toy_model(rng: np.random.Generator, n: int = 5, p_forbid: float = 0.4):
    A = rng.random((n, n))
    A[rng.random((n, n)) < p_forbid] = 0.0
    A[np.arange(n), (np.arange(n) + 1) % n] = 1.0  # no dead ends
    A /= A.sum(axis=1, keepdims=True)
    with np.errstate(divide="ignore"):
        logA = np.log(A)
    pi = np.full(n, -np.log(n))
    return logA, pi


def brute_force_best(logA, pi, E):
    n = len(pi)
    best, arg = -np.inf, None
    for path in itertools.product(range(n), repeat=len(E)):
        s = pi[path[0]] + E[0][path[0]]
        for t in range(1, len(E)):
            s += logA[path[t - 1], path[t]] + E[t][path[t]]
        if s > best:
            best, arg = s, path
    return list(arg)


def run(dec, E, lookahead):
    """Drive like the engine: bar t is committed once bars < t + lookahead are observed."""
    T = len(E)
    out = []
    k = 0
    for t in range(T):
        while k < min(T, t + lookahead):
            dec.observe(k, E[k], descriptor=E[k][:3])
            k += 1
        out.append(dec.commit(t).state)
    while k < T:
        dec.observe(k, E[k])
        k += 1
    return out


def test_viterbi_step_matches_brute_force(rng):
    logA, pi = toy_model(rng, n=4)
    E = [rng.normal(0, 3, 4) for _ in range(5)]
    dec = OnlineDecoder(logA, pi, mode="best")
    assert run(dec, E, lookahead=len(E)) == brute_force_best(logA, pi, E)


@pytest.mark.parametrize("mode", ["best", "likely", "exchangeable"])
@pytest.mark.parametrize("seed", [0, 7])
def test_full_lookahead_equals_offline_decoders(rng, mode, seed):
    """With evidence covering the whole piece, the committed sequence is the offline one
    (realtime.decoding, the code `l2d synth` uses), random draws included."""
    logA, pi = toy_model(rng, n=6, p_forbid=0.5)
    groups = rng.random((6, 6)) < 0.4
    E = [rng.normal(0, 2, 6) for _ in range(40)]
    dec = OnlineDecoder(logA, pi, mode=mode, seed=seed, groups=groups)
    got = run(dec, E, lookahead=100)
    name = {"best": "single_best"}.get(mode, mode)
    ref = decoding.decode(name, np.stack(E), logA, pi, groups=groups, seed=seed)
    assert got == list(ref)
    if mode == "best":
        assert got == list(constrained_best(None, pi, logA, E))


def test_lag_ge_length_equals_offline_viterbi(rng):
    logA, pi = toy_model(rng, n=6)
    E = [rng.normal(0, 4, 6) for _ in range(20)]
    dec = OnlineDecoder(logA, pi, mode="best", lag=25)
    for t, lb in enumerate(E):
        assert dec.observe(t, lb) is None
    sm = dec.flush()
    assert [s for _, s in sm] == list(constrained_best(None, pi, logA, E))


def test_smoothed_lag_uses_later_evidence(rng):
    logA, pi = toy_model(rng, n=6)
    E = [rng.normal(0, 4, 6) for _ in range(40)]
    dec = OnlineDecoder(logA, pi, mode="best", lag=3)
    pub = [dec.observe(t, lb) for t, lb in enumerate(E)]
    assert pub[:3] == [None] * 3
    for t in range(3, 40):
        bar, s = pub[t]
        assert bar == t - 3
        # equals the backtrack of the offline path over bars 0..t
        assert s == constrained_best(None, pi, logA, E[: t + 1])[bar]
    dec.flush()
    assert [b for b, _ in dec.smoothed] == list(range(40))


@pytest.mark.parametrize("mode", ["best", "likely", "exchangeable"])
@pytest.mark.parametrize("lookahead", [0, 1, 2])
def test_committed_never_forbidden(rng, mode, lookahead):
    logA, pi = toy_model(rng, n=8, p_forbid=0.7)
    groups = rng.random((8, 8)) < 0.5
    E = [rng.normal(0, 6, 8) for _ in range(60)]
    dec = OnlineDecoder(logA, pi, mode=mode, seed=3, groups=groups)
    path = run(dec, E, lookahead)
    assert np.isfinite(pi[path[0]])
    for a, b in zip(path[:-1], path[1:], strict=True):
        assert np.isfinite(logA[a, b]), (a, b)
    assert dec.counts["constrained"] + dec.counts["path"] + dec.counts["risk"] == 60
    if lookahead == 0 and mode != "likely":
        assert dec.counts["risk"] > 0


def test_risk_commit_prefers_figure_exchangeable_with_the_likely_ones():
    """Unheard bar, predictive (0.45, 0.45, 0.1): the path rule commits figure 0 or 1 (each
    wrong half the time: penalty 2), the risk rule commits 2, exchangeable with both
    (expected penalty 0.9 < 1.1)."""
    A = np.log(np.tile([0.45, 0.45, 0.1], (3, 1)))
    pi = np.log(np.full(3, 1 / 3))
    groups = np.zeros((3, 3), bool)
    groups[[0, 1], 2] = True
    groups[2, [0, 1]] = True
    picks = {}
    for rule in ("risk", "path"):
        dec = OnlineDecoder(A, pi, groups=groups, anticipate="flat", commit_rule=rule)
        dec.commit(0)
        dec.observe(0, np.array([0.0, -50.0, -80.0]))
        c = dec.commit(1)
        assert c.anticipated
        picks[rule] = c.state
        p = dec.predictive(2) if rule == "risk" else None
        if p is not None:
            assert p.shape == (3,) and abs(p.sum() - 1) < 1e-9
    assert picks["risk"] == 2
    assert picks["path"] in (0, 1)


def test_commit_is_final_and_seeded(rng):
    logA, pi = toy_model(rng, n=6)
    E = [rng.normal(0, 4, 6) for _ in range(25)]
    a = run(
        OnlineDecoder(logA, pi, mode="exchangeable", seed=5, groups=np.ones((6, 6), bool)), E, 0
    )
    b = run(
        OnlineDecoder(logA, pi, mode="exchangeable", seed=5, groups=np.ones((6, 6), bool)), E, 0
    )
    c = run(
        OnlineDecoder(logA, pi, mode="exchangeable", seed=6, groups=np.ones((6, 6), bool)), E, 0
    )
    assert a == b
    assert a != c
    dec = OnlineDecoder(logA, pi)
    first = dec.commit(0).state
    assert dec.commit(0).state == first  # asking again returns the same decision
    dec.observe(0, E[0])
    with pytest.raises(ParameterError):
        dec.observe(2, E[2])


def test_forced_figure_refused_when_forbidden(rng):
    logA, pi = toy_model(rng, n=5, p_forbid=0.6)
    dec = OnlineDecoder(logA, pi)
    dec.observe(0, np.zeros(5))
    c0 = dec.commit(0).state
    bad = int(np.flatnonzero(~np.isfinite(logA[c0]))[0]) if (~np.isfinite(logA[c0])).any() else None
    good = int(np.flatnonzero(np.isfinite(logA[c0]))[-1])
    if bad is not None:
        c1 = dec.commit(1, force=bad)
        assert c1.state != bad and dec.last_refusal
        assert dec.counts["refused"] == 1
        c2 = dec.commit(2, force=int(np.flatnonzero(np.isfinite(logA[c1.state]))[0]))
        assert c2.how == "forced"
    else:
        assert dec.commit(1, force=good).how == "forced"


def test_anticipation_repeats_structure(rng):
    """Music with a 4-bar period: the anticipated emission of bar t is that of bar t-4."""
    n = 4
    logA = np.log(np.full((n, n), 1 / n))
    pi = np.log(np.full(n, 1 / n))
    descs = [rng.normal(0, 1, 6) for _ in range(4)]
    dec = OnlineDecoder(logA, pi)
    hits = 0
    for t in range(24):
        j = t % 4
        if t >= 8:
            c = dec.commit(t)
            assert c.anticipated
            hits += c.state == j
        lb = np.full(n, -50.0)
        lb[j] = 0.0
        dec.observe(t, lb, descriptor=descs[j] + rng.normal(0, 0.05, 6))
    assert hits >= 14  # of 16 bars
    lb, w = dec.anticipated_emission(24)
    assert int(np.argmax(lb)) == 0 and w > 0.3


def test_nonfinite_scores_and_bad_shapes(rng):
    logA, pi = toy_model(rng, n=4)
    dec = OnlineDecoder(logA, pi)
    dec.observe(0, np.array([np.nan, 0.0, -np.inf, 1.0]))
    assert np.all(np.isfinite(dec._logb[0]))
    with pytest.raises(ParameterError):
        dec.observe(1, np.zeros(3))
    with pytest.raises(ParameterError):
        OnlineDecoder(logA, pi, mode="nonsense")


def test_memory_bounded_long_run(rng):
    logA, pi = toy_model(rng, n=6)
    dec = OnlineDecoder(logA, pi, lag=2, history_bars=16)
    for t in range(600):
        dec.commit(t)
        dec.observe(t, rng.normal(0, 3, 6), descriptor=rng.normal(0, 1, 4))
    assert len(dec._psi) <= 8 and len(dec._logb) <= 8
    assert len(dec.committed) <= 40 and len(dec.smoothed) <= 64


def test_step_functions_shapes(rng):
    logA, pi = toy_model(rng, n=5)
    phi, psi = viterbi_step(pi, logA, np.zeros(5))
    assert phi.shape == (5,) and psi.shape == (5,)
    phi2, psi2 = likely_step(pi, logA, np.zeros(5), np.random.default_rng(0))
    assert np.all(phi2 <= phi + 1e-12)


def _drive_with_lag_changes(dec, E, changes):
    """Observe + commit bar by bar as the engine does; ``changes`` {bar: lag} are set
    before that bar is observed. Returns the published smoothed bars, in order."""
    pub = []
    for t, lb in enumerate(E):
        if t in changes:
            dec.set_lag(changes[t])
        dec.commit(t)
        dec.observe(t, lb, descriptor=lb[:3])
        pub += dec.published
    pub += dec.flush()
    return pub


@pytest.mark.parametrize(
    "changes",
    [
        {15: 5},  # issue 23: /l2d/lag 5 mid-show ended the show (KeyError in _backtrack)
        {2: 2, 5: 4, 9: 8, 30: 64},  # raised several times, up to the largest lag
        {0: 8, 20: 0, 25: 3, 26: 64, 40: 1},  # lowered at once, raised again
    ],
)
def test_lag_changes_mid_show_never_crash_and_publish_each_bar_once(rng, changes):
    logA, pi = toy_model(rng, n=6)
    E = [rng.normal(0, 4, 6) for _ in range(60)]
    dec = OnlineDecoder(logA, pi, mode="best", lag=0)
    pub = _drive_with_lag_changes(dec, E, changes)
    assert [b for b, _ in pub] == list(range(60))  # every bar once, in order
    assert 0 <= dec.lag <= dec.lag_target
    # the bars published at the end come from the backtrack over all 60 bars: the
    # offline best path's
    tail = dec.lag
    assert [s for _, s in pub[60 - tail :]] == list(
        constrained_best(None, pi, logA, E)[60 - tail :]
    )


def test_lag_grows_one_bar_at_a_time_and_memory_stays_bounded(rng):
    logA, pi = toy_model(rng, n=5)
    dec = OnlineDecoder(logA, pi, mode="best", lag=0)
    for t in range(10):
        dec.commit(t)
        dec.observe(t, rng.normal(0, 3, 5))
    dec.set_lag(5)
    lags = []
    for t in range(10, 20):
        dec.commit(t)
        dec.observe(t, rng.normal(0, 3, 5))
        lags.append(dec.lag)
    assert lags == [1, 2, 3, 4, 5, 5, 5, 5, 5, 5]
    for t in range(20, 400):
        dec.commit(t)
        dec.observe(t, rng.normal(0, 3, 5))
    assert len(dec._psi) <= dec.lag + 3  # lattice columns bounded by the lag


@pytest.mark.parametrize("bad", [-1, 65, 10**9, 2**63 - 1, 2.5, "3", True])
def test_lag_out_of_range_refused(rng, bad):
    logA, pi = toy_model(rng, n=4)
    dec = OnlineDecoder(logA, pi)
    with pytest.raises(ParameterError):
        dec.set_lag(bad)
    with pytest.raises(ParameterError):
        OnlineDecoder(logA, pi, lag=bad)


def test_fast_median_is_numpys_median() -> None:
    from learn2dance.realtime.choreography.online_decoder import _median

    rng = np.random.default_rng(5)
    for n in (1, 2, 3, 8, 63, 64):
        x = rng.normal(0, 100, n)
        assert _median(x.tolist()) == float(np.median(x))  # the same value, bit for bit


@pytest.mark.parametrize("mode", ["best", "likely", "exchangeable"])
def test_a_figure_without_successors_in_the_bars_meter_restarts(mode):
    # figures 0, 1 are danced in 4/4, 2, 3 in 3/4; a 4/4 figure is only followed by 4/4
    # figures. When the music turns 3/4 the decoder restarts from the start distribution
    # instead of dancing 4/4 figures on: every 3/4 bar gets a 3/4 figure
    with np.errstate(divide="ignore"):
        logA = np.log(
            np.array([[0.5, 0.5, 0, 0], [0.5, 0.5, 0, 0], [0, 0, 0.5, 0.5], [0, 0, 0.5, 0.5]])
        )
    pi = np.full(4, -np.log(4))
    four, three = np.array([True, True, False, False]), np.array([False, False, True, True])
    dec = OnlineDecoder(logA, pi, mode=mode, seed=1)
    got = []
    for t in range(8):
        mask = four if t < 3 else three
        c = dec.commit(t, meter_mask=mask)
        dec.observe(t, np.where(mask, 0.0, -decoding.METER_PENALTY))
        got.append((c.state, bool(mask[c.state])))
    assert all(ok for _, ok in got), got
    assert dec.counts["meter_restart"] == 1
