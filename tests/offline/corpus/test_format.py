"""The corpus validator: every kind of bad input gives a CorpusError naming file + field.

Each test builds a tiny corpus (2 s of audio, 3 bars, 2 joints) in ``tmp_path`` with the
format's own writers, breaks one thing, and checks both ``load_corpus(..., deep=True)``
and ``l2d corpus check`` (exit status 1, message on stderr naming file and field).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from learn2dance.offline.corpus.format import (
    load_corpus,
    save_npz,
    summarize,
)
from learn2dance.realtime.cli.main import main as l2d_main
from learn2dance.realtime.errors import CorpusError
from tests.support.format_corpus import BARS, SR, _motion, _skeleton, make_corpus  # noqa: F401


def _edit_json(path: Path, fn) -> None:
    d = json.loads(path.read_text())
    fn(d)
    path.write_text(json.dumps(d))


def _expect(root: Path, capsys, file_part: str, field: str | None, words: str) -> None:
    """Both the loader and ``l2d corpus check`` fail naming ``file_part`` and ``field``."""
    with pytest.raises(CorpusError) as ei:
        load_corpus(root, deep=True)
    e = ei.value
    assert e.path.endswith(file_part), (e.path, file_part)
    assert e.field == field
    assert words in e.message, e.message
    capsys.readouterr()
    rc = l2d_main(["corpus", "check", str(root)])
    err = capsys.readouterr().err
    assert rc == 1
    assert file_part in err and words in err
    if field is not None:
        assert f"field '{field}'" in err


def test_valid_tiny_corpus_loads_and_summarizes(tmp_path, capsys):
    root = make_corpus(tmp_path)
    c = load_corpus(root, deep=True)
    assert [p.id for p in c.pieces] == ["p0", "p1"]
    p = c.pieces[0]
    assert p.n_bars == 3 and p.bar_labels() == ["A", "B", "B"]
    assert p.bar_unit_labels() == ["A", "B#1/2", "B#2/2"]
    assert p.beats.shape == (9, 2) and p.sample_rate == SR
    m = p.load_motion()
    assert m.angles.shape == (60, 2, 3) and m.fps == 30.0
    s = summarize(c)
    assert s["bars"] == 6 and s["figures"] == 2 and s["multi_bar_figures"] == 2
    assert s["meters"] == {"3": 2}
    assert s["audio_seconds"] == pytest.approx(4.0) and s["motion_seconds"] == pytest.approx(4.0)
    assert c.ground_truth == {"note": "test"}
    assert l2d_main(["corpus", "check", str(root)]) == 0
    assert "OK" in capsys.readouterr().out


def test_piece_without_audio_or_motion_is_valid(tmp_path):
    root = make_corpus(tmp_path)
    _edit_json(root / "pieces/p0/piece.json", lambda d: d.update(audio=None))
    _edit_json(root / "pieces/p1/piece.json", lambda d: d.update(motion=None))
    c = load_corpus(root, deep=True)
    assert not c.pieces[0].has_audio and c.pieces[0].has_motion
    assert c.pieces[1].has_audio and not c.pieces[1].has_motion
    with pytest.raises(CorpusError, match="no audio"):
        c.pieces[0].load_audio()
    with pytest.raises(CorpusError, match="no motion"):
        c.pieces[1].load_motion()


# ----------------------------------------------------------------------------- missing files


def test_missing_corpus_json(tmp_path, capsys):
    root = make_corpus(tmp_path)
    (root / "corpus.json").unlink()
    _expect(root, capsys, "corpus.json", None, "file not found")


def test_missing_piece_json(tmp_path, capsys):
    root = make_corpus(tmp_path)
    (root / "pieces/p1/piece.json").unlink()
    _expect(root, capsys, "p1/piece.json", None, "file not found")


def test_missing_audio_file(tmp_path, capsys):
    root = make_corpus(tmp_path)
    (root / "pieces/p0/audio.wav").unlink()
    _expect(root, capsys, "p0/audio.wav", None, "audio.file")


def test_missing_motion_file(tmp_path, capsys):
    root = make_corpus(tmp_path)
    (root / "pieces/p1/motion.npz").unlink()
    _expect(root, capsys, "p1/motion.npz", None, "motion.file")


def test_missing_skeleton_file(tmp_path, capsys):
    root = make_corpus(tmp_path)
    (root / "skeletons/sk.json").unlink()
    _expect(root, capsys, "skeletons/sk.json", None, "not found")


# ----------------------------------------------------------------------------- bad fields


def test_label_count_differs_from_bar_count(tmp_path, capsys):
    root = make_corpus(tmp_path)
    # 3 bars, but the figures cover 1 + 1 = 2
    _edit_json(root / "pieces/p0/piece.json", lambda d: d["figures"][1].update(bars=1))
    _expect(root, capsys, "p0/piece.json", "figures", "label count must equal bar count")


def test_non_increasing_bar_times(tmp_path, capsys):
    root = make_corpus(tmp_path)
    _edit_json(root / "pieces/p1/piece.json", lambda d: d.update(bars=[0.1, 0.7, 0.7, 1.9]))
    _expect(root, capsys, "p1/piece.json", "bars[2]", "times must increase")


def test_decreasing_bar_times(tmp_path, capsys):
    root = make_corpus(tmp_path)
    _edit_json(root / "pieces/p1/piece.json", lambda d: d.update(bars=[0.1, 1.3, 0.7, 1.9]))
    _expect(root, capsys, "p1/piece.json", "bars[2]", "times must increase")


def test_non_increasing_beat_times(tmp_path, capsys):
    root = make_corpus(tmp_path)

    def swap(d):
        d["beats"][3][0], d["beats"][4][0] = d["beats"][4][0], d["beats"][3][0]

    _edit_json(root / "pieces/p0/piece.json", swap)
    _expect(root, capsys, "p0/piece.json", "beats[4]", "beat times must increase")


def test_bars_outside_the_audio(tmp_path, capsys):
    root = make_corpus(tmp_path)
    _edit_json(root / "pieces/p0/piece.json", lambda d: d.update(bars=[0.1, 0.7, 1.3, 2.6]))
    _expect(root, capsys, "p0/piece.json", "bars[3]", "outside the audio")


def test_audio_duration_contradicts_file(tmp_path, capsys):
    root = make_corpus(tmp_path)
    _edit_json(root / "pieces/p0/piece.json", lambda d: d["audio"].update(duration_s=9.0))
    _expect(root, capsys, "p0/piece.json", "audio.duration_s", "the file lasts 2.00 s")


def test_missing_sample_rate(tmp_path, capsys):
    root = make_corpus(tmp_path)
    _edit_json(root / "pieces/p1/piece.json", lambda d: d["audio"].pop("sample_rate"))
    _expect(root, capsys, "p1/piece.json", "audio.sample_rate", "missing sample rate")


def test_bad_sample_rate(tmp_path, capsys):
    root = make_corpus(tmp_path)
    _edit_json(root / "pieces/p1/piece.json", lambda d: d["audio"].update(sample_rate=-5))
    _expect(root, capsys, "p1/piece.json", "audio.sample_rate", "must be > 0")


def test_missing_fps(tmp_path, capsys):
    root = make_corpus(tmp_path)
    _edit_json(root / "pieces/p0/piece.json", lambda d: d["motion"].pop("fps"))
    _expect(root, capsys, "p0/piece.json", "motion.fps", "missing motion frame rate")


def test_unknown_skeleton_name(tmp_path, capsys):
    root = make_corpus(tmp_path)
    _edit_json(root / "pieces/p0/piece.json", lambda d: d["motion"].update(skeleton="nope"))
    _expect(root, capsys, "p0/piece.json", "motion.skeleton", "unknown skeleton 'nope'")


def test_unknown_skeleton_joints(tmp_path, capsys):
    root = make_corpus(tmp_path)
    f = root / "pieces/p1/motion.npz"
    with np.load(f) as z:
        arrs = {k: z[k] for k in z.files}
    arrs["joint_names"] = np.array(["Hips", "Tail"])
    save_npz(f, arrs)
    _expect(root, capsys, "p1/motion.npz", "joint_names", "unknown skeleton joints ['Tail']")


def test_nan_in_motion(tmp_path, capsys):
    root = make_corpus(tmp_path)
    f = root / "pieces/p0/motion.npz"
    with np.load(f) as z:
        arrs = {k: z[k] for k in z.files}
    arrs["angles"][17, 1, 2] = np.nan
    save_npz(f, arrs)
    _expect(root, capsys, "p0/motion.npz", "angles", "NaN or inf (first at index (17, 1, 2))")


def test_nan_in_root_translation(tmp_path, capsys):
    root = make_corpus(tmp_path)
    f = root / "pieces/p0/motion.npz"
    with np.load(f) as z:
        arrs = {k: z[k] for k in z.files}
    arrs["root_pos"][3, 1] = np.inf
    save_npz(f, arrs)
    _expect(root, capsys, "p0/motion.npz", "root_pos", "NaN or inf")


def test_wrong_motion_shape(tmp_path, capsys):
    root = make_corpus(tmp_path)
    f = root / "pieces/p0/motion.npz"
    with np.load(f) as z:
        arrs = {k: z[k] for k in z.files}
    arrs["root_pos"] = arrs["root_pos"][:-1]
    save_npz(f, arrs)
    _expect(root, capsys, "p0/motion.npz", "root_pos", "must be (60, 3)")


def test_corrupt_motion_file(tmp_path, capsys):
    root = make_corpus(tmp_path)
    (root / "pieces/p0/motion.npz").write_bytes(b"not a zip")
    _expect(root, capsys, "p0/motion.npz", None, "unreadable .npz")


def test_nan_bar_time_in_json(tmp_path, capsys):
    root = make_corpus(tmp_path)
    pj = root / "pieces/p0/piece.json"
    pj.write_text(pj.read_text().replace('"bars": [\n  0.1,', '"bars": [\n  NaN,'))
    _expect(root, capsys, "p0/piece.json", "bars[0]", "finite number")


def test_bad_meter(tmp_path, capsys):
    root = make_corpus(tmp_path)
    _edit_json(root / "pieces/p0/piece.json", lambda d: d.update(meter="3/4"))
    _expect(root, capsys, "p0/piece.json", "meter", "integer number of beats")


def test_bad_figure_label(tmp_path, capsys):
    root = make_corpus(tmp_path)
    _edit_json(root / "pieces/p0/piece.json", lambda d: d["figures"][0].update(label=""))
    _expect(root, capsys, "p0/piece.json", "figures[0].label", "non-empty string")


def test_wrong_format_tag(tmp_path, capsys):
    root = make_corpus(tmp_path)
    _edit_json(root / "corpus.json", lambda d: d.update(format="something-else"))
    _expect(root, capsys, "corpus.json", "format", "learn2dance.corpus")


def test_bad_skeleton_path(tmp_path, capsys):
    root = make_corpus(tmp_path)
    _edit_json(root / "corpus.json", lambda d: d["skeletons"].update(sk=3))
    _expect(root, capsys, "corpus.json", "skeletons.sk", "skeleton JSON path")


def test_unknown_piece_listed(tmp_path, capsys):
    root = make_corpus(tmp_path)
    _edit_json(root / "corpus.json", lambda d: d["pieces"].append("p9"))
    _expect(root, capsys, "p9/piece.json", None, "file not found")


# ----------------------------------------------------------------------------- bad JSON


def test_bad_json_piece(tmp_path, capsys):
    root = make_corpus(tmp_path)
    pj = root / "pieces/p1/piece.json"
    pj.write_text(pj.read_text()[:-20])
    _expect(root, capsys, "p1/piece.json", None, "not valid JSON")


def test_bad_json_corpus(tmp_path, capsys):
    root = make_corpus(tmp_path)
    (root / "corpus.json").write_text('{"format": "learn2dance.corpus",,}')
    _expect(root, capsys, "corpus.json", None, "not valid JSON")


def test_bad_json_skeleton(tmp_path, capsys):
    root = make_corpus(tmp_path)
    (root / "skeletons/sk.json").write_text("{joints: []}")
    _expect(root, capsys, "skeletons/sk.json", None, "JSON")


def test_skeleton_with_missing_joint_field(tmp_path, capsys):
    root = make_corpus(tmp_path)
    _edit_json(root / "skeletons/sk.json", lambda d: d["joints"][1].pop("offset"))
    _expect(root, capsys, "skeletons/sk.json", "joints[1].offset", "missing")


# ----------------------------------------------------------------------------- writing


def test_save_npz_is_byte_deterministic_and_loadable(tmp_path):
    arrs = {"a": np.arange(12.0).reshape(3, 4), "names": np.array(["x", "yy"])}
    save_npz(tmp_path / "1.npz", arrs)
    save_npz(tmp_path / "2.npz", arrs)
    assert (tmp_path / "1.npz").read_bytes() == (tmp_path / "2.npz").read_bytes()
    with zipfile.ZipFile(tmp_path / "1.npz") as zf:
        assert all(i.date_time == (1980, 1, 1, 0, 0, 0) for i in zf.infolist())
    with np.load(tmp_path / "1.npz", allow_pickle=False) as z:
        np.testing.assert_array_equal(z["a"], arrs["a"])
        assert list(z["names"]) == ["x", "yy"]


# ---------------------------------------------------------------- issue 23: hostile corpora
@pytest.mark.parametrize(
    "fld,value,words",
    [
        ("motion.file", "../p1/motion.npz", "must be a path inside"),
        ("motion.file", "/etc/passwd", "must be a path inside"),
        ("audio.file", "../../../outside.wav", "must be a path inside"),
        ("audio.file", "sub\\..\\..\\x.wav", "must be a path inside"),
        ("audio.file", 7, "must name the audio file"),
    ],
)
def test_piece_paths_confined_to_the_piece_folder(tmp_path, capsys, fld, value, words):
    root = make_corpus(tmp_path / "c")
    sect, key = fld.split(".")
    _edit_json(root / "pieces/p0/piece.json", lambda d: d[sect].__setitem__(key, value))
    _expect(root, capsys, "p0/piece.json", fld, words)


def test_symlink_out_of_the_corpus_refused(tmp_path, capsys):
    root = make_corpus(tmp_path / "c")
    outside = tmp_path / "secret.wav"
    (root / "pieces/p0/audio.wav").rename(outside)
    (root / "pieces/p0/audio.wav").symlink_to(outside)
    _expect(root, capsys, "p0/piece.json", "audio.file", "leads outside")


@pytest.mark.parametrize("pid", ["../../other/pieces/p000", "..", "a/b", "/abs"])
def test_piece_id_is_one_folder_name(tmp_path, capsys, pid):
    root = make_corpus(tmp_path / "c")
    _edit_json(root / "corpus.json", lambda d: d["pieces"].__setitem__(0, pid))
    _expect(root, capsys, "corpus.json", "pieces", "not a folder name")


def test_skeleton_path_confined_to_the_corpus(tmp_path, capsys):
    root = make_corpus(tmp_path / "c")
    _edit_json(root / "corpus.json", lambda d: d["skeletons"].__setitem__("sk", "../sk.json"))
    _expect(root, capsys, "corpus.json", "skeletons.sk", "must be a path inside")


def test_sample_rate_disagreeing_with_the_file(tmp_path, capsys):
    root = make_corpus(tmp_path / "c")
    _edit_json(
        root / "pieces/p1/piece.json", lambda d: d["audio"].__setitem__("sample_rate", 44100)
    )
    _expect(root, capsys, "p1/piece.json", "audio.sample_rate", f"but audio.wav is {SR} Hz")


def test_garbage_audio_file(tmp_path, capsys):
    root = make_corpus(tmp_path / "c")
    (root / "pieces/p0/audio.wav").write_bytes(b"RIFF garbage" * 100)
    _expect(root, capsys, "p0/audio.wav", None, "not a readable audio file")


@pytest.mark.parametrize("bad", [float("nan"), None, "x", float("inf")])
def test_non_finite_skeleton_offset(tmp_path, capsys, bad):
    """A NaN offset loaded and `l2d synth` wrote it into its BVH."""
    root = make_corpus(tmp_path / "c")
    sk = root / "skeletons/sk.json"
    d = json.loads(sk.read_text())
    d["joints"][1]["offset"][1] = bad
    sk.write_text(json.dumps(d))
    with pytest.raises(CorpusError) as ei:
        load_corpus(root, deep=True)
    assert ei.value.path.endswith("sk.json") and "joints" in (ei.value.field or "")
    assert l2d_main(["corpus", "check", str(root)]) == 1
    assert "Traceback" not in capsys.readouterr().err


def test_deeply_nested_piece_json(tmp_path, capsys):
    root = make_corpus(tmp_path / "c")
    pj = root / "pieces/p0/piece.json"
    pj.write_text(pj.read_text()[:-1] + ', "x": ' + "[" * 50_000 + "]" * 50_000 + "}")
    _expect(root, capsys, "p0/piece.json", None, "nested deeper")
