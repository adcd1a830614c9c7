"""`l2d corpus check` refuses motion entirely outside the bars; `l2d corpus bvh` refuses
--fps <= 0, --meter outside 1-16, motion that misses the bars (--offset-s), and blames a
bad labels file on that file (not on the piece.json it would have written)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import soundfile as sf

from learn2dance.realtime.cli.main import main
from learn2dance.realtime.motion.bvh import write_bvh
from tests.support.corpora import chord_corpus
from tests.support.motion import tiny_skeleton


def test_check_reports_motion_that_misses_the_bars(tmp_path, capsys):
    root = chord_corpus(tmp_path / "c", [3, 3], motion=True)
    assert main(["corpus", "check", str(root)]) == 0
    pj = root / "pieces" / "p1" / "piece.json"
    d = json.loads(pj.read_text())
    d["motion"]["start_s"] = 1000.0
    pj.write_text(json.dumps(d))
    capsys.readouterr()
    assert main(["corpus", "check", str(root)]) == 1
    err = capsys.readouterr().err
    assert "p1/piece.json" in err and "field 'motion.start_s'" in err
    assert "piece 'p1'" in err and "does not overlap the bars" in err
    # motion that covers only part of the bars is fine
    d["motion"]["start_s"] = 5.5
    pj.write_text(json.dumps(d))
    assert main(["corpus", "check", str(root)]) == 0


@pytest.fixture
def take(tmp_path):
    """A 5 s BVH take, 5.5 s of music and a text labels file (4 bars)."""
    sk = tiny_skeleton()
    n = 150
    ang = np.cumsum(np.random.default_rng(0).normal(0, 1, size=(n, 5, 3)), axis=0)
    bvh = write_bvh(tmp_path / "take.bvh", sk, np.zeros((n, 3)), ang, 30.0)
    wav = tmp_path / "music.wav"
    sf.write(str(wav), np.zeros(int(5.5 * 8000), np.float32), 8000)
    labels = tmp_path / "labels.txt"
    labels.write_text("0.5 A\n1.7 C 2\n4.1 B\n5.2\n")
    return bvh, wav, labels


def _bvh(take, labels, out, *opts: str) -> int:
    bvh, wav, _ = take
    return main(["corpus", "bvh", str(bvh), str(wav), str(labels), str(out), *opts])


def test_corpus_bvh_rejects_motion_outside_the_audio(take, tmp_path, capsys):
    out = tmp_path / "corpus"
    assert _bvh(take, take[2], out, "--offset-s", "1000") == 1
    err = capsys.readouterr().err
    assert "--offset-s 1000" in err and "take.bvh" in err and "does not overlap the bars" in err
    assert not (out / "corpus.json").exists() and not (out / "pieces" / "b000").exists()
    assert _bvh(take, take[2], out, "--offset-s", "2") == 0  # partly outside: fine


@pytest.mark.parametrize("fps", ["0", "-30", "5000"])
def test_corpus_bvh_rejects_fps_not_positive(take, tmp_path, capsys, fps):
    out = tmp_path / "corpus"
    assert _bvh(take, take[2], out, "--fps", fps) == 1
    err = capsys.readouterr().err
    assert "--fps must be a frame rate in (0, 1000]" in err and "leave --fps out" in err
    assert not (out / "corpus.json").exists()


def test_corpus_bvh_rejects_meter_option_out_of_range(take, tmp_path, capsys):
    out = tmp_path / "corpus"
    assert _bvh(take, take[2], out, "--meter", "0") == 1
    err = capsys.readouterr().err
    assert "--meter must be an integer number of beats per bar (1-16), got 0" in err
    assert "piece.json" not in err and not (out / "corpus.json").exists()


@pytest.mark.parametrize(
    "content, field, words",
    [
        ({"meter": 0, "bars": [0.5, 1.5], "labels": ["A"]}, "meter", "(1-16), got 0"),
        ({"meter": 3, "bars": [0.5, 2.5, 1.5], "labels": ["A", "B"]}, "bars[2]", "increase"),
        ({"meter": 3, "bars": [0.5, 1.5, 2.5], "labels": ["A"]}, "figures", "label count"),
        ({"meter": 3, "bars": [0.5, 9.0], "labels": ["A"]}, "bars[1]", "outside the audio"),
        ({"meter": 3, "bars": [0.5, "x"], "labels": ["A"]}, "bars[1]", "finite number"),
        (
            {"meter": 3, "bars": [0.5, 1.5], "figures": [{"label": "", "bars": 1}]},
            "figures[0].label",
            "non-empty string",
        ),
    ],
)
def test_corpus_bvh_blames_a_bad_labels_file_on_that_file(
    take, tmp_path, capsys, content, field, words
):
    lj = tmp_path / "labels.json"
    lj.write_text(json.dumps(content))
    out = tmp_path / "corpus"
    assert _bvh(take, lj, out) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert f"{lj}: field '{field}'" in err and words in err, err
    assert "piece.json" not in err
    assert not (out / "corpus.json").exists() and not (out / "pieces" / "b000").exists()


def test_corpus_bvh_text_labels_errors_name_the_labels_file(take, tmp_path, capsys):
    lt = tmp_path / "bad.txt"
    lt.write_text("0.5 A\n1.7 B two\n3.0\n")
    assert _bvh(take, lt, tmp_path / "corpus") == 1
    err = capsys.readouterr().err
    assert f"{lt}: field 'line 2'" in err
    lt.write_text("0.5 A\n1.7 B\n9.0\n")  # ends after the 5.5 s of music
    assert _bvh(take, lt, tmp_path / "corpus") == 1
    err = capsys.readouterr().err
    assert f"{lt}: field 'bars[2]'" in err and "outside the audio" in err and "music.wav" in err
