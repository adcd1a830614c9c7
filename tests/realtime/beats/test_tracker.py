"""Streaming and accuracy tests of the causal beat tracker on synthetic tracks (exact
ground truth generated here). Tolerances: beats within 20 ms, bar positions right after
4 bars, re-lock within 4 bars after a 15 % tempo jump or a 4 s silence."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.realtime.beats.offline import track_offline
from learn2dance.realtime.beats.synthetic import synth_track
from learn2dance.realtime.beats.tracker import BeatEvent, BeatTracker
from learn2dance.realtime.errors import ParameterError


def run(bt: BeatTracker, y: np.ndarray, block: int) -> list[BeatEvent]:
    ev: list[BeatEvent] = []
    for i in range(0, y.shape[0], block):
        ev += bt.process(y[i : i + block])
    return ev


def match(ev: list[BeatEvent], tr, t_from: float, t_to: float = np.inf):
    """(abs timing errors s, position correct) for events with t_from <= time < t_to,
    inside the ground-truth span (a beat predicted after the music stops is not judged)."""
    err, ok = [], []
    t_to = min(t_to, tr.beats[-1] + 0.2)
    for e in ev:
        if t_from <= e.time_s < t_to:
            j = int(np.argmin(np.abs(tr.beats - e.time_s)))
            err.append(abs(tr.beats[j] - e.time_s))
            ok.append(tr.positions[j] == e.position)
    return np.array(err), np.array(ok, dtype=bool)


@pytest.fixture(scope="module")
def track44():
    return synth_track(44100, meter=4, bpm=120, bars=12, seed=3)


@pytest.fixture(scope="module")
def events44(track44):
    return run(BeatTracker(44100), track44.y, 512)


def test_block_size_invariance(track44, events44):
    hop_s = 441 / 44100
    for block in (64, 4096, 1000):
        ev = run(BeatTracker(44100), track44.y, block)
        assert len(ev) == len(events44), block
        t = np.array([e.time_s for e in ev])
        t0 = np.array([e.time_s for e in events44])
        assert np.max(np.abs(t - t0)) <= hop_s + 1e-9, block
        assert [e.position for e in ev] == [e.position for e in events44]
        # reported no earlier than the beat's frame, no later than one block after it
        for e in ev:
            assert e.reported_s - e.time_s <= block / 44100 + 0.05


def test_reset_and_no_leak_between_files(track44, events44):
    bt = BeatTracker(44100)
    other = synth_track(44100, meter=3, bpm=84, bars=6, seed=9)
    run(bt, other.y, 512)
    assert bt.meter == 3
    bt.reset()
    ev = run(bt, track44.y, 512)
    assert [(e.time_s, e.position, e.tempo_bpm) for e in ev] == [
        (e.time_s, e.position, e.tempo_bpm) for e in events44
    ]
    bt.reset()
    ev2 = run(bt, track44.y, 512)
    assert [(e.time_s, e.confidence) for e in ev2] == [(e.time_s, e.confidence) for e in ev]


def test_accuracy_tempo_and_bars(track44, events44):
    bar_s = 4 * 0.5
    err, ok = match(events44, track44, track44.beats[0] + 4 * bar_s)
    assert err.size >= 4 * 7
    assert np.all(err <= 0.02)
    assert np.all(ok)
    assert abs(events44[-1].tempo_bpm - 120.0) < 2.0
    e = events44[-1]
    assert e.next_beat_s == pytest.approx(e.time_s + 0.5, abs=0.02)
    assert e.next_downbeat_s > e.time_s


def test_waltz_meter_estimated_and_given():
    tr = synth_track(44100, meter=3, bpm=88, bars=10, seed=4)
    for meter in (None, 3):
        bt = BeatTracker(44100, meter=meter)
        ev = run(bt, tr.y, 512)
        assert bt.meter == 3
        bar_s = 3 * 60 / 88
        err, ok = match(ev, tr, tr.beats[0] + 4 * bar_s)
        assert np.all(err <= 0.02) and np.all(ok)


@pytest.mark.parametrize("factor", [1.15, 0.85])
def test_relock_after_tempo_jump(factor):
    tr = synth_track(44100, meter=4, bpm=120, bars=16, jump_bar=6, jump_factor=factor, seed=5)
    ev = run(BeatTracker(44100), tr.y, 512)
    bar_after = 4 * 60 / (120 * factor)
    t_ok = tr.events["jump_s"] + 4 * bar_after
    err, ok = match(ev, tr, t_ok)
    assert err.size >= 8
    assert np.all(err <= 0.02) and np.all(ok)
    assert abs(ev[-1].tempo_bpm - 120 * factor) < 3.0


def test_silence_gap_holds_tempo_and_recovers():
    tr = synth_track(44100, meter=4, bpm=110, bars=14, silence_bar=6, silence_s=4.0, seed=6)
    bt = BeatTracker(44100)
    a, z = tr.events["silence"]
    ev = []
    tempo_in_gap = None
    for i in range(0, tr.y.shape[0], 512):
        ev += bt.process(tr.y[i : i + 512])
        if tempo_in_gap is None and i / 44100 > a + 3.0:
            tempo_in_gap = bt.tempo_bpm
            assert bt.predict()[0] > i / 44100  # still predicting ahead
    assert tempo_in_gap is not None and abs(tempo_in_gap - 110) < 3
    assert not any(a + 0.1 < e.time_s < z - 0.1 for e in ev)  # no beats in the silence
    bar_s = 4 * 60 / 110
    err, ok = match(ev, tr, z + 4 * bar_s)
    assert err.size >= 8
    assert np.all(err <= 0.02) and np.all(ok)


def _click_track(sr: int, bpm: float, dur_s: float = 14.0) -> tuple[np.ndarray, np.ndarray]:
    """Identical 10 ms noise bursts on the beats, exact zeros between: (y, beat times)."""
    rng = np.random.default_rng(1)
    beats = np.arange(0.25, dur_s, 60.0 / bpm)
    y = np.zeros(int((dur_s + 0.5) * sr), np.float32)
    n = int(0.01 * sr)
    burst = (rng.standard_normal(n) * np.exp(-np.arange(n) / (0.003 * sr))).astype(np.float32)
    for b in beats:
        k = int(round(b * sr))
        y[k : k + n] += 0.5 * burst
    return y, beats


@pytest.mark.parametrize("meter", [None, 3])
def test_bar_position_counts_on_without_accent_evidence(meter):
    """With nothing to tell the downbeat (the first beats of a song; identical clicks) the
    bar filter's belief is a tie: the reported positions must count on (1, 2, 3, ...), not
    report every beat as a downbeat (which made the live engine dance 1-beat bars at the
    start of songs)."""
    y, _ = _click_track(44100, 120.0, dur_s=6.0)
    ev = run(BeatTracker(44100, meter=meter), y, 512)
    pos = [e.position for e in ev[:3]]
    assert len(pos) == 3 and pos == [1, 2, 3], pos


@pytest.mark.parametrize("bpm", [70.0, 120.0])
def test_click_track_with_digital_silence_between_clicks(bpm):
    """A metronome / gated drum machine: 10 ms noise bursts on the beats and exact zeros
    between them. The quiet between two clicks is not a silence gap: beats must come, on
    the clicks, online and offline (before the gap bridge the online tracker reported
    none on a 12 s click track at 120 BPM)."""
    sr = 44100
    y, beats = _click_track(sr, bpm)
    for est in (
        np.array([e.time_s for e in run(BeatTracker(sr), y, 512)]),
        track_offline(y, sr).beats,
    ):
        late = est[est > 5.0]
        assert late.size >= 0.9 * np.sum(beats > 5.0)
        d = np.min(np.abs(late[:, None] - beats[None, :]), axis=1)
        assert np.all(d <= 0.02), d.max()


def test_nonfinite_and_clipped_samples_recover():
    tr = synth_track(44100, meter=4, bpm=120, bars=12, seed=7)
    y = tr.y.copy()
    y[44100 * 3 : 44100 * 3 + 2048] = np.nan
    y[44100 * 4 : 44100 * 4 + 700] = np.inf
    y[44100 * 5 : 44100 * 5 + 700] = -np.inf
    y[44100 * 6 : 44100 * 7] *= 30.0  # heavy clipping
    bt = BeatTracker(44100)
    ev = run(bt, y, 512)
    for e in ev:
        assert np.isfinite(
            [e.time_s, e.confidence, e.tempo_bpm, e.next_beat_s, e.next_downbeat_s]
        ).all()
    assert np.isfinite(bt.predict()).all()
    err, ok = match(ev, tr, 9.0)
    assert err.size >= 6 and np.all(err <= 0.02) and np.all(ok)
    # int16 input is accepted and scaled
    ev16 = run(BeatTracker(44100), (tr.y * 32767).astype(np.int16), 512)
    assert len(ev16) > 10


def test_stereo_48k_and_22k():
    tr = synth_track(48000, meter=4, bpm=126, bars=10, stereo=True, seed=8)
    bt = BeatTracker(48000, channels=2)
    ev = run(bt, tr.y, 480)
    err, ok = match(ev, tr, tr.beats[0] + 4 * 4 * 60 / 126)
    assert err.size > 10 and np.all(err <= 0.02) and np.all(ok)
    tr = synth_track(22050, meter=3, bpm=92, bars=10, seed=2)
    ev = run(BeatTracker(22050), tr.y, 256)
    err, ok = match(ev, tr, tr.beats[0] + 4 * 3 * 60 / 92)
    assert err.size > 10 and np.all(err <= 0.02) and np.all(ok)


def test_mid_song_start():
    tr = synth_track(44100, meter=4, bpm=128, bars=14, start_s=5.3, seed=11)
    ev = run(BeatTracker(44100), tr.y, 512)
    err, ok = match(ev, tr, tr.beats[0] + 4 * 4 * 60 / 128)
    assert err.size > 10 and np.all(err <= 0.02) and np.all(ok)


def test_predict_set_meter_tempo_hint_and_errors(track44):
    bt = BeatTracker(44100)
    run(bt, track44.y[: 44100 * 8], 512)
    nb, nd = bt.predict()
    now = 8.0
    assert now - 0.05 < nb <= now + 0.55
    assert nb <= nd <= nb + 4 * 0.5 + 0.05
    bt.set_meter(3)
    assert bt.meter == 3
    bt.tempo_hint(120.0)
    assert bt.locked
    with pytest.raises(ParameterError):
        bt.set_meter(5)
    with pytest.raises(ParameterError):
        BeatTracker(44100, meter=7)
    with pytest.raises(ParameterError):
        BeatTracker(44100, channels=2).process(np.zeros((512, 3), np.float32))
    assert BeatTracker(44100).process(np.zeros(0, np.float32)) == []


def test_offline_mode_matches_ground_truth():
    tr = synth_track(44100, meter=3, bpm=96, bars=10, seed=12)
    res = track_offline(tr.y, tr.sr)
    assert res.meter == 3
    assert abs(res.tempo_bpm - 96) < 1.5
    d = np.abs(res.beats[:, None] - tr.beats[None, :]).min(axis=1)
    assert np.mean(d <= 0.02) > 0.95
    dd = np.abs(res.downbeats[:, None] - tr.beats[tr.positions == 1][None, :]).min(axis=1)
    assert np.mean(dd <= 0.02) > 0.9


def test_tempo_prior_from_bars():
    from learn2dance.realtime.beats.tracker import tempo_prior_from_bars

    # waltz bars at 87 BPM +- 2 %, one broken bar ignored
    rng = np.random.default_rng(0)
    d = 3 * 60.0 / (87.0 * (1 + 0.02 * rng.standard_normal(200)))
    t = tempo_prior_from_bars(np.append(d, 0.0), 3)
    assert abs(t["median"] - 87.0) < 1.0 and t["n"] == 200
    assert t["p10"] < t["median"] < t["p90"]
    assert t["prior_octaves"] == 0.3  # narrow spread -> the floor
    # mixed tempi 70..140 BPM (4/4): a wider prior, capped at the default 0.8
    d2 = 4 * 60.0 / rng.uniform(70, 140, 300)
    t2 = tempo_prior_from_bars(d2, np.full(300, 4))
    assert 0.3 < t2["prior_octaves"] <= 0.8 and 90 < t2["prior_bpm"] < 115
    # half bars (a 2-beat figure in 4/4) read as double tempo from bar durations; the
    # labelled beat intervals give the true tempo, and the robust spread ignores outliers
    d3 = np.r_[np.full(90, 2.0), np.full(10, 1.0)]  # 4/4 at 120 BPM, 10 half bars
    assert tempo_prior_from_bars(d3, 4)["prior_octaves"] == 0.3
    t3 = tempo_prior_from_bars(d3, 4, beat_intervals_s=np.full(380, 0.5))
    assert t3["p90"] == 120.0 and t3["n"] == 380
    assert tempo_prior_from_bars(np.array([]), 3) is None
    assert tempo_prior_from_bars(np.array([np.nan, -1.0]), 3) is None


@pytest.mark.parametrize("bpm", [60.0, 72.0])
def test_model_tempo_prior_keeps_the_trained_metrical_level(bpm):
    """A slow 3/4 track with accented off-beat hi-hats: centred on the tempo a model was
    trained at (here the true tempo +5 %), the tracker reports that level, online and
    offline, instead of any other (the generic prior at 110 BPM may prefer the double)."""
    tr = synth_track(22050, meter=3, bpm=bpm, bars=16, seed=1, syncopation=True)
    kw = {"tempo_prior_bpm": bpm * 1.05, "tempo_prior_octaves": 0.3}
    bt = BeatTracker(22050, meter=3, **kw)
    ev = []
    for i in range(0, tr.y.shape[0], 512):
        ev += bt.process(tr.y[i : i + 512])
    b = np.array([e.time_s for e in ev])
    est = 60.0 / np.median(np.diff(b[b.size // 2 :]))
    assert abs(est / bpm - 1) < 0.03, est
    off = track_offline(tr.y, 22050, meter=3, **kw)
    assert abs(off.tempo_bpm / bpm - 1) < 0.03, off.tempo_bpm
    with pytest.raises(ParameterError):
        BeatTracker(22050, tempo_prior_octaves=0.0)
    with pytest.raises(ParameterError):
        BeatTracker(22050, tempo_prior_bpm=300.0)


def test_short_quiet_stretch_carries_no_beat_evidence():
    """A quiet stretch shorter than the bridge (a pause, a zeroed NaN burst) counts as
    sound but must not argue against the beats inside it: the beat belief after it is
    exactly the one a tracker that only predicts through it (silence) ends with. Before,
    its near-zero activation penalised every hypothesis with a beat in the stretch."""
    import copy

    sr = 44100
    tr = synth_track(sr, meter=4, bpm=120, bars=8, seed=3)
    bt = BeatTracker(sr)
    hop = 441  # one analysis frame per block at 44.1 kHz
    k = int(6.0 * sr) // hop
    for i in range(k):
        bt.process(tr.y[i * hop : (i + 1) * hop])
    # start the pause right after a comb refresh so none falls inside it
    while bt._acf_n % bt._comb_every != 1:
        bt.process(tr.y[k * hop : (k + 1) * hop])
        k += 1
    silent = copy.deepcopy(bt)
    silent._bridge_frames = 0  # the same stretch as silence: prediction only
    zeros = np.zeros(hop, np.float32)
    for _ in range(12):  # 0.12 s of digital zeros after the window has emptied
        bt.process(zeros)
        silent.process(zeros)
    assert bt._quiet_frames > 0 and bt._sound_frames > silent._sound_frames  # bridged
    a = bt._fwd / bt._fwd.sum()
    b = silent._fwd / silent._fwd.sum()
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("cut_s", [0.242, 0.245])
def test_offline_click_track_beats_kept_and_never_before_the_start(cut_s):
    """A click track cut so its first click is at the file's start: every click is a
    beat and none is dated before 0 s. Before, the onset-delay correction dated the first
    beat at -0.008 s (cut 0.245), and a beat whose phase-0 frame fell one frame before a
    click (a quiet frame) was dropped, losing every beat of the track (cut 0.242)."""
    sr = 44100
    y, clicks = _click_track(sr, 120.0, dur_s=8.0)
    y = y[int(cut_s * sr) :]
    clicks = clicks - cut_s
    res = track_offline(y, sr)
    assert res.beats.size >= 14 and res.beats.min() >= 0.0
    assert np.all(np.asarray(res.downbeats) >= 0.0)
    late = res.beats[res.beats > 0.4]
    d = np.min(np.abs(late[:, None] - clicks[None, :]), axis=1)
    assert np.all(d <= 0.02), d.max()


def _bar_positions(evidence: np.ndarray, irregular=(), **kw) -> np.ndarray:
    """Reported positions of the bar filter fed one downbeat log-LR per beat (3/4);
    ``irregular``: the beats whose interval was irregular."""
    from learn2dance.realtime.beats.tracker import _BarFilter

    f = _BarFilter((3,), **kw)
    out = []
    for i, dn in enumerate(evidence):
        if i:
            f.advance(i in irregular)
        out.append(f.position()[1])
        f.update(float(dn), 0.0)
        f.position(same_beat=True)
    return np.array(out)


def test_bar_position_hysteresis_no_flip_flop_and_still_realigns():
    """Two near-equal bar alignments must not alternate beat by beat (each swap is a bar
    of the wrong length that the live engine has to dance): the default filter swaps
    alignment under noisy accent evidence at most half as often as the old arg-max rule
    (hold_ratio=1), with no loss of accuracy, and still follows a real downbeat shift
    within 4 bars."""
    for seed in range(3):
        rng = np.random.default_rng(seed)
        truth = np.arange(300) % 3 == 0
        ev = 0.6 * truth + rng.normal(0.0, 1.0, truth.size)  # weak, noisy accents
        new, old = _bar_positions(ev), _bar_positions(ev, hold_ratio=1.0)
        jumps = [int(np.sum(p[1:] != p[:-1] % 3 + 1)) for p in (new, old)]
        assert jumps[0] <= jumps[1] / 2, (seed, jumps)
        acc = [float(np.mean((p == 1) == truth)) for p in (new, old)]
        assert acc[0] >= acc[1] - 0.01, (seed, acc)
    ev = np.where(np.arange(300) % 3 == 0, 1.5, -0.75)
    ev[150:] = np.where(np.arange(150, 300) % 3 == 1, 1.5, -0.75)  # the downbeat moves
    p = _bar_positions(ev)
    wrong = [i for i in range(150, 300) if (p[i] == 1) != (i % 3 == 1)]
    assert wrong and max(wrong) < 150 + 12, wrong


def test_bar_realign_holds_through_noise_and_follows_a_skipped_beat():
    """The hybrid's bar re-alignment (0.002 per beat, 0.3 after an irregular interval):
    under weak, noisy accents it swaps alignment less often than the default 0.02 and is
    at least as accurate; when the beat filter skips a beat (the downbeat moves one beat
    earlier in the beat count, and the interval to that beat is irregular) it follows
    within 3 bars, as fast as the default, where without the irregular-interval rule it
    takes longer."""
    low = dict(eps=0.002, eps_irregular=0.3)
    for seed in range(3):
        rng = np.random.default_rng(seed)
        truth = np.arange(300) % 3 == 0
        ev = 0.6 * truth + rng.normal(0.0, 1.0, truth.size)
        new, old = _bar_positions(ev, **low), _bar_positions(ev)
        jumps = [int(np.sum(p[1:] != p[:-1] % 3 + 1)) for p in (new, old)]
        assert jumps[0] < jumps[1], (seed, jumps)
        acc = [float(np.mean((p == 1) == truth)) for p in (new, old)]
        assert acc[0] >= acc[1] - 0.01, (seed, acc)
    truth = np.r_[np.arange(150) % 3 == 0, np.arange(150, 300) % 3 == 1]  # beat 150 skipped
    for seed in range(7, 10):
        rng = np.random.default_rng(seed)
        ev = np.where(truth, 1.0, -0.5) + rng.normal(0.0, 0.5, truth.size)
        lag = []  # beats from the skip to the last wrong downbeat call
        for kw in (dict(irregular=(150,), **low), low, {}):
            p = _bar_positions(ev, **kw)
            wrong = [i for i in range(150, 300) if (p[i] == 1) != truth[i]]
            lag.append(max(wrong) - 150 + 1 if wrong else 0)
        # with the rule: within 3 bars and no slower than the default 0.02 per beat;
        # without it (0.002 after every beat) slower
        assert lag[0] <= min(9, lag[2]) and lag[1] > lag[0], (seed, lag)


def test_irregular_beat_interval_reaches_the_bar_filter():
    """A beat whose interval is outside [1/1.5, 1.5] x the interval before it (a skipped or
    inserted beat) is passed to the bar filter as irregular; bad settings raise."""
    bt = BeatTracker(22050, meter=3, bar_realign=0.001, bar_realign_irregular=0.3)
    flags = []
    advance = bt._bar.advance
    bt._bar.advance = lambda irregular=False: (flags.append(irregular), advance(irregular))
    best = int(np.argmax(bt._fwd))
    for frame in (200, 250, 300, 400, 450, 500, 530, 580):
        bt._emit(frame, best, frame)
    assert flags == [False, False, True, True, False, True, True]
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ParameterError):
            BeatTracker(22050, bar_realign=bad)
        with pytest.raises(ParameterError):
            BeatTracker(22050, bar_realign_irregular=bad)


def test_beat_not_skipped_when_the_followed_state_hops_past_phase_zero():
    """The forward filter's best state can jump across phase 0 to another phase hypothesis
    (phase 0.3): that crossing is still a beat (0.64 periods after the last one), emitted
    at once and dated back to its phase-0 frame, not skipped until the next crossing."""
    sr = 44100
    tr = synth_track(sr, meter=4, bpm=120, bars=6, seed=3)
    bt = BeatTracker(sr, meter=4)
    ss, hop = bt._ss, bt._fe.hop
    events, injected_at = [], None
    for i in range(0, tr.y.shape[0], hop):
        events += bt.process(tr.y[i : i + hop])
        if injected_at is None and i > 4 * sr and bt._last_frac >= 0.94:
            b = int(np.argmax(bt._fwd))
            k = int(ss.tempo_of[b])
            tau = int(ss.intervals[k])
            bt._fwd[:] = 0.0
            bt._fwd[int(ss.first[k]) + int(round(0.3 * tau))] = 1.0
            injected_at = (i + hop) / sr
            n_before = len(events)
    assert injected_at is not None
    # the crossing gives a beat within 3 frames of the hop, dated before it
    new = [e for e in events[n_before:] if e.reported_s <= injected_at + 3 * hop / sr + 512 / sr]
    assert new, "the beat crossed by the hop was skipped"
    assert new[0].time_s < injected_at
    # and the stream has no gap longer than 1.6 beat periods after the lock
    t = np.array([e.time_s for e in events if e.time_s > 2.0])
    assert np.diff(t).max() < 1.6 * 0.5
