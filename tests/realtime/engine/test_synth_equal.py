"""With a look-ahead of at least the whole piece, the live engine's figures equal the
offline synthesis (`l2d synth`'s own functions: offline.synth.track_bars + decode_units)
on the same audio, mode and seed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from learn2dance.realtime.audio.sources import ArraySource
from learn2dance.realtime.beats.synthetic import synth_track
from learn2dance.realtime.choreography.cscc import FeatureSettings
from learn2dance.realtime.choreography.model import DanceModel
from learn2dance.realtime.choreography.scoring import MeasureScorer
from learn2dance.realtime.engine.engine import Engine, EngineConfig
from tests.support.fakes import FakeGenerator, RecordingSink

SR = 22050


def random_dance_model(n=7, seed=0) -> DanceModel:
    rng = np.random.default_rng(seed)
    S, M, D = 3, 2, 36
    tm = np.full((n, S, S), -np.inf)
    for i in range(S):
        for k in (i, i + 1, i + 2):
            if k < S:
                tm[:, i, k] = 0.0
    tm -= np.log(np.exp(tm).sum(axis=2, keepdims=True))
    ls = np.full((n, S), -np.inf)
    ls[:, 0] = 0.0
    scorer = MeasureScorer(
        means=rng.normal(0, 1.0, (n, S, M, D)),
        covars=rng.uniform(0.5, 2.0, (n, S, M, D)),
        log_weights=np.log(np.full((n, S, M), 1.0 / M)),
        log_transmat=tm,
        log_startprob=ls,
        feat_mean=np.zeros(D),
        feat_std=np.full(D, 10.0),
    )
    A = rng.random((n, n))
    A[rng.random((n, n)) < 0.5] = 0
    A[np.arange(n), (np.arange(n) + 1) % n] = 1
    A /= A.sum(axis=1, keepdims=True)
    with np.errstate(divide="ignore"):
        logA = np.log(A)
    labels = [f"F{i}" for i in range(n)]
    return DanceModel(
        path=Path("random"),
        meta={"meter": 3, "figures": {lab: [lab, 1, 1] for lab in labels}},
        labels=labels,
        features=FeatureSettings(),
        scorer=scorer,
        log_A=logA,
        log_start=np.full(n, -np.log(n)),
        groups=rng.random((n, n)) < 0.4,
    )


def random_trigram_model(n=7, seed=0) -> DanceModel:
    """random_dance_model with a trigram transition model (expanded states) fitted on
    random walks of its bigram."""
    import dataclasses

    from learn2dance.offline.training.transitions import NGramModel

    dm = random_dance_model(n, seed)
    rng = np.random.default_rng(seed + 1)
    A = np.exp(dm.log_A)
    seqs = []
    for _ in range(12):
        s = [int(rng.integers(n))]
        for _ in range(30):
            s.append(int(rng.choice(n, p=A[s[-1]])))
        seqs.append([dm.labels[i] for i in s])
    ng = NGramModel(dm.labels, n=3).fit(seqs)
    ex = ng.expanded()
    return dataclasses.replace(
        dm,
        log_A=ng.log_A_,
        log_start=ng.log_start_,
        state_label=np.asarray(ex["state_label"], np.intp),
        state_log_A=ex["log_A"],
        state_log_start=ex["log_start"],
    )


@pytest.fixture(scope="module")
def track():
    return synth_track(SR, meter=3, bpm=126.0, bars=18, lead_in_s=0.3, seed=5)


@pytest.mark.parametrize("order", [2, 3])
@pytest.mark.parametrize("mode,seed", [("best", 0), ("likely", 3), ("exchangeable", 4)])
def test_full_lookahead_equals_synth(track, mode, seed, order):
    from learn2dance.offline.synthesis.synth import decode_units, track_bars

    dm = random_dance_model() if order == 2 else random_trigram_model()
    y = np.asarray(track.y, np.float32)
    bars = track_bars(y, SR, 3)
    ref = decode_units(dm, y, SR, bars, mode, seed)
    model = dm
    sink = RecordingSink()
    eng = Engine(
        model,
        [sink],
        EngineConfig(mode=mode, seed=seed, lookahead=10_000),
        generator=FakeGenerator(),
    )
    st = eng.run(ArraySource(y, SR, block_size=512, speed=0))
    got = [f["label"] for f in st["figures"]]
    starts = np.array([f["t"] for f in st["figures"]])
    assert got == ref
    # with look-ahead, BarInfo.next_label is the figure actually committed for the next bar
    dec = [b for b in sink.bars if not b.extra["hold"]]
    assert [b.label for b in dec] == ref
    assert [b.next_label for b in dec[:-1]] == ref[1:] and dec[-1].next_label == eng.hold_label
    assert not any(b.extra["next_is_prediction"] for b in dec)
    np.testing.assert_allclose(starts, bars[:-1], atol=1e-4)
    # and a short look-ahead still only performs allowed transitions
    eng2 = Engine(
        model, [], EngineConfig(mode=mode, seed=seed, lookahead=1), generator=FakeGenerator()
    )
    st2 = eng2.run(ArraySource(y, SR, block_size=512, speed=0))
    idx = [dm.labels.index(f["label"]) for f in st2["figures"]]
    assert len(idx) == len(ref)
    assert all(np.isfinite(dm.log_A[a, b]) for a, b in zip(idx[:-1], idx[1:], strict=True))


def test_streaming_scores_equal_batch_scores(track):
    """The engine's per-block CSCC + forward scores equal bar_cscc + score_bar."""
    from learn2dance.realtime.choreography.cscc import bar_cscc, context_samples
    from learn2dance.realtime.engine.streaming_features import StreamingBarScorer

    dm = random_dance_model()
    y = np.asarray(track.y, np.float32)
    sbs = StreamingBarScorer(dm.scorer, dm.features)
    hist = {"y": y}

    def seg(a, b):
        a = max(a, 0)
        b = min(b, hist["n"])
        return y[a:b], a

    ctx = context_samples(dm.features)
    t0, t1 = 2.0, 3.4
    n = 0
    sbs_started = False
    while n < int((t1 + 0.3) * SR):
        n += 512
        hist["n"] = n
        sbs.push(seg, n)
        if not sbs_started and n / SR > t0 + 0.5:
            sbs.begin_bar(t0)
            sbs_started = True
    score, feats = sbs.end_bar(t1, seg, n)
    a = int(t0 * SR) - ctx
    F = bar_cscc(y[a:n], SR, dm.features, segment_start_s=a / SR, bar_start_s=t0, bar_end_s=t1)
    np.testing.assert_allclose(feats, F, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(score, dm.scorer.score_bar(F), rtol=1e-9, atol=1e-6)


def test_streaming_scores_with_unfinished_tail_then_next_bar(track):
    """A bar ended as soon as its end time is reached (its last frames are not final yet,
    computed from the audio there is), then the next bar, ended with audio beyond it: the
    next bar's features and scores must be the final ones (bar_cscc + score_bar on the
    whole audio), i.e. the provisional frames of the first bar's tail never leak."""
    from learn2dance.realtime.choreography.cscc import bar_cscc, context_samples
    from learn2dance.realtime.engine.streaming_features import StreamingBarScorer

    dm = random_dance_model()
    y = np.asarray(track.y, np.float32)
    sbs = StreamingBarScorer(dm.scorer, dm.features)
    state = {"n": 0}

    def seg(a, b):
        a = max(a, 0)
        b = min(b, state["n"])
        return y[a:b], a

    def feed(until: int) -> None:
        while state["n"] < until:
            state["n"] += 512
            sbs.push(seg, state["n"])

    ctx = context_samples(dm.features)
    t0, t1, t2 = 2.0, 3.4, 4.7
    feed(int(t0 * SR))
    sbs.begin_bar(t0)
    feed(int(t1 * SR))  # the bar's end just reached: its tail is provisional
    score1, feats1 = sbs.end_bar(t1, seg, state["n"])
    assert np.all(np.isfinite(feats1)) and feats1.shape[0] > 40
    np.testing.assert_allclose(score1, dm.scorer.score_bar(feats1), rtol=1e-9, atol=1e-6)
    sbs.begin_bar(t1)
    feed(int((t2 + 0.3) * SR))
    score2, feats2 = sbs.end_bar(t2, seg, state["n"])
    a = int(t1 * SR) - ctx
    F = bar_cscc(
        y[a : state["n"]], SR, dm.features, segment_start_s=a / SR, bar_start_s=t1, bar_end_s=t2
    )
    np.testing.assert_allclose(feats2, F, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(score2, dm.scorer.score_bar(F), rtol=1e-9, atol=1e-6)
