"""`l2d eval` on mixed-meter corpora: folds stratified by meter when the shuffled split
would leave a meter out of some fold's training data, and a warning (stderr + JSON) when
test bars carry bar units or meters their training data never saw."""

from __future__ import annotations

import json

import numpy as np

from learn2dance.offline.evaluation.choreography import fold_split
from learn2dance.realtime.cli.main import main
from tests.support.corpora import FAST, chord_corpus


def _old_split(ids: list[str], folds: int, seed: int) -> list[list[str]]:
    perm = np.random.default_rng(seed).permutation(len(ids))
    return [[ids[i] for i in part] for part in np.array_split(perm, folds)]


def test_fold_split_keeps_the_shuffled_split_when_every_fold_sees_every_meter():
    ids = [f"p{i}" for i in range(12)]
    for seed in range(10):
        for k in (2, 3, 5):
            # one meter (the ballroom imports): exactly the shuffled split, always
            assert fold_split(ids, k, seed, [3] * 12) == (_old_split(ids, k, seed), "shuffled")
            meters = [3, 4] * 6
            folds, how = fold_split(ids, k, seed, meters)
            if how == "shuffled":
                assert folds == _old_split(ids, k, seed)
            for part in folds:  # no meter ever entirely in one test fold
                assert {meters[ids.index(i)] for i in ids if i not in part} == {3, 4}


def test_eval_stratifies_folds_by_meter(tmp_path, capsys):
    # seed 1: the shuffled split is {p0, p1} / {p2, p3}: both 4/4 pieces in one test fold
    assert _old_split(["p0", "p1", "p2", "p3"], 2, 1) == [["p0", "p1"], ["p2", "p3"]]
    root = chord_corpus(tmp_path / "c", [3, 3, 4, 4])
    out = tmp_path / "e.json"
    rc = main(["eval", str(root), "--folds", "2", "--seed", "1", "--json", str(out), *FAST])
    assert rc == 0
    r = json.loads(out.read_text())
    assert r["fold_split"] == "stratified_by_meter"
    meter = {"p0": 3, "p1": 3, "p2": 4, "p3": 4}
    for fd in r["fold_details"]:
        assert sorted(meter[p] for p in fd["test_pieces"]) == [3, 4]
        assert fd["unseen_in_training"]["bars"] == 0
    assert r["warnings"] == [] and r["unseen_in_training"]["bars"] == 0
    assert "warning" not in capsys.readouterr().err
    # the music tells the figures apart once every meter is trained on
    assert r["recognition_rate"] > 0.5


def test_eval_warns_when_a_test_fold_has_unseen_meter_and_labels(tmp_path, capsys):
    root = chord_corpus(tmp_path / "c", [3, 3, 3, 4])  # one 4/4 piece: unavoidable
    out = tmp_path / "e.json"
    assert main(["eval", str(root), "--folds", "2", "--json", str(out), *FAST]) == 0
    err = capsys.readouterr().err
    r = json.loads(out.read_text())
    un = r["unseen_in_training"]
    assert un["bars"] == 6 and un["of_bars"] == 24
    assert un["units"] == ["C", "D"] and un["meters"] == [4]
    (fold,) = un["folds"]
    assert "p3" in fold["test_pieces"] and fold["bars"] == 6
    (w,) = r["warnings"]
    assert "4/4" in w and "C, D" in w and "6 of 12 test bars" in w
    assert f"l2d eval: warning: {w}" in err


def test_eval_model_warns_on_labels_and_meters_the_model_never_saw(tmp_path, capsys):
    train_c = chord_corpus(tmp_path / "train", [3, 3])
    model = tmp_path / "m"
    assert main(["train", str(train_c), "-o", str(model), "--no-figure-models", *FAST]) == 0
    test_c = chord_corpus(tmp_path / "test", [4, 3], seed=1)
    out = tmp_path / "e.json"
    capsys.readouterr()
    assert main(["eval", str(test_c), "--model", str(model), "--json", str(out)]) == 0
    err = capsys.readouterr().err
    r = json.loads(out.read_text())
    assert r["units_unknown_to_model"] == ["C", "D"]
    un = r["unseen_in_training"]
    assert un == {"units": ["C", "D"], "meters": [4], "bars": 6, "of_bars": 12}
    (w,) = r["warnings"]
    assert "the model's training" in w and "6 of 12 test bars" in w
    assert f"l2d eval: warning: {w}" in err
    # a test corpus the model fully covers: no warning
    out2 = tmp_path / "e2.json"
    assert main(["eval", str(train_c), "--model", str(model), "--json", str(out2)]) == 0
    r2 = json.loads(out2.read_text())
    assert r2["warnings"] == [] and r2["unseen_in_training"]["bars"] == 0
    assert "warning" not in capsys.readouterr().err
