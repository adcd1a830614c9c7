"""The field's metrics (offline.dance_features, offline.dance_metrics): the kinetic features
against a direct per-frame evaluation and closed forms, the geometric features on poses whose
answer is known, and the whole report: real demo dance against known-bad motion (frozen,
jittered, floating, skating), which must score worse than the real-vs-real floor."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.offline.corpus.demo import demo_skeleton
from learn2dance.offline.corpus.format import load_corpus
from learn2dance.offline.evaluation.dance_features import (
    SMPL_JOINTS,
    geometric_features,
    kinetic_features,
    smpl_joint_indices,
)
from learn2dance.offline.evaluation.dance_metrics import (
    DanceClip,
    bailando_bas,
    clip_metrics,
    frechet_distance,
    jump_frames,
    motion_report,
)
from learn2dance.realtime.motion.kinematics import forward_kinematics


def _kinetic_direct(p: np.ndarray, dt: float, w: int = 2) -> np.ndarray:
    """The kinetic features frame by frame, window by window (no cumulative sums)."""
    t, j = p.shape[:2]
    out = np.zeros((j, 3))
    for i in range(1, t):
        vs = [p[i + k] - p[i + k - 1] for k in range(-w, w + 1) if i + k - 1 >= 0 and i + k < t]
        v = np.mean(vs, axis=0) / dt
        acc = [
            (p[i + k + 1] - 2 * p[i + k] + p[i + k - 1]) / dt**2
            for k in range(-w, w + 1)
            if i + k - 1 >= 0 and i + k + 1 < t
        ]
        out[:, 0] += np.linalg.norm(v[:, [0, 2]], axis=1) ** 2
        out[:, 1] += v[:, 1] ** 2
        out[:, 2] += np.linalg.norm(np.mean(acc, axis=0), axis=1)
    return (out / (t - 1)).reshape(-1)


def test_kinetic_features_match_the_direct_evaluation_and_closed_forms(rng):
    p = rng.normal(size=(40, 3, 3)).cumsum(axis=0) * 0.01
    np.testing.assert_allclose(kinetic_features(p), _kinetic_direct(p, 1 / 60), rtol=1e-5)
    # constant velocity (0.3, 0.4, 0) m/s: horizontal energy 0.09, vertical 0.16, no acceleration
    t = np.arange(30) / 60
    q = np.zeros((30, 1, 3))
    q[:, 0, 0], q[:, 0, 1] = 0.3 * t, 0.4 * t
    np.testing.assert_allclose(kinetic_features(q), [0.09, 0.16, 0.0], atol=1e-6)


def _stand(n: int = 10) -> np.ndarray:
    """A standing SMPL-like figure (T, 24, 3), metres, y up, facing +z, left = +x."""
    pos = {
        "root": (0, 0.9, 0), "lhip": (0.1, 0.85, 0), "rhip": (-0.1, 0.85, 0),
        "belly": (0, 1.0, 0), "lknee": (0.1, 0.48, 0), "rknee": (-0.1, 0.48, 0),
        "spine": (0, 1.12, 0), "lankle": (0.1, 0.08, 0), "rankle": (-0.1, 0.08, 0),
        "chest": (0, 1.25, 0), "ltoes": (0.1, 0.0, 0.12), "rtoes": (-0.1, 0.0, 0.12),
        "neck": (0, 1.45, 0), "linshoulder": (0.08, 1.4, 0), "rinshoulder": (-0.08, 1.4, 0),
        "head": (0, 1.6, 0), "lshoulder": (0.18, 1.4, 0), "rshoulder": (-0.18, 1.4, 0),
        "lelbow": (0.2, 1.12, 0), "relbow": (-0.2, 1.12, 0), "lwrist": (0.2, 0.88, 0),
        "rwrist": (-0.2, 0.88, 0), "lhand": (0.2, 0.8, 0), "rhand": (-0.2, 0.8, 0),
    }  # fmt: skip
    return np.repeat(np.array([pos[n] for n in SMPL_JOINTS], float)[None], n, axis=0)


def test_geometric_features_on_known_poses():
    g = geometric_features(_stand())
    assert g.shape == (32,)
    assert g[19] == 0 and g[20] == 0  # straight knees: 180 degrees, not in (0, 110)
    bent = _stand()
    bent[:, SMPL_JOINTS.index("rankle")] = (-0.1, 0.48, -0.4)  # shin back: knee at 90 deg
    assert geometric_features(bent)[19] == 1 and geometric_features(bent)[20] == 0
    fast = _stand(20)
    fast[:, SMPL_JOINTS.index("rwrist"), 2] = np.arange(20) * 0.02  # 2.4 m/s (Bailando's 1/120)
    gf = geometric_features(fast)
    assert gf[12] == 1 and gf[13] == 0  # right wrist fast, left wrist not


def test_geometric_feature_28_is_the_upright_trunk():
    # neck - root against the y axis: 0 degrees when upright, so not in (70, 110)
    assert geometric_features(_stand())[28] == 0
    lying = _stand()
    lying[:, SMPL_JOINTS.index("neck")] = (0, 0.9, 0.55)
    assert geometric_features(lying)[28] == 1


def test_bailando_bas_averages_over_music_beats():
    mb = np.arange(1, 11) * 0.5
    assert bailando_bas(mb, mb) == pytest.approx(1.0)
    assert bailando_bas(mb + 0.05, mb) == pytest.approx(np.exp(-0.5))
    # many kinematic beats (one every 10 ms) score high: why kin_beats_per_beat is reported
    assert bailando_bas(np.arange(0, 6, 0.01), mb) > 0.97
    assert bailando_bas(np.array([]), mb) == 0.0


def test_frechet_distance_is_zero_for_equal_sets_and_grows_with_shift(rng):
    a = rng.normal(size=(200, 4))
    assert frechet_distance(a, a) == pytest.approx(0.0, abs=1e-6)
    assert frechet_distance(a + 1.0, a) == pytest.approx(4.0, rel=1e-6)


def test_jump_frames_finds_a_ballistic_flight_only():
    fps = 60.0
    t = np.arange(30) / fps  # 0.5 s flight
    h = 2.45 * t - 0.5 * 9.81 * t**2  # lands after 0.5 s
    lowest = np.concatenate([np.zeros(20), h + 0.03, np.zeros(20)])
    root = np.concatenate([np.full(20, 0.9), 0.9 + h, np.full(20, 0.9)])
    j = jump_frames(lowest, root, fps)
    assert j[25:45].all() and not j[:20].any() and not j[-20:].any()
    floating = jump_frames(np.full(80, 0.1), np.full(80, 1.0), fps)  # up, but not ballistic
    assert not floating.any()


@pytest.fixture(scope="module")
def demo_clips(demo_corpus_dir):
    corpus = load_corpus(demo_corpus_dir)
    clips = []
    for p in corpus.pieces:
        m = p.load_motion()
        pos, _ = forward_kinematics(m.skeleton, m.root_pos, m.angles)
        clips.append(DanceClip(pos, m.fps, m.skeleton, p.beats[:, 0], p.id, m.start_s))
    return clips


def _variant(clips, how: str, seed: int = 0):
    rng = np.random.default_rng(seed)
    out = []
    for c in clips:
        p = c.positions.copy()
        if how == "frozen":
            p[:] = p[0]
        elif how == "jitter":
            p += rng.normal(0, 3.0, size=p.shape)  # 3 cm per frame
        elif how == "floating":
            p[..., 1] += 20.0
        elif how == "skating":
            p[..., 0] += 60.0 * np.arange(p.shape[0])[:, None] / c.fps  # 0.6 m/s glide
        out.append(DanceClip(p, c.fps, c.skeleton, c.music_beats, c.piece, c.start_s))
    return out


def test_known_bad_motion_scores_badly(demo_clips):
    real = demo_clips
    assert smpl_joint_indices(demo_skeleton())  # the demo skeleton maps onto SMPL
    base = clip_metrics(real[0])
    assert base["lowest_foot_median_cm"] < 1.0  # the demo corpus stands on y = 0
    assert base["foot_skating"] < 0.5 and base["bas"] > 0.2
    frozen = motion_report(real, _variant(real, "frozen"), segment_s=5.0)
    floor = frozen["real_vs_real"]
    assert floor["fid_k"] > 0 and floor["segments"] >= 20
    assert frozen["distribution"]["fid_k"] > 5 * floor["fid_k"]
    assert frozen["distribution"]["div_k"] < 0.2 * frozen["distribution"]["div_k_real"]
    assert frozen["generated"]["bas"] == 0.0  # no kinematic beat at all
    jit = motion_report(real, _variant(real, "jitter"), segment_s=5.0)
    assert jit["distribution"]["fid_k"] > 5 * floor["fid_k"]
    assert jit["distribution"]["fid_g"] > 2 * floor["fid_g"]
    assert jit["generated"]["jerk"] > 50 * jit["real"]["jerk"]
    assert jit["generated"]["kin_beats_per_beat"] > 1.2 * jit["real"]["kin_beats_per_beat"]
    fl = clip_metrics(_variant(real[:1], "floating")[0])
    assert fl["lowest_foot_median_cm"] == pytest.approx(base["lowest_foot_median_cm"] + 20, abs=0.5)
    assert fl["foot_height_contact_cm"] > 15
    sk = clip_metrics(_variant(real[:1], "skating")[0])
    assert sk["foot_skating"] > 0.9 > base["foot_skating"] + 0.3


def test_evaluate_motion_cross_validates_grounded_generation(demo_corpus_dir):
    from learn2dance.offline.evaluation.motion_eval import evaluate_motion, format_metric_table
    from learn2dance.offline.synthesis.synth import synthesize_motion

    corpus = load_corpus(demo_corpus_dir)
    sub = corpus.subset([p.id for p in corpus.pieces[:4]])
    rep = evaluate_motion(sub, synthesize_motion, folds=2, seed=0)
    assert len(rep["per_piece"]) == 4 and rep["ground"] is True
    assert rep["generated"]["lowest_foot_median_cm"] < 0.5
    assert np.isfinite(rep["distribution"]["fid_k"]) and np.isfinite(rep["real_vs_real"]["fid_g"])
    table = format_metric_table(rep)
    assert "| FID_k |" in table and "| BAS (Bailando) |" in table


def test_evaluate_motion_grounds_with_the_settings_it_is_given(demo_corpus_dir):
    import dataclasses

    from learn2dance.offline.evaluation.motion_eval import evaluate_motion
    from learn2dance.offline.synthesis.synth import synthesize_motion
    from learn2dance.realtime.motion.grounding import generated_settings

    sub = load_corpus(demo_corpus_dir).subset(
        [p.id for p in load_corpus(demo_corpus_dir).pieces[:4]]
    )
    base = evaluate_motion(sub, synthesize_motion, folds=2, seed=0)
    same = evaluate_motion(sub, synthesize_motion, folds=2, seed=0, grounding=generated_settings())
    loose = dataclasses.replace(generated_settings(), lock_feet=False, root_follow=0.0)
    other = evaluate_motion(sub, synthesize_motion, folds=2, seed=0, grounding=loose)
    assert same["distribution"]["fid_k"] == base["distribution"]["fid_k"]
    # no locks and no root follow: the planted feet slide with the generated legs
    assert other["generated"]["foot_skating"] > base["generated"]["foot_skating"] + 0.05


def test_eval_motion_refuses_a_model(tmp_path, capsys):
    from learn2dance.realtime.cli.main import main

    rc = main(
        [
            "eval",
            str(tmp_path),
            "--motion",
            "--model",
            str(tmp_path),
            "--json",
            str(tmp_path / "o.json"),
        ]
    )
    assert rc == 1
    assert "--motion" in capsys.readouterr().err
