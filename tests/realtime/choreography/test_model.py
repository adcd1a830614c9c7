"""Model directory round trip, clear load errors, `l2d train` / `l2d eval` on a toy corpus."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from learn2dance.offline.corpus.format import load_corpus, write_corpus_json, write_piece
from learn2dance.realtime.choreography.model import DanceModel
from learn2dance.realtime.cli.main import main
from learn2dance.realtime.errors import ModelError
from learn2dance.realtime.modeldir import load_model_dir, save_model_dir

SR = 22050
# figure -> chord (Hz) of its bars; B and C share a chord (exchangeable by the music)
CHORDS = {
    "A": (262.0, 330.0, 392.0),
    "B": (294.0, 370.0, 440.0),
    "C": (294.0, 370.0, 440.0),
    "D": (349.0, 440.0, 523.0),
}
GRAMMAR = {"A": ["B", "C"], "B": ["D"], "C": ["D"], "D": ["A"]}


def _write_chord_piece(root: Path, pid: str, labs: list[str], bar_s: float, rng) -> None:
    """One piece: each bar plays its figure's chord (CHORDS), one figure per bar."""
    t = np.arange(int(bar_s * SR)) / SR
    audio = []
    for lab in labs:
        x = sum(np.sin(2 * np.pi * f * t + rng.uniform(0, 6)) for f in CHORDS[lab])
        audio.append(0.2 * x * np.exp(-2 * t) + 0.01 * rng.standard_normal(t.size))
    y = np.concatenate(audio + [np.zeros(SR // 4)])
    pdir = root / "pieces" / pid
    pdir.mkdir(parents=True)
    sf.write(pdir / "audio.wav", y.astype(np.float32), SR)
    write_piece(
        root,
        pid,
        meter=3,
        bar_times=np.arange(len(labs) + 1) * bar_s,
        figures=[(lab, 1) for lab in labs],
        audio_file="audio.wav",
        sample_rate=SR,
        duration_s=y.size / SR,
    )


def _toy_corpus(root: Path, n_pieces: int = 4, n_bars: int = 12, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    ids = []
    for k in range(n_pieces):
        labs = ["A"]
        while len(labs) < n_bars:
            labs.append(str(rng.choice(GRAMMAR[labs[-1]])))
        pid = f"t{k:02d}"
        _write_chord_piece(root, pid, labs, 1.0 + 0.1 * k, rng)
        ids.append(pid)
    write_corpus_json(
        root, "toy", ids, {}, {"exchangeable_groups": {"A": [], "B": ["C"], "C": ["B"], "D": []}}
    )
    return root


@pytest.fixture(scope="module")
def toy(tmp_path_factory) -> Path:
    return _toy_corpus(tmp_path_factory.mktemp("toy") / "corpus")


@pytest.fixture(scope="module")
def toy_model(toy, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("toymodel") / "model"
    rc = main(["train", str(toy), "-o", str(out), "--states", "3", "--mix", "1", "--iter", "4"])
    assert rc == 0
    return out


def test_train_writes_a_loadable_model(toy, toy_model):
    m = DanceModel.load(toy_model)
    assert m.labels == ["A", "B", "C", "D"]
    assert m.meter == 3 and m.sample_rate == 22050 and m.features.hop_length == 512
    meta = json.loads((toy_model / "model.json").read_text())
    assert meta["schema_version"] == 1 and meta["kind"] == "learn2dance.choreography"
    assert meta["training"]["bars"] == 48 and "settings" in meta["training"]
    assert m.figure_models_meta is None  # toy corpus has no motion
    # the transition model forbids what the grammar never did
    assert m.allowed("A", "B") and not m.allowed("A", "D") and not m.allowed("B", "C")
    # B and C share their music: the exchangeable model groups them
    assert m.groups[m.index("B"), m.index("C")]
    # scoring + decoding of a training piece recovers most labels
    from learn2dance.realtime.choreography.cscc import bar_features, cscc, frame_times

    p = load_corpus(toy).pieces[0]
    y, sr = p.load_audio(sr=m.sample_rate)
    f = cscc(y, sr, m.features)
    lb = m.score_bars(bar_features(f, frame_times(len(f), m.features), p.bar_times))
    assert lb.shape == (12, 4)
    best = m.decode(lb, "single_best")
    ref = p.bar_unit_labels()
    assert np.mean([a == b or {a, b} == {"B", "C"} for a, b in zip(best, ref, strict=False)]) == 1.0


def test_eval_cross_validation_json_and_plots(toy, tmp_path):
    out = tmp_path / "eval.json"
    rc = main(
        [
            "eval",
            str(toy),
            "--folds",
            "2",
            "--json",
            str(out),
            "--plots",
            str(tmp_path / "plots"),
            "--states",
            "3",
            "--mix",
            "1",
            "--iter",
            "3",
        ]
    )
    assert rc == 0
    r = json.loads(out.read_text())
    for k in (
        "n_pieces",
        "n_bars",
        "n_figures",
        "recognition_rate",
        "majority_rate",
        "scenarios",
        "controls",
    ):
        assert k in r
    assert set(r["scenarios"]) == {
        "single_best",
        "likely",
        "exchangeable",
        "acoustic_only",
        "figure_only",
    }
    assert set(r["controls"]) == {"transitions_only", "shuffled_music"}
    for v in list(r["scenarios"].values()) + list(r["controls"].values()):
        assert sum(v["levels"]) == pytest.approx(1.0)
        assert v["aps"] == pytest.approx(sum(i * f for i, f in enumerate(v["levels"])))
    assert r["n_pieces"] == 4 and r["n_bars"] == 48 and r["n_figures"] == 4
    # the toy music determines the figure up to the B/C exchange
    assert r["recognition_rate"] > r["majority_rate"]
    assert r["scenarios"]["single_best"]["aps"] < r["controls"]["shuffled_music"]["aps"]
    assert r["exchangeable_ground_truth"]["recall"] == 1.0
    for name in (
        "fig5_figure_piece_counts.png",
        "fig6_level_matrix.png",
        "fig7_level_fractions.png",
    ):
        assert (tmp_path / "plots" / name).read_bytes()[:4] == b"\x89PNG"


def test_eval_held_out_with_model(toy, toy_model, tmp_path):
    out = tmp_path / "held.json"
    assert main(["eval", str(toy), "--model", str(toy_model), "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["mode"] == "held_out" and r["units_unknown_to_model"] == []
    assert r["recognition_rate"] >= 0.4
    # one meter in the corpus: the meter restriction changes nothing
    out2 = tmp_path / "held_mm.json"
    assert (
        main(["eval", str(toy), "--model", str(toy_model), "--json", str(out2), "--meter-mask"])
        == 0
    )
    r2 = json.loads(out2.read_text())
    assert r2["meter_mask"] is True
    assert r2["scenarios"] == r["scenarios"] and r2["controls"] == r["controls"]
    m = DanceModel.load(toy_model)
    assert m.meter_mask(3).all() and not m.meter_mask(4).any()
    lb = np.random.default_rng(0).normal(size=(5, 4))
    assert m.decode(lb, "single_best", meter=3) == m.decode(lb, "single_best")


# ------------------------------------------------------------------ load errors


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_missing_and_corrupt_files(toy_model, tmp_path):
    with pytest.raises(ModelError, match="does not exist"):
        DanceModel.load(tmp_path / "nope")
    d = _copy(toy_model, tmp_path / "m1")
    (d / "model.json").unlink()
    with pytest.raises(ModelError, match="model.json"):
        DanceModel.load(d)
    d = _copy(toy_model, tmp_path / "m2")
    (d / "model.json").write_text("{not json")
    with pytest.raises(ModelError, match="corrupt JSON"):
        DanceModel.load(d)
    d = _copy(toy_model, tmp_path / "m3")
    (d / "measure_models.npz").write_bytes(b"garbage")
    with pytest.raises(ModelError, match="measure_models.npz"):
        DanceModel.load(d)
    d = _copy(toy_model, tmp_path / "m4")
    (d / "transitions.npz").unlink()
    with pytest.raises(ModelError, match="transitions.npz"):
        DanceModel.load(d)


def test_mismatched_contents(toy_model, tmp_path):
    meta, arrays = load_model_dir(toy_model)
    bad = dict(meta, labels=meta["labels"][:3])
    save_model_dir(tmp_path / "a", bad, arrays)
    with pytest.raises(ModelError, match="measure_models.npz.*4 models but model.json lists 3"):
        DanceModel.load(tmp_path / "a")
    arr2 = {k: dict(v) for k, v in arrays.items()}
    del arr2["measure_models"]["means"]
    save_model_dir(tmp_path / "b", meta, arr2)
    with pytest.raises(ModelError, match="missing array 'means'"):
        DanceModel.load(tmp_path / "b")
    save_model_dir(tmp_path / "c", dict(meta, kind="something else"), arrays)
    with pytest.raises(ModelError, match="kind"):
        DanceModel.load(tmp_path / "c")
    arr3 = {k: dict(v) for k, v in arrays.items()}
    la = arr3["transitions"]["log_A"].copy()
    la[0] = -np.inf
    arr3["transitions"]["log_A"] = la
    save_model_dir(tmp_path / "d", meta, arr3)
    with pytest.raises(ModelError, match="dead end"):
        DanceModel.load(tmp_path / "d")
    save_model_dir(tmp_path / "e", dict(meta, features={"sample_rate": 8000}), arrays)
    with pytest.raises(ModelError, match="features"):
        DanceModel.load(tmp_path / "e")


def test_bogus_figure_models_section_refused_at_load(toy_model, tmp_path):
    """A figure-model section is checked when the model loads, not seconds into the show."""
    meta, arrays = load_model_dir(toy_model)
    meta["figure_models"] = {"version": 1, "labels": meta["labels"]}
    arrays["figure_models"] = {"u0_means": np.zeros((2, 3))}
    save_model_dir(tmp_path / "fm", meta, arrays)
    with pytest.raises(ModelError, match="figure_models"):
        DanceModel.load(tmp_path / "fm")


def _saved(toy_model, tmp_path, name, edit_meta=None, edit_arrays=None) -> Path:
    meta, arrays = load_model_dir(toy_model)
    arrays = {k: dict(v) for k, v in arrays.items()}
    if edit_meta:
        edit_meta(meta)
    if edit_arrays:
        edit_arrays(arrays)
    return save_model_dir(tmp_path / name, meta, arrays)


@pytest.mark.parametrize(
    "name,edit_meta,edit_arrays,match",
    [
        # issue 23: each of these gave a traceback or loaded silently and changed the dance
        (
            "flat_means",
            None,
            lambda a: a["measure_models"].update(means=a["measure_models"]["means"].ravel()),
            "means.*4 dimensions|shape",
        ),
        (
            "groups_as_strings",
            None,
            lambda a: a["exchangeable"].update(
                groups=np.where(a["exchangeable"]["groups"], "yes", "")
            ),
            "dtype",
        ),
        (
            "groups_as_floats",
            None,
            lambda a: a["exchangeable"].update(groups=a["exchangeable"]["groups"] * 0.5),
            "groups must be a bool",
        ),
        ("no_meters", lambda m: m.pop("meters"), None, "missing field 'meters'"),
        ("no_unit_meters", lambda m: m.pop("unit_meters"), None, "missing field 'unit_meters'"),
        (
            "unit_meters_short",
            lambda m: m["unit_meters"].pop(m["labels"][0]),
            None,
            "unit_meters",
        ),
        (
            "log_A_as_strings",
            None,
            lambda a: a["transitions"].update(log_A=a["transitions"]["log_A"].astype(str)),
            "dtype",
        ),
    ],
)
def test_model_arrays_checked_against_model_json(
    toy_model, tmp_path, name, edit_meta, edit_arrays, match
):
    d = _saved(toy_model, tmp_path, name, edit_meta, edit_arrays)
    with pytest.raises(ModelError, match=match):
        DanceModel.load(d)


def test_deeply_nested_model_json_refused(toy_model, tmp_path):
    d = _copy(toy_model, tmp_path / "deep")
    meta = json.loads((d / "model.json").read_text())
    (d / "model.json").write_text(_deep_json(meta))
    with pytest.raises(ModelError, match="nested deeper"):
        DanceModel.load(d)


def _deep_json(meta: dict) -> str:
    text = json.dumps(dict(meta, training=None))
    return text.replace('"training": null', '"training": ' + "[" * 100_000 + "]" * 100_000)


def test_symlink_loops_refused(toy_model, tmp_path):
    loop = tmp_path / "loop"
    loop.symlink_to(tmp_path / "loop")
    with pytest.raises(ModelError, match="loop"):
        DanceModel.load(loop)
    d = _copy(toy_model, tmp_path / "arrloop")
    (d / "transitions.npz").unlink()
    (d / "transitions.npz").symlink_to(d / "transitions.npz")
    with pytest.raises(ModelError, match="transitions"):
        DanceModel.load(d)
    d = _copy(toy_model, tmp_path / "jsonloop")
    (d / "model.json").unlink()
    (d / "model.json").symlink_to(d / "model.json")
    with pytest.raises(ModelError, match="loop"):
        DanceModel.load(d)


def test_train_calls_figure_training_when_present(monkeypatch):
    import sys
    import types

    from learn2dance.offline.training.train import train_figure_section

    calls = {}

    def fake(corpus, labels, *, seed, progress):
        calls.update(labels=labels, seed=seed)
        progress(1, 1, labels[0])
        return {"version": 1}, {"a": np.zeros(2)}

    mod = types.ModuleType("learn2dance.offline.training.figure_models")
    mod.train_figure_models = fake
    monkeypatch.setitem(sys.modules, "learn2dance.offline.training.figure_models", mod)
    corpus = types.SimpleNamespace(pieces=[types.SimpleNamespace(has_motion=True)])
    msgs = []
    meta, arr = train_figure_section(corpus, ["A", "B"], 7, msgs.append)
    assert meta == {"version": 1} and calls == {"labels": ["A", "B"], "seed": 7}
    assert msgs == ["figure models 1/1"]
    corpus.pieces[0].has_motion = False
    assert train_figure_section(corpus, ["A"], 0, msgs.append) is None
    assert "no piece has motion" in msgs[-1]


@pytest.mark.slow
def test_train_on_demo_corpus(demo_corpus_dir, tmp_path):
    """Train on a few demo pieces of both meters (the full corpus is the benchmark's job)."""
    from learn2dance.offline.training.train import train

    corpus = load_corpus(demo_corpus_dir)
    pick = [next(p.id for p in corpus.pieces if p.meter == m) for m in (3, 4)]
    out = train(corpus.subset(pick), tmp_path / "demo_model", figure_models=False)
    m = DanceModel.load(out)
    assert len(m.labels) >= 6
    assert set(m.meters) == {3, 4}
    assert not (m.meter_mask(3) & m.meter_mask(4)).all()
    assert m.figure_models_meta is None
    meta = json.loads((out / "model.json").read_text())
    assert any("figure models not trained" in n for n in meta["training"]["notes"])


def test_realtime_side_does_not_import_the_training_stack():
    import subprocess
    import sys

    code = (
        "import sys, learn2dance.realtime.choreography.model, learn2dance.realtime.choreography.decoding, "
        "learn2dance.realtime.choreography.cscc, learn2dance.realtime.choreography.scoring; "
        "bad = [m for m in ('hmmlearn', 'sklearn') if m in sys.modules]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_pieces_without_audio_inform_transitions_only(toy, tmp_path):
    import shutil

    from learn2dance.offline.evaluation.choreography import cross_validate
    from learn2dance.offline.training.measure_models import MeasureModelSettings
    from learn2dance.offline.training.train import TrainSettings, train

    root = tmp_path / "c"
    shutil.copytree(toy, root)
    write_piece(
        root,
        "silent",
        meter=3,
        bar_times=np.arange(5) * 1.0,
        figures=[("A", 1), ("C", 1), ("E", 2)],
    )
    meta = json.loads((root / "corpus.json").read_text())
    meta["pieces"].append("silent")
    (root / "corpus.json").write_text(json.dumps(meta))
    corpus = load_corpus(root)
    st = TrainSettings(measure=MeasureModelSettings(n_states=3, n_mix=1, n_iter=2))
    m = DanceModel.load(train(corpus, tmp_path / "m", st, figure_models=False))
    assert "E#1/2" in m.labels and m.allowed("E#1/2", "E#2/2")
    info = {i["unit"]: i for i in m.meta["measure_models"]["units"]}
    assert info["E#1/2"]["flags"] == ["backoff"]
    assert any("silent" in n for n in m.meta["training"]["notes"])
    msgs: list[str] = []
    r = cross_validate(corpus, st, folds=2, progress=msgs.append)
    assert r["skipped_pieces"] == ["silent"] and r["n_pieces"] == 4
    assert any("silent" in x and "no audio" in x for x in msgs)


def _cycle_corpus(root: Path, n_pieces: int = 3, n_bars: int = 16) -> Path:
    """Pieces dancing A B A C A B A C ...: after A, B or C alternate. B and C share their
    music, so only a trigram (what came before the A) can tell which one is next."""
    rng = np.random.default_rng(3)
    ids = []
    cyc = ["A", "B", "A", "C"]
    for k in range(n_pieces):
        pid = f"c{k:02d}"
        _write_chord_piece(root, pid, [cyc[(i + 2 * k) % 4] for i in range(n_bars)], 1.0, rng)
        ids.append(pid)
    write_corpus_json(root, "cycle", ids, {}, {})
    return root


def test_ngram_order_3_is_decoded(tmp_path):
    """`l2d train --ngram 3` stores the expanded trigram and every decoder uses it: on music
    where B and C sound the same, the trigram decoder alternates B / C after A as danced;
    the bigram cannot (A -> B and A -> C are equally likely)."""
    from learn2dance.realtime.choreography.cscc import bar_features, cscc, frame_times

    corpus = _cycle_corpus(tmp_path / "corpus")
    paths = {}
    for n in (2, 3):
        out = tmp_path / f"m{n}"
        args = ["train", str(corpus), "-o", str(out), "--states", "3", "--mix", "1"]
        assert main(args + ["--iter", "4", "--ngram", str(n)]) == 0
        paths[n] = out
    m2, m3 = DanceModel.load(paths[2]), DanceModel.load(paths[3])
    assert m2.state_label is None
    sl, la, ls = m3.states()
    assert m3.state_label is not None and la.shape == (sl.size, sl.size) and sl.size > 4
    meta = json.loads((paths[3] / "model.json").read_text())
    assert meta["transitions"]["order"] == 3 and meta["transitions"]["n_states"] == sl.size
    p = load_corpus(corpus).pieces[0]
    y, sr = p.load_audio(sr=m3.sample_rate)
    f = cscc(y, sr, m3.features)
    lb = m3.score_bars(bar_features(f, frame_times(len(f), m3.features), p.bar_times))
    # make B and C sound exactly alike to the decoders (the measure models, trained on
    # this very piece, could otherwise tell them apart by its noise)
    ib, ic = m3.index("B"), m3.index("C")
    lb[:, ib] = lb[:, ic] = np.maximum(lb[:, ib], lb[:, ic])

    def after_a(seq):
        return [seq[i + 1] for i in range(len(seq) - 1) if seq[i] == "A"]

    for mode in ("single_best", "likely", "exchangeable", "figure_only"):
        got = m3.decode(lb, mode, seed=1)
        nxt = after_a(got)
        assert set(nxt) <= {"B", "C"} and len(nxt) >= 3, (mode, got)
        assert all(a != b for a, b in zip(nxt[:-1], nxt[1:], strict=True)), (mode, got)
    best2 = after_a(m2.decode(lb, "single_best"))
    assert len(set(best2)) == 1  # the bigram breaks the B / C tie the same way every time
    # the live engine's model decodes over the same states
    lm = DanceModel.load(paths[3]).decoding_states()
    assert lm.state_label is not None and len(lm.labels) == sl.size
    assert lm.log_trans.shape == (sl.size, sl.size)


def test_decoding_states_of_a_bigram_are_its_labels(toy_model):
    """The live engine's view of the one model class: a bigram decodes over its labels,
    with the model's own scores, and the hold figure is the likeliest start."""
    m = DanceModel.load(toy_model)
    ds = m.decoding_states()
    assert ds.labels == m.labels and ds.state_label is None and ds.meter_masks is None
    np.testing.assert_array_equal(ds.log_trans, m.log_A)
    np.testing.assert_array_equal(ds.log_start, m.log_start)
    np.testing.assert_array_equal(ds.groups, m.groups)
    rng = np.random.default_rng(0)
    bars = [rng.normal(size=(40, m.features.n_features)) for _ in range(3)]
    np.testing.assert_array_equal(ds.score_bars(bars), m.score_bars(bars))
    np.testing.assert_array_equal(ds.score(bars[0]), m.scorer.score_bar(bars[0]))
    assert ds.meter_penalty(3) is None and not m.multi_meter
    assert ds.hold_label() == m.labels[int(np.argmax(m.log_start))]
    assert m.figure_models is None  # toy corpus has no motion
    assert m.tracker_kwargs(False) == {} and m.source == str(toy_model)
