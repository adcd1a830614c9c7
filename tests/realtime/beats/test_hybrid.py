"""The classic tracker with the network's downbeat evidence (``BeatTracker(downbeats=...)``):
its beats are the classic tracker's, any block size gives the same events, changing the
audio after time t changes nothing reported before t, and the network's evidence reaches
the bar filter (random weights here, the structure holds for any)."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.realtime.beats.synthetic import synth_track
from learn2dance.realtime.beats.tracker import BeatTracker
from learn2dance.realtime.errors import ParameterError
from tests.realtime.beats.test_neural import random_weights


@pytest.fixture(scope="module")
def weights_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("net") / "rand.npz"
    np.savez(p, **random_weights(seed=1))
    return p


@pytest.fixture(scope="module")
def track():
    return synth_track(22050, meter=3, bpm=104, bars=10, seed=5)


def _stream(y, sr, blocks, **kw):
    bt = BeatTracker(sr, **kw)
    ev, i, k = [], 0, 0
    while i < y.shape[0]:
        n = blocks[k % len(blocks)]
        ev += bt.process(y[i : i + n])
        i += n
        k += 1
    return ev, bt


#: the hybrid's bar re-alignment and wait for a beat's own evidence (factory.HYBRID_SETTINGS)
REALIGN = {"bar_realign": 0.002, "bar_realign_irregular": 0.3, "bar_wait_s": 0.01}


def _key(ev):
    return [(e.index, round(e.time_s, 9), e.position, round(e.tempo_bpm, 6)) for e in ev]


def test_beats_equal_the_classic_trackers(track, weights_path):
    classic, _ = _stream(track.y, track.sr, [512])
    hyb, _ = _stream(
        track.y, track.sr, [512], downbeats=weights_path, downbeat_weight=3.0, **REALIGN
    )
    assert [e.time_s for e in hyb] == [e.time_s for e in classic]
    assert len(hyb) > 20


def test_block_size_invariance(track, weights_path):
    kw = dict(downbeats=weights_path, downbeat_weight=3.0, **REALIGN)
    ref, _ = _stream(track.y, track.sr, [512], **kw)
    for blocks in ([64], [4096], [1, 300, 7, 2000, 441]):
        ev, _ = _stream(track.y, track.sr, blocks, **kw)
        assert _key(ev) == _key(ref), blocks


def test_causality(track, weights_path):
    y = track.y.copy()
    kw = dict(downbeats=weights_path, downbeat_weight=3.0, **REALIGN)
    ref, _ = _stream(y, track.sr, [512], **kw)
    cut = int(6.0 * track.sr)
    rng = np.random.default_rng(0)
    y[cut:] = rng.uniform(-0.5, 0.5, y.shape[0] - cut).astype(y.dtype)
    ev, _ = _stream(y, track.sr, [512], **kw)
    before = [e for e in ref if e.reported_s <= cut / track.sr]
    assert before and _key(ev[: len(before)]) == _key(before)


def test_network_evidence_moves_the_bar_filter(track, weights_path):
    """With the accents switched off, the bar positions follow the network's evidence:
    with weight 0 every alignment stays tied (counting on from the first beat), with a
    large weight they differ from that."""
    kw = dict(downbeats=weights_path, accent_weight=0.0)
    flat, _ = _stream(track.y, track.sr, [512], downbeat_weight=0.0, **kw)
    pos = [e.position for e in flat]
    assert pos == [(i % 4) + 1 for i in range(len(pos))]  # meter 4 reported, counting on
    strong, _ = _stream(track.y, track.sr, [512], downbeat_weight=5.0, **kw)
    assert [e.position for e in strong] != pos


def test_factory_realign_settings_are_the_tests():
    from learn2dance.realtime.beats.factory import HYBRID_SETTINGS

    assert {k: HYBRID_SETTINGS[k] for k in REALIGN} == REALIGN


@pytest.mark.parametrize("sr", [22050, 44100, 48000])
def test_the_live_hybrid_declares_at_most_30_ms(sr):
    """The default live tracker's declared latency, its wait for a beat's own evidence
    included, stays within the 30 ms budget (issue 19) at every rate."""
    from learn2dance.realtime.beats.factory import make_live_tracker

    bt = make_live_tracker(sr)
    assert bt._bar_wait == 1
    assert 0.025 < bt.latency_s <= 0.030


def test_reset_and_bad_weights(track, weights_path, tmp_path):
    ev1, bt = _stream(track.y, track.sr, [512], downbeats=weights_path)
    bt.reset()
    ev2 = []
    for i in range(0, track.y.shape[0], 512):
        ev2 += bt.process(track.y[i : i + 512])
    assert _key(ev1) == _key(ev2)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ParameterError):
        BeatTracker(22050, downbeats=bad)


def _lock_index(ev, track) -> int:
    """The first event from which every reported bar position is the track's (events
    after the track's last beat are not counted)."""
    ok = []
    for e in ev:
        if e.time_s > track.beats[-1] + 0.07:
            break
        i = int(np.argmin(np.abs(track.beats - e.time_s)))
        ok.append(abs(track.beats[i] - e.time_s) < 0.07 and e.position == track.positions[i])
    bad = [k for k, v in enumerate(ok) if not v]
    return bad[-1] + 1 if bad else 0


def test_waiting_for_a_beats_own_evidence_reports_it_in_place(track):
    """``bar_wait_s``: the beats are the same, reported one frame later (``latency_s`` says
    so), and the beat whose accents move the bar line is itself reported at its new
    position, so the bar positions are right from an earlier beat on."""
    now, bt0 = _stream(track.y, track.sr, [512], meter=3)
    wait, bt1 = _stream(track.y, track.sr, [512], meter=3, bar_wait_s=0.01)
    assert [e.time_s for e in wait] == [e.time_s for e in now]
    assert bt1.latency_s == pytest.approx(bt0.latency_s + 1.0 / bt0.fps)
    assert min(e.reported_s - e.time_s for e in wait) >= bt1.latency_s - 1e-9
    assert min(e.reported_s - e.time_s for e in now) < bt1.latency_s
    k_now, k_wait = _lock_index(now, track), _lock_index(wait, track)
    assert k_wait < k_now < len(now) - 10
    with pytest.raises(ParameterError):
        BeatTracker(22050, bar_wait_s=0.2)
