"""The network tracker's structural guarantees (they hold for any weights, so these tests
use small random ones): the numpy network run frame by frame equals the whole-sequence
run, streaming equals offline inference on the same frames, any block size gives the same
beats, and changing the audio after time t changes nothing reported before t."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.realtime.beats.logfb import N_FEATURES, LogFilterbankFrontend, file_features
from learn2dance.realtime.beats.network import BeatNetwork
from learn2dance.realtime.beats.neural import NeuralBeatTracker, mono_samples, track_frames
from learn2dance.realtime.beats.synthetic import synth_track
from learn2dance.realtime.errors import ParameterError


def random_weights(seed: int = 0, hidden: int = 16, layers: int = 2) -> dict:
    """Random GRU weights whose output favours "beat" on onsets often enough to emit."""
    rng = np.random.default_rng(seed)
    w = {
        "schema_version": np.int64(1),
        "n_layers": np.int64(layers),
        "mean": np.full(N_FEATURES, 0.5, np.float32),
        "std": np.ones(N_FEATURES, np.float32),
        "out_w": rng.normal(0, 1.0, (3, hidden)).astype(np.float32),
        "out_b": np.array([1.0, 0.0, -0.5], np.float32),
        "meta_json": np.array("{}"),
    }
    n_in = N_FEATURES
    for i in range(layers):
        w[f"l{i}_w_ih"] = rng.normal(0, 0.3, (3 * hidden, n_in)).astype(np.float32)
        w[f"l{i}_w_hh"] = rng.normal(0, 0.3, (3 * hidden, hidden)).astype(np.float32)
        w[f"l{i}_b_ih"] = rng.normal(0, 0.1, 3 * hidden).astype(np.float32)
        w[f"l{i}_b_hh"] = rng.normal(0, 0.1, 3 * hidden).astype(np.float32)
        n_in = hidden
    return w


@pytest.fixture(scope="module")
def weights_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("net") / "rand.npz"
    np.savez(p, **random_weights())
    return p


@pytest.fixture(scope="module")
def track():
    return synth_track(22050, meter=3, bpm=100, bars=10, seed=3)


def _stream(y, sr, blocks, **kw):
    bt = NeuralBeatTracker(sr, **kw)
    ev, i, k = [], 0, 0
    while i < y.shape[0]:
        n = blocks[k % len(blocks)]
        ev += bt.process(y[i : i + n])
        i += n
        k += 1
    return ev


def _key(ev):
    return [(e.index, round(e.time_s, 9), e.position, round(e.tempo_bpm, 9)) for e in ev]


def test_network_step_equals_run_and_bad_weights_are_refused():
    net = BeatNetwork(random_weights(1))
    F = np.random.default_rng(0).random((50, N_FEATURES)).astype(np.float32)
    P = net.run(F)
    net.reset()
    Q = np.array([net.step(f).copy() for f in F])
    assert np.array_equal(P, Q)
    assert np.allclose(P.sum(axis=1), 1.0)
    bad = random_weights(1)
    bad["l1_w_ih"] = bad["l1_w_ih"][:, :5]
    with pytest.raises(ParameterError, match="layer 1"):
        BeatNetwork(bad)
    bad = random_weights(1)
    bad["schema_version"] = np.int64(7)
    with pytest.raises(ParameterError, match="schema_version"):
        BeatNetwork(bad)


def test_streaming_front_end_equals_file_features(track):
    F, E, fps = file_features(track.y, 22050)
    fe = LogFilterbankFrontend(22050)
    rows = []
    for i in range(0, track.y.shape[0], 700):
        fe.push(track.y[i : i + 700], lambda t: rows.append(fe.features.copy()))
    assert fps == pytest.approx(50.0, rel=1e-3)
    assert np.array_equal(np.array(rows[: F.shape[0]]), F)


def test_streaming_equals_offline_on_the_same_frames(track, weights_path):
    ev_s = _stream(track.y, 22050, [512], weights=weights_path)
    ev_o = track_frames(track.y, 22050, weights=weights_path)
    assert len(ev_s) > 5
    assert _key(ev_s) == _key(ev_o)


@pytest.mark.parametrize("blocks", [[64], [4096], [1, 300, 2047, 77]])
def test_block_size_invariance(track, weights_path, blocks):
    ref = _key(_stream(track.y, 22050, [512], weights=weights_path))
    assert _key(_stream(track.y, 22050, blocks, weights=weights_path)) == ref


def test_causality_audio_after_t_changes_nothing_reported_before_t(track, weights_path):
    sr = 22050
    cut = 512 * 600  # a block boundary, ~14 s
    y2 = track.y.copy()
    y2[cut:] = np.random.default_rng(5).normal(0, 0.3, y2.shape[0] - cut).astype(np.float32)
    t_cut = cut / sr
    a = [e for e in _stream(track.y, sr, [512], weights=weights_path) if e.reported_s <= t_cut]
    b = [e for e in _stream(y2, sr, [512], weights=weights_path) if e.reported_s <= t_cut]
    assert len(a) > 3 and _key(a) == _key(b)
    full = _key(_stream(track.y, sr, [512], weights=weights_path))
    assert full != _key(_stream(y2, sr, [512], weights=weights_path))  # the change is seen


def test_stereo_int16_and_nonfinite_input_match_the_offline_path(track, weights_path):
    y = np.stack([track.y, 0.5 * track.y], axis=1)
    y[1000:1100, 0] = np.nan
    y[5000, 1] = np.inf
    ev_s = _stream(y, 22050, [512], channels=2, weights=weights_path)
    ev_o = track_frames(y, 22050, weights=weights_path)
    assert _key(ev_s) == _key(ev_o)
    m = mono_samples(y)
    assert np.isfinite(m).all() and np.abs(m).max() <= 1.0
