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


@pytest.mark.parametrize(
    "rel,file_part,words",
    [
        ("corpus.json", "corpus.json", "file not found"),
        ("pieces/p1/piece.json", "p1/piece.json", "file not found"),
        ("pieces/p0/audio.wav", "p0/audio.wav", "audio.file"),
        ("pieces/p1/motion.npz", "p1/motion.npz", "motion.file"),
        ("skeletons/sk.json", "skeletons/sk.json", "not found"),
    ],
)
def test_missing_file(tmp_path, capsys, rel, file_part, words):
    root = make_corpus(tmp_path)
    (root / rel).unlink()
    _expect(root, capsys, file_part, None, words)


# ----------------------------------------------------------------------------- bad fields


def _swap_beats_3_4(d: dict) -> None:
    d["beats"][3][0], d["beats"][4][0] = d["beats"][4][0], d["beats"][3][0]


P0, P1 = "pieces/p0/piece.json", "pieces/p1/piece.json"
# (JSON file, edit, the file the error names, the field, words of the message)
BAD_JSON_FIELDS = {
    # 3 bars, but the figures cover 1 + 1 = 2
    "label count": (
        P0,
        lambda d: d["figures"][1].update(bars=1),
        "p0/piece.json",
        "figures",
        "label count must equal bar count",
    ),
    "repeated bar time": (
        P1,
        lambda d: d.update(bars=[0.1, 0.7, 0.7, 1.9]),
        "p1/piece.json",
        "bars[2]",
        "times must increase",
    ),
    "decreasing bar times": (
        P1,
        lambda d: d.update(bars=[0.1, 1.3, 0.7, 1.9]),
        "p1/piece.json",
        "bars[2]",
        "times must increase",
    ),
    "decreasing beat times": (
        P0,
        _swap_beats_3_4,
        "p0/piece.json",
        "beats[4]",
        "beat times must increase",
    ),
    "bar outside the audio": (
        P0,
        lambda d: d.update(bars=[0.1, 0.7, 1.3, 2.6]),
        "p0/piece.json",
        "bars[3]",
        "outside the audio",
    ),
    "duration contradicts the file": (
        P0,
        lambda d: d["audio"].update(duration_s=9.0),
        "p0/piece.json",
        "audio.duration_s",
        "the file lasts 2.00 s",
    ),
    "missing sample rate": (
        P1,
        lambda d: d["audio"].pop("sample_rate"),
        "p1/piece.json",
        "audio.sample_rate",
        "missing sample rate",
    ),
    "negative sample rate": (
        P1,
        lambda d: d["audio"].update(sample_rate=-5),
        "p1/piece.json",
        "audio.sample_rate",
        "must be > 0",
    ),
    "missing fps": (
        P0,
        lambda d: d["motion"].pop("fps"),
        "p0/piece.json",
        "motion.fps",
        "missing motion frame rate",
    ),
    "unknown skeleton": (
        P0,
        lambda d: d["motion"].update(skeleton="nope"),
        "p0/piece.json",
        "motion.skeleton",
        "unknown skeleton 'nope'",
    ),
    "meter as a string": (
        P0,
        lambda d: d.update(meter="3/4"),
        "p0/piece.json",
        "meter",
        "integer number of beats",
    ),
    "empty figure label": (
        P0,
        lambda d: d["figures"][0].update(label=""),
        "p0/piece.json",
        "figures[0].label",
        "non-empty string",
    ),
    "wrong format tag": (
        "corpus.json",
        lambda d: d.update(format="something-else"),
        "corpus.json",
        "format",
        "learn2dance.corpus",
    ),
    "skeleton path a number": (
        "corpus.json",
        lambda d: d["skeletons"].update(sk=3),
        "corpus.json",
        "skeletons.sk",
        "skeleton JSON path",
    ),
    "unknown piece listed": (
        "corpus.json",
        lambda d: d["pieces"].append("p9"),
        "p9/piece.json",
        None,
        "file not found",
    ),
    "skeleton joint without offset": (
        "skeletons/sk.json",
        lambda d: d["joints"][1].pop("offset"),
        "skeletons/sk.json",
        "joints[1].offset",
        "missing",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_JSON_FIELDS))
def test_bad_json_field(tmp_path, capsys, case):
    rel, edit, file_part, field, words = BAD_JSON_FIELDS[case]
    root = make_corpus(tmp_path)
    _edit_json(root / rel, edit)
    _expect(root, capsys, file_part, field, words)


def _set_joint_names(a: dict) -> None:
    a["joint_names"] = np.array(["Hips", "Tail"])


def _nan_angle(a: dict) -> None:
    a["angles"][17, 1, 2] = np.nan


def _inf_root(a: dict) -> None:
    a["root_pos"][3, 1] = np.inf


def _short_root(a: dict) -> None:
    a["root_pos"] = a["root_pos"][:-1]


# (piece, edit of the motion arrays, field, words of the message)
BAD_MOTION_ARRAYS = {
    "unknown joints": ("p1", _set_joint_names, "joint_names", "unknown skeleton joints ['Tail']"),
    "NaN angle": ("p0", _nan_angle, "angles", "NaN or inf (first at index (17, 1, 2))"),
    "inf root translation": ("p0", _inf_root, "root_pos", "NaN or inf"),
    "wrong root shape": ("p0", _short_root, "root_pos", "must be (60, 3)"),
}


@pytest.mark.parametrize("case", sorted(BAD_MOTION_ARRAYS))
def test_bad_motion_array(tmp_path, capsys, case):
    piece, edit, field, words = BAD_MOTION_ARRAYS[case]
    root = make_corpus(tmp_path)
    f = root / f"pieces/{piece}/motion.npz"
    with np.load(f) as z:
        arrs = {k: z[k] for k in z.files}
    edit(arrs)
    save_npz(f, arrs)
    _expect(root, capsys, f"{piece}/motion.npz", field, words)


def test_corrupt_motion_file(tmp_path, capsys):
    root = make_corpus(tmp_path)
    (root / "pieces/p0/motion.npz").write_bytes(b"not a zip")
    _expect(root, capsys, "p0/motion.npz", None, "unreadable .npz")


def test_nan_bar_time_in_json(tmp_path, capsys):
    root = make_corpus(tmp_path)
    pj = root / "pieces/p0/piece.json"
    pj.write_text(pj.read_text().replace('"bars": [\n  0.1,', '"bars": [\n  NaN,'))
    _expect(root, capsys, "p0/piece.json", "bars[0]", "finite number")


# ----------------------------------------------------------------------------- bad JSON


@pytest.mark.parametrize(
    "rel,text,file_part,words",
    [
        ("pieces/p1/piece.json", None, "p1/piece.json", "not valid JSON"),
        ("corpus.json", '{"format": "learn2dance.corpus",,}', "corpus.json", "not valid JSON"),
        ("skeletons/sk.json", "{joints: []}", "skeletons/sk.json", "JSON"),
    ],
)
def test_unparsable_json(tmp_path, capsys, rel, text, file_part, words):
    root = make_corpus(tmp_path)
    f = root / rel
    f.write_text(f.read_text()[:-20] if text is None else text)
    _expect(root, capsys, file_part, None, words)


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
