"""The network tracker (shipped weights) on synthetic tracks with exact ground truth: beats
within 30 ms (frames are 20 ms) and bar positions right after 4 bars, meter estimated and
given, re-lock after a 15 % tempo jump, silence hold, click tracks with digital silence,
non-finite and clipped input, predictions, reset and the setters."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.realtime.beats.network import DEFAULT_PATH
from learn2dance.realtime.beats.neural import NeuralBeatTracker
from learn2dance.realtime.beats.synthetic import synth_track
from learn2dance.realtime.errors import ParameterError

TOL = 0.03


def run(bt, y, block=512):
    ev = []
    for i in range(0, y.shape[0], block):
        ev += bt.process(y[i : i + block])
    return ev


def match(ev, tr, t_from, t_to=np.inf):
    err, ok = [], []
    t_to = min(t_to, tr.beats[-1] + 0.2)
    for e in ev:
        if t_from <= e.time_s < t_to:
            j = int(np.argmin(np.abs(tr.beats - e.time_s)))
            err.append(abs(tr.beats[j] - e.time_s))
            ok.append(tr.positions[j] == e.position)
    return np.array(err), np.array(ok, dtype=bool)


def test_weights_are_shipped_and_say_what_trained_them():
    from learn2dance.realtime.beats.network import BeatNetwork

    net = BeatNetwork.load(DEFAULT_PATH)
    assert net.meta["train_items"] and net.meta["dev_items"]
    assert not set(net.meta["train_items"]) & set(net.meta["dev_items"])
    assert not any("_test_" in n for n in net.meta["train_items"] + net.meta["dev_items"])


@pytest.mark.parametrize("sr", [22050, 44100])
def test_accuracy_tempo_bars_and_latency(sr):
    tr = synth_track(sr, meter=4, bpm=120, bars=14, seed=3)
    bt = NeuralBeatTracker(sr)
    ev = run(bt, tr.y)
    err, ok = match(ev, tr, tr.beats[0] + 4 * 2.0)
    assert err.size >= 30
    assert np.mean(err <= TOL) >= 0.95 and np.mean(ok) >= 0.95
    assert bt.meter == 4 and abs(ev[-1].tempo_bpm - 120) < 4
    assert bt.latency_s <= 0.030
    lat = np.array([e.reported_s - e.time_s for e in ev])
    assert np.all(lat <= bt.latency_s + 512 / sr + 0.2 * 0.5 + 1e-9)


@pytest.mark.parametrize("meter", [None, 3])
def test_waltz_meter_estimated_and_given(meter):
    tr = synth_track(22050, meter=3, bpm=90, bars=16, seed=4)
    bt = NeuralBeatTracker(22050, meter=meter)
    ev = run(bt, tr.y)
    err, ok = match(ev, tr, tr.beats[0] + 4 * 2.0)
    assert bt.meter == 3
    assert np.mean(err <= TOL) >= 0.95 and np.mean(ok) >= 0.9


@pytest.mark.parametrize("factor", [1.15, 0.87])
def test_relock_after_tempo_jump(factor):
    tr = synth_track(22050, meter=4, bpm=120, bars=18, jump_bar=6, jump_factor=factor, seed=5)
    ev = run(NeuralBeatTracker(22050), tr.y)
    bar_after = 4 * 60 / (120 * factor)
    err, ok = match(ev, tr, tr.events["jump_s"] + 4 * bar_after)
    assert err.size >= 8
    assert np.mean(err <= TOL) >= 0.9 and np.mean(ok) >= 0.9
    assert abs(ev[-1].tempo_bpm - 120 * factor) < 5.0


def test_silence_gap_holds_tempo_and_recovers():
    tr = synth_track(22050, meter=4, bpm=110, bars=16, silence_bar=6, silence_s=4.0, seed=6)
    bt = NeuralBeatTracker(22050)
    a, z = tr.events["silence"]
    ev, tempo_in_gap = [], None
    for i in range(0, tr.y.shape[0], 512):
        ev += bt.process(tr.y[i : i + 512])
        if tempo_in_gap is None and i / 22050 > a + 3.0:
            tempo_in_gap = bt.tempo_bpm
            assert bt.predict()[0] > i / 22050 - 0.05  # still predicting ahead
    assert tempo_in_gap is not None and abs(tempo_in_gap - 110) < 4
    assert not any(a + 0.1 < e.time_s < z - 0.1 for e in ev)  # no beats in the silence
    err, ok = match(ev, tr, z + 4 * 4 * 60 / 110)
    assert err.size >= 8
    assert np.mean(err <= TOL) >= 0.9 and np.mean(ok) >= 0.9


@pytest.mark.parametrize("bpm", [70.0, 120.0])
def test_click_track_with_digital_silence_between_clicks(bpm):
    sr = 22050
    rng = np.random.default_rng(1)
    beats = np.arange(0.25, 14.0, 60.0 / bpm)
    y = np.zeros(int(14.5 * sr), np.float32)
    n = int(0.01 * sr)
    burst = (rng.standard_normal(n) * np.exp(-np.arange(n) / (0.003 * sr))).astype(np.float32)
    for b in beats:
        k = int(round(b * sr))
        y[k : k + n] += 0.5 * burst
    est = np.array([e.time_s for e in run(NeuralBeatTracker(sr), y)])
    late = est[est > 5.0]
    assert late.size >= 0.9 * np.sum(beats > 5.0)
    d = np.min(np.abs(late[:, None] - beats[None, :]), axis=1)
    assert np.mean(d <= TOL) >= 0.9


def test_nonfinite_and_clipped_samples_recover():
    tr = synth_track(22050, meter=4, bpm=120, bars=14, seed=7)
    y = tr.y.copy()
    y[22050 * 3 : 22050 * 3 + 2048] = np.nan
    y[22050 * 6 : 22050 * 6 + 500] = np.inf
    y[22050 * 8 : 22050 * 9] *= 50.0  # hard clipping for 1 s
    ev = run(NeuralBeatTracker(22050), y)
    assert all(np.isfinite(e.time_s) and np.isfinite(e.tempo_bpm) for e in ev)
    err, ok = match(ev, tr, 12.0)
    assert err.size >= 8 and np.mean(err <= TOL) >= 0.9


def test_predictions_reset_and_setters():
    tr = synth_track(22050, meter=4, bpm=120, bars=10, seed=8)
    bt = NeuralBeatTracker(22050)
    ev = run(bt, tr.y[: 22050 * 12])
    nb, nd = bt.predict()
    now = 12.0
    assert now - 0.05 < nb <= now + 0.55 and nb <= nd <= nb + 4 * 0.5 + 1e-6
    e = ev[-1]
    assert e.next_beat_s == pytest.approx(e.time_s + 60.0 / e.tempo_bpm)
    bt.reset()
    assert [x.time_s for x in run(bt, tr.y[: 22050 * 12])] == [x.time_s for x in ev]
    bt.set_meter(3)
    assert bt.meter == 3
    bt.set_meter(None)
    bt.tempo_hint(100.0)
    with pytest.raises(ParameterError):
        bt.set_meter(5)
    with pytest.raises(ParameterError):
        bt.tempo_hint(float("nan"))
    with pytest.raises(ParameterError):
        NeuralBeatTracker(22050, meter=7)
    with pytest.raises(ParameterError):
        bt.process(np.zeros((10, 3), np.float32))
