"""The beat evaluation reads any folder of annotated audio (``eval_beats.py --beats-dir``),
not only the three clips of ../shared/data/beats: annotation formats and file pairing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import soundfile as sf

import tests.benchmarks.eval_beats as eval_beats  # noqa: E402


def _wav(path: Path, seconds: float = 1.0) -> None:
    sf.write(path, np.zeros(int(8000 * seconds), np.float32), 8000)


def test_annotation_formats(tmp_path):
    a = tmp_path / "a.beats"
    a.write_text("# comment\n0.5 1\n1.0 2\n1.5 3\n2.0 1\n")
    t, p = eval_beats.read_beat_annotation(a)
    assert np.allclose(t, [0.5, 1.0, 1.5, 2.0]) and list(p) == [1, 2, 3, 1]
    b = tmp_path / "b.txt"
    b.write_text("0.25\n0.75\n1.25\n")
    t, p = eval_beats.read_beat_annotation(b)
    assert np.allclose(t, [0.25, 0.75, 1.25]) and p is None
    c = tmp_path / "c.csv"
    c.write_text("beats,metre_auto\n0.1,1\n0.3,2\n0.5,1\n")
    t, p = eval_beats.read_beat_annotation(c)
    assert np.allclose(t, [0.1, 0.3, 0.5]) and list(p) == [1, 2, 1]
    d = tmp_path / "d.tsv"
    d.write_text("time\tposition\n1.0\t1\n0.5\t4\n")  # unsorted: sorted by time
    t, p = eval_beats.read_beat_annotation(d)
    assert np.allclose(t, [0.5, 1.0]) and list(p) == [4, 1]


def test_folder_pairs_audio_with_annotations(tmp_path):
    # GTZAN-style pairs at the top level
    _wav(tmp_path / "song1.wav")
    (tmp_path / "song1.beats").write_text("0.1 1\n0.6 2\n")
    _wav(tmp_path / "unannotated.wav")
    # one audio + one .beats of another name in a subfolder (the Greek clip's layout)
    sub = tmp_path / "piece"
    sub.mkdir()
    _wav(sub / "audio.flac")
    (sub / "other_name.beats").write_text("0.2\n0.7\n")
    rows = eval_beats.ds_beats(tmp_path)
    names = sorted(r[0] for r in rows)
    assert names == ["piece", "song1"], names
    song1 = next(r for r in rows if r[0] == "song1")
    assert np.allclose(song1[3], [0.1, 0.6]) and np.allclose(song1[4], [0.1])
    piece = next(r for r in rows if r[0] == "piece")
    assert piece[4] is None
