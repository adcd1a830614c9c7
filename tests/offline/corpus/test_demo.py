"""The procedural demo corpus: valid, deterministic, and carrying its designed structure.

Most tests read the session fixture ``demo_corpus_dir`` (8 pieces, seed 0); the
determinism tests generate 2-piece corpora of their own.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from learn2dance.offline.corpus import demo as dc
from learn2dance.offline.corpus.format import load_corpus
from learn2dance.realtime.cli.main import main as l2d_main
from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.kinematics import forward_kinematics
from tests.support.chroma import bar_chroma

#: the music-carries-patterns margin: mean within-pattern chroma distance must be below
#: this fraction of the mean between-pattern distance (overall, and for each pattern).
#: Measured (tests/benchmarks/bench_democorpus.py): 8-piece seed-0 corpus 0.18 overall,
#: 0.23 for the worst pattern; 16-piece default corpus 0.19 / 0.23. 0.5 leaves 2x headroom.
CHROMA_MARGIN = 0.5


def _files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


@pytest.fixture(scope="module")
def demo(demo_corpus_dir):
    return load_corpus(demo_corpus_dir, deep=True)


@pytest.fixture(scope="module")
def chroma(demo):
    """(bar chroma (N, 12), bar pattern (N,), piece index (N,)) over the whole corpus."""
    feats, pats, piece = [], [], []
    for i, p in enumerate(demo.pieces):
        y, sr = p.load_audio()
        feats.append(bar_chroma(y, sr, p.bar_times))
        pats += p.source["bar_patterns"]
        piece += [i] * p.n_bars
    return np.concatenate(feats), np.array(pats), np.array(piece)


# ----------------------------------------------------------------------------- generation


def test_generate_and_check_via_cli(tmp_path, capsys):
    out = tmp_path / "cd"
    assert l2d_main(["corpus", "demo", str(out), "--pieces", "3", "--seed", "5"]) == 0
    cap = capsys.readouterr()
    assert "[3/3] p002" in cap.err  # progress per piece on stderr
    assert "corpus 'demo-seed5': OK" in cap.out and "pieces   3" in cap.out
    assert l2d_main(["corpus", "check", str(out)]) == 0
    c = load_corpus(out, deep=True)
    assert len(c.pieces) == 3 and all(p.has_audio and p.has_motion for p in c.pieces)


def test_bad_arguments_raise_parameter_error(tmp_path):
    with pytest.raises(ParameterError, match="n_pieces"):
        dc.generate_demo_corpus(tmp_path, n_pieces=0)
    with pytest.raises(ParameterError, match="sample_rate"):
        dc.generate_demo_corpus(tmp_path, n_pieces=1, sample_rate=100)


def test_same_seed_gives_byte_identical_files(tmp_path):
    """Same seed -> the same bytes, also from another process with another hash seed."""
    a = _files(dc.generate_demo_corpus(tmp_path / "a", seed=3, n_pieces=2))
    code = (
        "from learn2dance.offline.corpus.demo import generate_demo_corpus as g; "
        f"g({str(tmp_path / 'b')!r}, seed=3, n_pieces=2)"
    )
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    subprocess.run([sys.executable, "-c", code], check=True, env=env)
    b = _files(tmp_path / "b")
    assert "pieces/p000/audio.wav" in a and "pieces/p001/motion.npz" in a
    assert a.keys() == b.keys()
    for k in a:
        assert a[k] == b[k], f"{k} differs between two runs with the same seed"
    c = _files(dc.generate_demo_corpus(tmp_path / "c", seed=4, n_pieces=2))
    for k in ("pieces/p000/audio.wav", "pieces/p000/motion.npz", "pieces/p000/piece.json"):
        assert a[k] != c[k], f"{k} is the same for seeds 3 and 4"


def test_wav_is_16_bit_at_the_requested_rate(demo):
    import soundfile as sf

    info = sf.info(str(demo.pieces[0].audio_file))
    assert info.subtype == "PCM_16" and info.samplerate == 22050 and info.channels == 1


# ----------------------------------------------------------------------------- structure


def test_sizes_meters_and_tempo(demo):
    assert len(demo.pieces) == 8
    assert {p.meter for p in demo.pieces} == {3, 4}
    n_change = 0
    for p in demo.pieces:
        assert 24 <= p.n_bars <= 64
        bpm = 60.0 / np.diff(p.beats[:, 0])
        assert bpm.min() >= 70 - 0.01 and bpm.max() <= 140 + 0.01  # JSON keeps 1 us
        # beats: positions 1..meter, downbeats exactly at the bar starts
        assert list(p.beats[: p.meter, 1]) == list(range(1, p.meter + 1))
        down = p.beats[p.beats[:, 1] == 1, 0]
        np.testing.assert_allclose(down, p.bar_times[:-1], atol=1e-5)
        start, end = p.source["tempo_bpm"]
        n_change += abs(end - start) > 3
        assert abs(bpm[0] - start) < 0.1 and abs(bpm[-1] - end) < 0.1
        # bars follow the tempo curve: bar length = meter beats of the local tempo
        beat_len = np.diff(np.append(p.beats[:, 0], p.bar_times[-1]))
        bar_len = beat_len.reshape(-1, p.meter).sum(1)
        np.testing.assert_allclose(np.diff(p.bar_times), bar_len, atol=1e-5)
    assert n_change >= 1, "no piece with a gradual tempo change"


def test_ground_truth_mapping_is_many_to_many(demo):
    gt = demo.ground_truth
    assert gt == json.loads(json.dumps(dc.ground_truth()))
    assert 6 <= len(gt["patterns"]) <= 10 and 10 <= len(gt["figures"]) <= 16
    pf, fp = gt["pattern_figures"], gt["figure_patterns"]
    assert all(1 <= len(v) <= 3 for v in pf.values())
    assert all(1 <= len(v) <= 3 for v in fp.values())
    assert any(len(v) > 1 for v in pf.values()) and any(len(v) > 1 for v in fp.values())
    for f, pats in fp.items():  # the two views agree
        assert all(f in pf[p] for p in pats)
    for f, group in gt["exchangeable_groups"].items():
        assert f not in group
        assert set(group) == {g for p in fp[f] for g in pf[p]} - {f}
    assert any(n == 2 for n in gt["figure_bars"].values())
    forb = {tuple(x) for x in gt["forbidden_transitions"]}
    assert forb and all(b not in gt["allowed_transitions"][a] for a, b in forb)


def test_labels_obey_mapping_and_grammar(demo):
    gt = demo.ground_truth
    allowed, fp = gt["allowed_transitions"], gt["figure_patterns"]
    seen_multi = seen_labels = 0
    seen = set()
    for p in demo.pieces:
        pats = p.source["bar_patterns"]
        assert len(pats) == p.n_bars
        for lab, b0, n in p.figure_spans():
            assert n == gt["figure_bars"][lab]
            for b in range(b0, b0 + n):  # every bar of a multi-bar figure is compatible
                assert pats[b] in fp[lab], (p.id, b, lab, pats[b])
            seen_multi += n > 1
            seen.add(lab)
        for (a, _), (b, _) in zip(p.figures, p.figures[1:], strict=False):
            assert b in allowed[a], (p.id, a, b)
        seen_labels += len(p.figures)
    assert seen_multi > 0 and len(seen) >= 10


def test_music_has_repeated_phrases(demo):
    for p in demo.pieces:
        pats, plen = p.source["bar_patterns"], p.source["phrase_bars"]
        phrases = [tuple(pats[i : i + plen]) for i in range(0, p.n_bars, plen)]
        assert len(set(phrases)) < len(phrases), f"{p.id}: no phrase repeats"


def test_music_informs_figures_above_chance_and_majority(demo):
    """Pattern -> most frequent figure (fit on half the pieces) beats the majority figure."""
    train, test = demo.pieces[::2], demo.pieces[1::2]
    counts: dict[str, dict[str, int]] = {}
    for p in train:
        for pat, lab in zip(p.source["bar_patterns"], p.bar_unit_labels(), strict=True):
            counts.setdefault(pat, {}).setdefault(lab, 0)
            counts[pat][lab] += 1
    best = {pat: max(c, key=c.get) for pat, c in counts.items()}
    allc = {}
    for c in counts.values():
        for lab, n in c.items():
            allc[lab] = allc.get(lab, 0) + n
    majority = max(allc, key=allc.get)
    y = [lab for p in test for lab in p.bar_unit_labels()]
    pred = [best.get(pat, majority) for p in test for pat in p.source["bar_patterns"]]
    acc = np.mean([a == b for a, b in zip(pred, y, strict=True)])
    acc_major = np.mean([lab == majority for lab in y])
    chance = 1.0 / len(allc)
    assert acc > acc_major + 0.25 and acc > 4 * chance, (acc, acc_major, chance)


# ----------------------------------------------------------------------------- music


def test_music_carries_its_patterns(chroma):
    """Bars of the same pattern are closer in chroma (C4..B8) than bars of different
    patterns: mean within < CHROMA_MARGIN x mean between, for every pattern too."""
    x, pats, _ = chroma
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    same = pats[:, None] == pats[None]
    off = ~np.eye(len(pats), dtype=bool)
    within, between = d[same & off].mean(), d[~same].mean()
    assert within < CHROMA_MARGIN * between, (within, between)
    for q in np.unique(pats):
        m = pats == q
        w = d[np.ix_(m, m)][~np.eye(m.sum(), dtype=bool)].mean()
        assert w < CHROMA_MARGIN * d[np.ix_(m, ~m)].mean(), q


def test_patterns_recognisable_across_pieces(chroma):
    """Nearest chroma centroid (fit on even pieces) recognises the pattern of bars of
    the odd pieces."""
    x, pats, piece = chroma
    tr, te = piece % 2 == 0, piece % 2 == 1
    labels = np.unique(pats[tr])
    cent = np.stack([x[tr & (pats == q)].mean(0) for q in labels])
    pred = labels[np.argmin(np.linalg.norm(x[te][:, None] - cent[None], axis=-1), axis=1)]
    assert np.mean(pred == pats[te]) > 0.9


def test_downbeat_is_accented(demo):
    """The loudest onset of a bar is on beat 1 (kick accent): short-time energy right
    after downbeats exceeds that after other beats."""
    p = demo.pieces[0]
    y, sr = p.load_audio()
    e = []
    for t, pos in p.beats:
        i = int(t * sr)
        e.append((pos, float(np.sum(y[i : i + int(0.05 * sr)] ** 2))))
    e = np.array(e)
    assert e[e[:, 0] == 1, 1].mean() > 1.3 * e[e[:, 0] != 1, 1].mean()


# ----------------------------------------------------------------------------- motion


def test_skeleton():
    sk = dc.demo_skeleton()
    assert 18 <= sk.n_joints <= 24 and sk.units == "cm"
    assert set(sk.orders) == {"ZXY"}
    for n in (
        "Hips",
        "Spine",
        "Chest",
        "Neck",
        "Head",
        "LeftShoulder",
        "LeftArm",
        "LeftForeArm",
        "LeftHand",
        "RightUpLeg",
        "RightLeg",
        "RightFoot",
        "RightToe",
    ):
        sk.index(n)
    pos, _ = forward_kinematics(sk, np.array([[0.0, 94.0, 0.0]]), np.zeros((1, sk.n_joints, 3)))
    assert abs(pos[0, sk.index("LeftToe"), 1]) < 1e-9  # rest pose stands on the floor
    assert pos[0, sk.index("LeftToe"), 2] > 0  # toes point forward (+z)
    assert pos[0, sk.index("LeftHand"), 0] > 0  # the dancer's left is +x


def test_motion_alignment_floor_and_posture(demo):
    for p in demo.pieces:
        m = p.load_motion()
        assert m.fps == 30.0 and m.start_s == pytest.approx(p.bar_times[0], abs=1e-6)
        t = m.frame_times()
        assert t[-1] >= p.bar_times[-1] - 1 / m.fps and t[-1] <= p.bar_times[-1]
        floor = dc.foot_floor_height(m.root_pos, m.angles)
        assert np.abs(floor).max() < 0.5, p.id  # lowest foot point on y = 0 (float32)
        pos, _ = forward_kinematics(m.skeleton, m.root_pos, m.angles)
        sk = m.skeleton
        head, hips = pos[:, sk.index("Head"), 1], pos[:, sk.index("Hips"), 1]
        assert np.all(head > hips + 40), p.id
        assert 60 < hips.min() and hips.max() < 100, p.id
        feet = pos[:, [sk.index("LeftFoot"), sk.index("RightFoot")], 1]
        assert feet.min() > 0 and np.all(feet.max(1) < hips + 10)  # a kick reaches hip height
        assert np.all(feet.min(1) < 12)  # one foot always stays down


def test_motion_is_smooth(demo):
    """No jumps: per-frame change of every angle < 40 deg and of the root < 6 cm,
    including at figure boundaries."""
    for p in demo.pieces:
        m = p.load_motion()
        assert np.abs(np.diff(m.angles, axis=0)).max() < 40, p.id
        assert np.linalg.norm(np.diff(m.root_pos, axis=0), axis=1).max() < 6, p.id


def test_figures_are_distinct_in_motion(demo):
    """Each bar unit's motion, resampled to 12 phases per bar, is recognised by nearest
    centroid (fit on even pieces, tested on odd ones): figures differ visibly."""
    feats, labs, piece = [], [], []
    for i, p in enumerate(demo.pieces):
        m = p.load_motion()
        t = m.frame_times()
        x = np.concatenate([m.angles.reshape(len(t), -1), m.root_pos[:, [0, 2]]], axis=1)
        for b, lab in enumerate(p.bar_unit_labels()):
            ph = p.bar_times[b] + (np.arange(12) + 0.5) / 12 * (p.bar_times[b + 1] - p.bar_times[b])
            feats.append(
                np.stack([np.interp(ph, t, x[:, k]) for k in range(x.shape[1])], 1).ravel()
            )
            labs.append(f"{lab}@{p.meter}")
            piece.append(i)
    x, labs, piece = np.array(feats), np.array(labs), np.array(piece)
    tr, te = piece % 2 == 0, piece % 2 == 1
    known = np.unique(labs[tr])
    te &= np.isin(labs, known)
    cent = np.stack([x[tr & (labs == q)].mean(0) for q in known])
    pred = known[np.argmin(np.linalg.norm(x[te][:, None] - cent[None], axis=-1), axis=1)]
    assert np.mean(pred == labs[te]) > 0.9
