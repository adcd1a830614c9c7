"""Motion-quality metrics (offline.motion_metrics): kinematic beats, BAS, foot skating,
boundary discontinuity, angle range and the per-figure log-likelihood, each checked on
motion whose answer is known in closed form."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.offline.corpus.format import load_corpus
from learn2dance.offline.evaluation.motion_metrics import (
    MotionClip,
    angle_range_violation,
    beat_alignment_score,
    boundary_discontinuity,
    evaluate_clip,
    foot_skating_ratio,
    kinematic_beats,
)
from learn2dance.offline.training.figure_models import train_figure_models
from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.figure_models import FigureModels
from tests.support.motion import tiny_corpus, tiny_skeleton

FPS = 60.0


def _pulsing(dur_s: float, period_s: float) -> np.ndarray:
    """(F, 2, 3) positions whose joint speed is |sin(pi t / period)|: zero (a kinematic
    beat) at every multiple of the period."""
    t = np.arange(int(dur_s * FPS)) / FPS
    dist = np.cumsum(np.abs(np.sin(np.pi * t / period_s))) / FPS
    p = np.zeros((t.size, 2, 3))
    p[:, 0, 0] = dist
    p[:, 1, 0] = dist
    p[:, 1, 1] = 10.0
    return p


def test_kinematic_beats_are_the_speed_minima():
    p = _pulsing(6.0, 0.5)
    kb = kinematic_beats(p, FPS, start_s=2.0)
    want = 2.0 + 0.5 * np.arange(1, 12)
    assert kb.size == want.size
    assert np.max(np.abs(kb - want)) <= 1.0 / FPS


def test_bas_is_one_on_the_beat_and_gaussian_off_it():
    mb = np.arange(0, 10, 0.5)
    assert beat_alignment_score(mb[1:-1], mb) == pytest.approx(1.0)
    d = 0.05
    assert beat_alignment_score(mb[1:-1] + d, mb, sigma_s=0.05) == pytest.approx(np.exp(-0.5))
    assert beat_alignment_score(mb[1:-1] + 0.25, mb, sigma_s=0.05) < 1e-5  # mid-beat
    assert np.isnan(beat_alignment_score(np.array([]), mb))
    # end to end: motion pulsing on the beats scores higher than the same motion shifted
    p = _pulsing(8.0, 0.5)
    on = beat_alignment_score(kinematic_beats(p, FPS), mb)
    off = beat_alignment_score(kinematic_beats(p, FPS, start_s=0.25), mb)
    assert on > 0.9 and off < 0.01


def _feet_motion(slide_mps: float, n: int = 120) -> np.ndarray:
    sk = tiny_skeleton()
    p = np.zeros((n, len(sk.names), 3))
    p[:, :, 1] = 50.0  # body well above the floor (cm)
    foot = sk.names.index("LeftFoot")
    p[:, foot, 1] = 0.0
    p[:, foot, 0] = 100.0 * slide_mps * np.arange(n) / FPS  # cm
    return p


def test_foot_skating_counts_sliding_contact_frames():
    sk = tiny_skeleton()
    assert foot_skating_ratio(_feet_motion(0.0), FPS, sk) == 0.0
    assert foot_skating_ratio(_feet_motion(0.5), FPS, sk) == 1.0
    assert foot_skating_ratio(_feet_motion(0.1), FPS, sk) == 0.0  # below 0.2 m/s


def test_boundary_discontinuity_finds_the_jump_at_a_bar_start():
    t = np.arange(200) / FPS
    p = np.zeros((200, 1, 3))
    p[:, 0, 0] = np.sin(t)
    p[120:, 0, 0] += 5.0  # a 5-unit jump entering frame 120
    bd = boundary_discontinuity(p, np.array([0, 60, 120]))
    assert bd["boundary_change_max"] == pytest.approx(5.0, abs=0.05)
    assert bd["within_change_p99"] < 0.05
    assert bd["n_boundaries"] == 2
    smooth = boundary_discontinuity(p, np.array([0, 60, 180]))
    assert smooth["boundary_change_max"] < 0.05


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    root = tiny_corpus(tmp_path_factory.mktemp("mm") / "c")
    corpus = load_corpus(root)
    meta, arrays = train_figure_models(corpus, ["A", "B", "C#1/2", "C#2/2"], n_states=3, seed=0)
    return corpus, FigureModels.from_model(meta, arrays)


def test_angle_range_violation(models):
    _, fm = models
    mid = 0.5 * (fm.angle_min + fm.angle_max)
    inside = np.broadcast_to(mid, (10,) + mid.shape).copy()
    assert angle_range_violation(fm, inside)["outside_fraction"] == 0.0
    out = inside.copy()
    out[3, 1, 0] = fm.angle_max[1, 0] + 7.0
    r = angle_range_violation(fm, out)
    assert r["outside_fraction"] == pytest.approx(1 / out.size)
    assert r["max_excess_deg"] == pytest.approx(7.0)


def test_evaluate_clip_per_figure_loglik_adds_up(models):
    corpus, fm = models
    p = corpus.pieces[0]
    m = p.load_motion()
    units = p.bar_unit_labels()
    clip = MotionClip(m.root_pos, m.angles, m.fps, m.start_s, p.bar_times, units)
    r = evaluate_clip(fm, clip, p.beats[:, 0])
    by = r["loglik_by_figure"]
    assert set(by) <= {"A", "B", "C"}
    assert sum(n for _, n in by.values()) == r["loglik_bars"] > 0
    total = sum(s for s, _ in by.values())
    assert total / r["loglik_bars"] == pytest.approx(r["loglik_per_frame"])
    assert 0 <= r["bas"] <= 1 and r["n_kinematic_beats"] > 0


def test_kinematic_beats_reject_bad_shapes():
    with pytest.raises(ParameterError):
        kinematic_beats(np.zeros((2, 3, 3)), FPS)
