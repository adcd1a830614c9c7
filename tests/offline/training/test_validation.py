"""`l2d train` validates the corpus as `l2d corpus check` does before training, and never
writes a model with NaN / infinite arrays.

``chord_corpus`` (also used by the eval tests) writes a tiny corpus: each bar plays its
figure's chord, 1 s bars, 22050 Hz audio, optional motion on a 2-joint skeleton.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from learn2dance.realtime.cli.main import main
from learn2dance.realtime.errors import ModelError
from tests.support.corpora import FAST, chord_corpus


def _train(corpus: Path, out: Path, *extra: str) -> int:
    return main(["train", str(corpus), "-o", str(out), "--no-figure-models", *FAST, *extra])


def test_train_rejects_nan_motion_like_corpus_check(tmp_path, capsys):
    root = chord_corpus(tmp_path / "c", [3, 3], motion=True)
    mf = root / "pieces" / "p1" / "motion.npz"
    with np.load(mf) as z:
        arrs = {k: z[k] for k in z.files}
    arrs["root_pos"][1, 2] = np.nan
    np.savez(mf, **arrs)
    assert main(["corpus", "check", str(root)]) == 1
    check_err = capsys.readouterr().err.strip().split(": error: ", 1)[1]
    out = tmp_path / "m"
    assert main(["train", str(root), "-o", str(out), *FAST]) == 1
    err = capsys.readouterr().err.strip()
    # the same one-line error as `l2d corpus check`, before any training
    assert err == f"l2d train: error: {check_err}"
    assert "p1/motion.npz" in err and "field 'root_pos'" in err and "NaN" in err
    assert not out.exists()


def test_train_rejects_truncated_audio_like_corpus_check(tmp_path, capsys):
    root = chord_corpus(tmp_path / "c", [3, 3])
    wav = root / "pieces" / "p0" / "audio.wav"
    wav.write_bytes(wav.read_bytes()[:1000])
    out = tmp_path / "m"
    assert _train(root, out) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "p0/piece.json" in err and "field 'audio.duration_s'" in err
    assert "the file lasts 0.02 s" in err
    assert not out.exists()


def test_train_refuses_to_write_non_finite_arrays(tmp_path, monkeypatch, capsys):
    import learn2dance.offline.training.train as train_mod

    root = chord_corpus(tmp_path / "c", [3, 3])
    real = train_mod.model_files

    def poisoned(corpus, trained, settings):
        meta, arrays = real(corpus, trained, settings)
        arrays["measure_models"]["means"] = arrays["measure_models"]["means"].copy()
        arrays["measure_models"]["means"][0, 1, 0, 2] = np.nan
        return meta, arrays

    monkeypatch.setattr(train_mod, "model_files", poisoned)
    out = tmp_path / "m"
    assert _train(root, out) == 1
    err = capsys.readouterr().err
    assert "measure_models.npz" in err and "array 'means'" in err and "(0, 1, 0, 2)" in err
    assert not (out / "model.json").exists() and not (out / "measure_models.npz").exists()


def test_check_model_arrays_allows_minus_inf_only_in_log_arrays(tmp_path):
    from learn2dance.offline.training.train import check_model_arrays

    ok = {
        "transitions": {
            "log_A": np.array([[0.0, -np.inf]]),
            "state_log_A": np.array([-np.inf]),
            "counts": np.arange(2),
        }
    }
    check_model_arrays(ok, tmp_path)
    for bad in (
        {"g": {"log_A": np.array([np.nan])}},
        {"g": {"log_A": np.array([np.inf])}},
        {"g": {"means": np.array([1.0, -np.inf])}},
    ):
        with pytest.raises(ModelError, match="refusing to write"):
            check_model_arrays(bad, tmp_path)


def test_train_valid_corpus_still_trains(tmp_path):
    root = chord_corpus(tmp_path / "c", [3, 3])
    out = tmp_path / "m"
    assert _train(root, out) == 0
    meta = json.loads((out / "model.json").read_text())
    assert meta["labels"] == ["A", "B"]
