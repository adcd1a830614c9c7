"""`l2d corpus bvh`, the bars-file reader and the synthesis timeline (hold before/after,
frame alignment, BVH written by the pipeline read back by two parsers)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import soundfile as sf

from learn2dance.offline.corpus.format import load_corpus
from learn2dance.offline.synthesis.synth import downbeats_to_bars, read_bars_file, synthesize_motion
from learn2dance.offline.training.figure_models import train_figure_models
from learn2dance.realtime.cli.main import main
from learn2dance.realtime.errors import CorpusError, ParameterError
from learn2dance.realtime.motion.bvh import read_bvh, write_bvh
from learn2dance.realtime.motion.figure_models import FigureModels
from tests.support.motion import tiny_corpus, tiny_skeleton


def test_bars_file_formats(tmp_path):
    p = tmp_path / "b.json"
    p.write_text(json.dumps({"bars": [0.5, 2.0, 3.5]}))
    np.testing.assert_allclose(read_bars_file(p), [0.5, 2.0, 3.5])
    p.write_text(json.dumps({"downbeats": [1.0, 3.0, 5.0]}))
    np.testing.assert_allclose(read_bars_file(p), [1.0, 3.0, 5.0, 7.0])
    np.testing.assert_allclose(read_bars_file(p, duration_s=6.0), [1.0, 3.0, 5.0, 6.0])
    p.write_text(json.dumps([0.0, 1.0, 2.0]))
    np.testing.assert_allclose(read_bars_file(p), [0, 1, 2])
    p.write_text(json.dumps({"bars": [0.0, 2.0, 1.0]}))
    with pytest.raises(CorpusError, match=r"bars\[2\]"):
        read_bars_file(p)
    np.testing.assert_allclose(downbeats_to_bars(np.array([0.0, 2.0])), [0, 2, 4])


@pytest.fixture(scope="module")
def fm(tmp_path_factory):
    root = tiny_corpus(tmp_path_factory.mktemp("tiny") / "c", n_pieces=2)
    meta, arrays = train_figure_models(
        load_corpus(root), ["A", "B", "C#1/2", "C#2/2"], n_states=3, seed=0
    )
    return FigureModels.from_model(meta, arrays)


def test_synthesize_motion_holds_and_aligns(fm, tmp_path):
    bars = np.array([1.0, 2.5, 4.1, 5.6])
    units = ["A", "B", "A"]
    fps = 24.0
    ft = np.arange(int(7.0 * fps)) / fps
    root, ang = synthesize_motion(fm, units, bars, ft, np.random.default_rng(0))
    assert ang.shape == (ft.size, 5, 3) and root.shape == (ft.size, 3)
    before = ft < bars[0]
    after = ft > bars[-1] + 0.2
    assert np.all(ang[before] == ang[0]) and np.all(ang[after] == ang[-1])
    assert np.abs(ang[(ft > 1.2) & (ft < 5.0)].std(axis=0)).max() > 1.0  # it dances
    r2, a2 = synthesize_motion(fm, units, bars, ft, np.random.default_rng(0))
    np.testing.assert_array_equal(a2, ang)
    # what l2d synth writes reads back identically with our reader and with `bvh`
    out = write_bvh(tmp_path / "o.bvh", fm.skeleton, root, ang, fps)
    m = read_bvh(out)
    np.testing.assert_array_equal(m.angles, ang)
    np.testing.assert_array_equal(m.root_pos, root)
    bvh = pytest.importorskip("bvh")
    other = bvh.Bvh(out.read_text())
    assert other.nframes == ft.size and other.frame_time == pytest.approx(1 / fps)
    for j, name in enumerate(fm.skeleton.names):
        vals = np.array(
            other.frames_joint_channels(name, ["Zrotation", "Xrotation", "Yrotation"]), float
        )
        np.testing.assert_array_equal(vals, ang[:, j])


def test_corpus_bvh_command_new_and_existing(tmp_path, rng, capsys):
    sk = tiny_skeleton()
    n = 150
    ang = np.cumsum(rng.normal(0, 1, size=(n, 5, 3)), axis=0)
    root = np.zeros((n, 3))
    bvh_path = write_bvh(tmp_path / "take.bvh", sk, root, ang, 30.0)
    sr = 8000
    sf.write(str(tmp_path / "music.wav"), np.zeros(int(5.5 * sr), np.float32), sr)
    labels = tmp_path / "labels.txt"
    labels.write_text("# start label [bars]\n0.5 A\n1.7 C 2\n4.1 B\n5.2\n")
    out = tmp_path / "corpus"
    rc = main(
        [
            "corpus",
            "bvh",
            str(bvh_path),
            str(tmp_path / "music.wav"),
            str(labels),
            str(out),
            "--meter",
            "3",
            "--units",
            "cm",
        ]
    )
    assert rc == 0
    c = load_corpus(out, deep=True)
    p = c.pieces[0]
    assert p.figures == [("A", 1), ("C", 2), ("B", 1)]
    np.testing.assert_allclose(p.bar_times, [0.5, 1.7, 2.9, 4.1, 5.2])
    assert p.bar_unit_labels() == ["A", "C#1/2", "C#2/2", "B"]
    mo = p.load_motion()
    from learn2dance.realtime.motion.kinematics import forward_kinematics

    # --reorder all (default) may change Euler orders; the motion (FK) is the same
    p_in, _ = forward_kinematics(sk, root, ang)
    p_out, _ = forward_kinematics(mo.skeleton, mo.root_pos, mo.angles)
    np.testing.assert_allclose(p_out, p_in, atol=1e-3)
    # a second take (JSON labels, resampled to 15 fps) goes into the same corpus
    lj = tmp_path / "l.json"
    lj.write_text(json.dumps({"meter": 3, "bars": [0.0, 1.0, 2.0], "labels": ["B", "A"]}))
    rc = main(
        [
            "corpus",
            "bvh",
            str(bvh_path),
            str(tmp_path / "music.wav"),
            str(lj),
            str(out),
            "--fps",
            "15",
        ]
    )
    assert rc == 0
    c = load_corpus(out, deep=True)
    assert [q.id for q in c.pieces] == ["b000", "b001"]
    assert c.pieces[1].load_motion().fps == 15.0 and c.pieces[1].load_motion().n_frames == 75
    # labels that do not fit the audio are refused with the file and field named
    lj.write_text(json.dumps({"bars": [0.0, 9.0], "labels": ["A"]}))
    assert (
        main(
            [
                "corpus",
                "bvh",
                str(bvh_path),
                str(tmp_path / "music.wav"),
                str(lj),
                str(tmp_path / "c2"),
            ]
        )
        == 1
    )
    assert "bars[1]" in capsys.readouterr().err
    assert (
        main(["corpus", "bvh", str(bvh_path), str(tmp_path / "music.wav"), str(lj), str(out)]) == 1
    )
    assert [q.id for q in load_corpus(out).pieces] == ["b000", "b001"]  # corpus unharmed


def test_reorder_joints_keeps_fk_and_leaves_gimbal(rng):
    from learn2dance.offline.corpus.bvh_import import reorder_joints
    from learn2dance.realtime.motion.kinematics import forward_kinematics

    sk = tiny_skeleton()
    sk.orders[0] = "ZYX"
    ang = rng.normal(0, 20, size=(40, 5, 3))
    ang[:, 0, 1] = 87 + rng.normal(0, 1, 40)  # root near gimbal lock (middle angle ~90)
    sk2, ang2 = reorder_joints(sk, ang, list(range(5)))
    assert sk2.orders[0] != "ZYX" and np.abs(ang2[:, 0, 1]).max() < 60
    p1, _ = forward_kinematics(sk, np.zeros((40, 3)), ang)
    p2, _ = forward_kinematics(sk2, np.zeros((40, 3)), ang2)
    np.testing.assert_allclose(p1, p2, atol=1e-9)


def test_beat_warped_phase_knots():
    from learn2dance.realtime.motion.figure_models import bar_phase_knots

    kt, kp = bar_phase_knots(0.0, 3.0, np.array([-0.5, 0.0, 0.8, 2.0, 3.0]), 3)
    np.testing.assert_allclose(kt, [0.0, 0.8, 2.0, 3.0])
    np.testing.assert_allclose(kp, [0, 1 / 3, 2 / 3, 1])
    # wrong beat count or no beats: time-linear
    for beats in (np.array([1.0]), None):
        kt, kp = bar_phase_knots(0.0, 3.0, beats, 3)
        np.testing.assert_allclose(kt, [0, 3]) and np.testing.assert_allclose(kp, [0, 1])


def test_synthesize_motion_follows_uneven_beats(fm):
    bars = np.array([0.0, 1.5, 3.0])
    ft = np.arange(0, 3.0, 1 / 30)
    even = synthesize_motion(
        fm, ["A", "A"], bars, ft, np.random.default_rng(0), meter=3, variation=0.0
    )[1]
    beats = np.array([0.0, 0.3, 0.9, 1.5, 1.8, 2.4])  # second beat early in each bar
    warped = synthesize_motion(
        fm, ["A", "A"], bars, ft, np.random.default_rng(0), meter=3, variation=0.0, beats=beats
    )[1]
    # the pose of the second beat (phase 1/3) is at 0.3 s with these beats, at 0.5 s evenly
    k_even, k_warp = 15, 9
    np.testing.assert_allclose(warped[k_warp], even[k_even], atol=1.0)
    assert np.abs(warped[k_even] - even[k_even]).max() > 1.0


def test_synthesize_motion_beat_accent_puts_kinematic_beats_on_beats(fm):
    """The beat accent time warp moves the generated motion's speed minima (kinematic
    beats, AIST++) onto the music beats: BAS rises, the beat poses stay where they were."""
    from learn2dance.offline.evaluation.motion_metrics import beat_alignment_score, kinematic_beats
    from learn2dance.realtime.motion.kinematics import forward_kinematics

    bars = np.arange(0.0, 13.5, 1.5)  # 8 bars of 3 beats at 120 BPM
    beats = np.arange(0.0, 12.0 + 1e-9, 0.5)
    ft = np.arange(0, 12.0, 1 / 30)
    units = ["A", "B"] * 4

    def run(accent: float) -> tuple[np.ndarray, np.ndarray]:
        return synthesize_motion(
            fm, units, bars, ft, np.random.default_rng(0), meter=3, beats=beats, accent=accent
        )

    (r0, a0), (r1, a1) = run(0.0), run(0.4)
    bas = []
    for root, ang in ((r0, a0), (r1, a1)):
        pos, _ = forward_kinematics(fm.skeleton, root, ang)
        bas.append(beat_alignment_score(kinematic_beats(pos, 30.0), beats, sigma_s=0.05))
    assert bas[1] > bas[0] + 0.1, bas
    with pytest.raises(ParameterError):
        run(1.2)
