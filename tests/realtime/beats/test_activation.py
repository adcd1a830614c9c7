"""The learned beat activation: streaming = batch, weights as data, training end to end."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.realtime.beats.activation import (
    DEFAULT_PATH,
    DEFAULT_PATH_LOW_SR,
    N_BANDS,
    SCHEMA_VERSION,
    LearnedActivation,
    default_path,
    features,
)
from learn2dance.realtime.beats.tracker import BeatTracker, make_activation
from learn2dance.realtime.errors import ParameterError


def _weights(ctx=3, hidden=5, seed=0):
    rng = np.random.default_rng(seed)
    return {
        "schema_version": SCHEMA_VERSION,
        "W1": rng.normal(size=(N_BANDS * ctx, hidden)),
        "b1": rng.normal(size=hidden),
        "W2": rng.normal(size=hidden),
        "b2": 0.3,
        "ctx": ctx,
        "calib_k": 0.8,
        "calib_b": -1.0,
    }


def test_streaming_equals_batch_features():
    rng = np.random.default_rng(1)
    d = rng.gamma(0.5, 1.0, size=(50, 48)).astype(np.float32)
    lev = rng.uniform(0.2, 2.0, size=50)
    act = LearnedActivation(_weights())
    stream = np.array([act(d[t], float(lev[t])) for t in range(50)])
    batch = act.batch(features(d, lev, act.ctx))
    np.testing.assert_allclose(stream, batch, rtol=1e-6, atol=1e-9)
    assert stream.min() >= 0.01 and stream.max() <= 0.99
    act.reset()
    assert act(d[0], float(lev[0])) == pytest.approx(stream[0])


def test_bad_weights_are_refused_with_the_reason(tmp_path):
    w = _weights()
    del w["calib_k"]
    with pytest.raises(ParameterError, match="calib_k"):
        LearnedActivation(w)
    w = _weights()
    w["schema_version"] = 99
    with pytest.raises(ParameterError, match="schema_version 99"):
        LearnedActivation(w)
    w = _weights()
    w["W1"] = w["W1"][:-1]
    with pytest.raises(ParameterError, match="do not fit"):
        LearnedActivation(w)
    bad = tmp_path / "x.npz"
    bad.write_bytes(b"not an npz")
    with pytest.raises(ParameterError, match="cannot read"):
        LearnedActivation.load(bad)
    with pytest.raises(ParameterError, match="no file"):
        BeatTracker(44100, activation=str(tmp_path / "missing.npz"))


def test_shipped_weights_load_and_drive_the_tracker():
    assert DEFAULT_PATH.is_file(), "realtime/beats/beat_activation.npz is part of the package"
    assert DEFAULT_PATH_LOW_SR.is_file(), "realtime/beats/beat_activation_22k.npz too"
    assert default_path(22050) == DEFAULT_PATH_LOW_SR and default_path(48000) == DEFAULT_PATH
    act = LearnedActivation.load()
    assert act.ctx >= 1 and act.W1.shape[0] == N_BANDS * act.ctx
    assert make_activation("flux") is None
    bt = BeatTracker(44100)
    assert bt.activation == "learned" and bt._act is not None
    np.testing.assert_array_equal(bt._act.W1, act.W1)
    low = LearnedActivation.load(DEFAULT_PATH_LOW_SR)
    np.testing.assert_array_equal(BeatTracker(22050)._act.W1, low.W1)


def test_training_end_to_end_is_seeded(tmp_path):
    from learn2dance.offline.training.beat_activation import main

    outs = []
    for k in range(2):
        out = tmp_path / f"w{k}.npz"
        rc = main(
            [
                "--no-ballroom",
                "--no-music-cc",
                "--data",
                str(tmp_path / "none"),
                "--synth",
                "3",
                "--ctx",
                "2",
                "--hidden",
                "4",
                "--out",
                str(out),
            ]
        )
        assert rc == 0
        outs.append(LearnedActivation.load(out))
    np.testing.assert_array_equal(outs[0].W1, outs[1].W1)
    assert outs[0].ctx == 2 and outs[0].b1.size == 4
    # the trained weights run in the tracker
    BeatTracker(22050, activation=str(tmp_path / "w0.npz")).process(np.zeros(4096, np.float32))
