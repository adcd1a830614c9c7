"""Ballroom importer on synthetic input: bar layout, beat grid, tempo fit, misalignment
check, the 28-joint hierarchy and the rotation derivation, and the whole importer on a
small synthetic data set in the ballroom layout (no shared data needed)."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from learn2dance.offline.corpus import ballroom as br
from learn2dance.offline.corpus import ballroom_skeleton as bsk
from learn2dance.offline.corpus.format import load_corpus
from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.kinematics import Skeleton, euler_to_matrix, forward_kinematics


@pytest.mark.parametrize(
    ("beats", "meter", "bars"),
    [
        (3, 3, [3]),
        (12, 3, [3, 3, 3, 3]),
        (6, 4, [4, 2]),
        (5, 4, [5]),
        (2, 4, [2]),
        (14, 4, [4, 4, 4, 2]),
        (1, 3, [1]),
    ],
)
def test_split_figure_bars(beats: int, meter: int, bars: list[int]) -> None:
    assert br.split_figure_bars(beats, meter) == bars
    assert sum(bars) == beats


def test_layout_bars_waltz_multibar() -> None:
    durations = [12, 3, 6, 3]
    grid = 1.0 + 0.7 * np.arange(sum(durations) + 1) + 0.01 * np.sin(np.arange(25))
    lay = br.layout_bars(grid, ["A", "B", "C", "D"], durations, 3)
    assert lay.figures == [("A", 4), ("B", 1), ("C", 2), ("D", 1)]
    assert len(lay.bar_times) - 1 == sum(durations) // 3 == 8
    np.testing.assert_allclose(lay.bar_times, grid[::3])
    assert lay.figure_beats == [0, 12, 15, 21]
    np.testing.assert_array_equal(lay.beats[:, 1], np.tile([1, 2, 3], 8))
    np.testing.assert_allclose(lay.beats[:, 0], grid[:-1])
    assert lay.irregular == []


def test_layout_bars_4_4_short_figure() -> None:
    durations = [8, 2, 4]
    grid = np.arange(15) * 0.5
    lay = br.layout_bars(grid, ["A", "B", "C"], durations, 4)
    assert lay.figures == [("A", 2), ("B", 1), ("C", 1)]
    np.testing.assert_allclose(lay.bar_times, grid[[0, 4, 8, 10, 14]])
    assert lay.irregular == [1]
    np.testing.assert_array_equal(lay.beats[8:10, 1], [1, 2])
    with pytest.raises(ParameterError):
        br.layout_bars(grid[:-1], ["A", "B", "C"], durations, 4)


def test_beat_grid_anchor_and_extrapolation() -> None:
    tracked = 0.3 + 0.5 * np.arange(20)  # beats at 0.3, 0.8, ... 9.8
    grid, shift = br.beat_grid(tracked, 0.5, 2.36, 30)
    assert grid.shape == (31,)
    assert grid[0] == pytest.approx(2.3) and shift == pytest.approx(-0.06)
    np.testing.assert_allclose(np.diff(grid), 0.5)  # tracked part, then extrapolated
    # no tracked beat within half a period of the anchor: the anchor itself starts the grid
    grid2, shift2 = br.beat_grid(tracked[tracked > 5], 0.5, 2.36, 4)
    assert grid2[0] == 2.36 and shift2 == 0.0


def test_fit_beat_line_robust_to_slips(rng: np.random.Generator) -> None:
    period = 60 / 87.0
    t = 1.0 + period * np.arange(100) + rng.normal(0, 0.01, 100)
    t = np.delete(t, [30, 31, 70])  # skipped beats
    t = np.sort(np.concatenate([t, [t[50] + 0.5 * period]]))  # a doubled beat
    p, t0, res = br.fit_beat_line(t)
    assert p == pytest.approx(period, rel=2e-3)
    assert t0 == pytest.approx(1.0, abs=0.02)
    assert res < 0.02
    # a naive fit against 0..N-1 would be off by about 2 %: check the test is meaningful
    naive = np.polyfit(np.arange(t.size), t, 1)[0]
    assert abs(naive / period - 1) > 0.01


def test_check_alignment_thresholds() -> None:
    assert not br.check_alignment(86.6, 87.0, 93).misaligned
    bad = br.check_alignment(81.8, 87.0, 72)  # W_16 as in DATA.md
    assert bad.misaligned and bad.drift_beats == pytest.approx(72 * (87.0 / 81.8 - 1))
    assert "81.8 BPM" in bad.reason
    assert br.check_alignment(87.0, 174.0, 72).misaligned  # no octave relation accepted
    assert not br.check_alignment(100, 102.9, 100).misaligned
    assert br.check_alignment(100, 103.1, 100).misaligned
    assert not br.check_alignment(100, 103.1, 100, tol=0.05).misaligned


def _clicks(bpm: float, meter: int, seconds: float, sr: int = 22050) -> np.ndarray:
    y = np.zeros(int(seconds * sr), np.float32)
    n = np.arange(int(0.03 * sr))
    for k, t in enumerate(np.arange(0.5, seconds - 0.1, 60 / bpm)):
        amp = 1.0 if k % meter == 0 else 0.5
        f = 110.0 if k % meter == 0 else 880.0
        i = int(t * sr)
        y[i : i + n.size] += amp * np.sin(2 * np.pi * f * n / sr) * np.exp(-n / (0.008 * sr))
    return y


@pytest.mark.slow  # the first librosa beat_track call compiles numba code (~10 s)
@pytest.mark.parametrize("tracker", ["librosa", "auto"])
def test_track_beats_click_track(tracker: str) -> None:
    y = _clicks(90.0, 3, 25.0)
    bt = br.track_beats(y, 22050, meter=3, prior_bpm=88.0, span_s=(2.0, 24.0), tracker=tracker)
    assert bt.tempo_bpm == pytest.approx(90.0, rel=0.01)
    assert bt.method in ("librosa", "l2d")
    truth = 0.5 + (60 / 90) * np.arange(40)
    inside = bt.times[(bt.times > 3) & (bt.times < 22)]
    assert br.median_distance(inside, truth) < 0.03
    # labels claiming 81 BPM on this 90 BPM audio are misaligned
    assert br.check_alignment(81.0, bt.tempo_bpm, 60).misaligned
    assert not br.check_alignment(89.5, bt.tempo_bpm, 60).misaligned


def test_warp_times_maps_beats_to_source_frames() -> None:
    grid = np.cumsum(np.r_[1.0, np.full(12, 0.7), np.full(12, 0.6)])  # tempo change
    n_src = 4 * 24 + 3  # fpb = 99 / 24
    times, src = br.warp_times(grid, 30.0, n_src)
    assert times[0] == grid[0] and times[-1] < grid[-1]
    assert np.all(np.diff(src) >= 0)
    moving = src[:-1] < n_src - 1  # the last source frame is held to the end of the grid
    assert np.all(np.diff(src)[moving] > 0)
    fpb = n_src / 24
    for k in (0, 3, 12, 21):
        m = int(round((grid[k] - grid[0]) * 30))
        local_period = grid[k + 1] - grid[k]
        assert abs(src[m] - k * fpb) <= fpb / (30 * local_period) / 2 + 1e-9


def _rigid_skeleton() -> Skeleton:
    """A rigid 28-joint skeleton with the pairs symmetric about their virtual mids."""
    off = {
        "r_hip": (-10, -2, 1),
        "l_hip": (10, 2, -1),
        "r_knee": (1, -44, 2),
        "l_knee": (-1, -45, 2),
        "r_ankle": (0, -31, -2),
        "l_ankle": (0, -30, -2),
        "r_foot": (0, -9, 4),
        "l_foot": (0, -9, 4),
        "r_heel": (1, -1, -10),
        "r_toe": (-1, 1, 10),
        "l_heel": (-1, -1, -10),
        "l_toe": (1, 1, 10),
        "spine": (0, 16, -2),
        "neck": (1, 30, 5),
        "head": (0, 16, 2),
        "head_r": (-5, 1, 0),
        "head_l": (5, -1, 0),
        "r_shoulder": (-13, -1, 1),
        "l_shoulder": (13, 1, -1),
        "r_elbow": (-3, -28, 2),
        "r_wrist": (0, -12, 3),
        "r_hand": (1, -14, 0),
        "r_hand_dir": (2, -4, 1),
        "l_elbow": (3, -27, 1),
        "l_wrist": (1, -17, 1),
        "l_hand": (0, -12, 2),
        "l_hand_dir": (1, 5, -12),
    }
    offsets = np.array([(0.0, 0, 0)] + [off[n] for n in bsk.NAMES[1:]], float)
    return Skeleton(list(bsk.NAMES), list(bsk.PARENTS), offsets, ["ZXY"] * 28)


def test_hierarchy_covers_all_points() -> None:
    assert len(bsk.JOINTS) == 28 and bsk.PARENTS[0] == -1
    assert sorted(bsk.POINT_TO_JOINT) == sorted(set(bsk.POINT_TO_JOINT))
    assert len(set(bsk.POINT_TO_JOINT)) == 23
    assert all(p < i for i, p in enumerate(bsk.PARENTS) if i)


def test_angles_from_positions_reproduce_rigid_motion(rng: np.random.Generator) -> None:
    gen = _rigid_skeleton()
    t = 40
    ang = np.cumsum(rng.normal(0, 6, (t, 28, 3)), axis=0)  # random-walk joint angles
    ang[:, 0] += np.array([0, 0, 1.0]) * np.linspace(0, 300, t)[:, None]  # dancer turns
    root = np.cumsum(rng.normal(0, 3, (t, 3)), axis=0) + [0, 95, 0]
    pos28, _ = forward_kinematics(gen, root, ang)
    pts = pos28[:, bsk.POINT_TO_JOINT]  # (t, 23, 3): what the data set would give
    pos = bsk.expand_points(pts)
    np.testing.assert_allclose(pos, pos28, atol=1e-9)  # virtual joints are the mids
    skel = bsk.build_skeleton([pos])
    np.testing.assert_allclose(
        np.linalg.norm(skel.offsets, axis=1), np.linalg.norm(gen.offsets, axis=1), atol=1e-9
    )
    rp, angles = bsk.positions_to_angles(skel, pos)
    err = bsk.fk_error(skel, rp, angles, pos)
    assert err["max"] < 1e-6
    # the rest pose faces +z, left at +x, head above hips
    assert skel.offsets[bsk.NAMES.index("l_hip"), 0] > 0 > skel.offsets[bsk.NAMES.index("r_hip"), 0]
    assert (
        skel.offsets[bsk.NAMES.index("r_toe"), 2] > 0 > skel.offsets[bsk.NAMES.index("r_heel"), 2]
    )
    # angles are unwrapped: no 360-degree jumps between frames
    assert np.max(np.abs(np.diff(angles, axis=0))) < 180


def test_slerp_endpoints_and_midpoint() -> None:
    a = euler_to_matrix(np.array([[[0.0, 0, 0]], [[0.0, 0, 80]]]), "ZXY")  # (2, 1, 3, 3)
    out = bsk.slerp_rotations(a, np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(out[0, 0], a[0, 0], atol=1e-12)
    np.testing.assert_allclose(out[2, 0], a[1, 0], atol=1e-12)
    np.testing.assert_allclose(
        out[1, 0], euler_to_matrix(np.array([0.0, 0, 40]), "ZXY"), atol=1e-12
    )


def test_expand_points_rejects_bad_shape() -> None:
    with pytest.raises(ParameterError, match="23"):
        bsk.expand_points(np.zeros((5, 22, 3)))


@pytest.mark.parametrize(
    ("accent", "meter", "shift"), [(1, 3, 0), (2, 3, 1), (3, 3, -1), (3, 4, 2), (4, 4, -1)]
)
def test_downbeat_phase_finds_the_accented_position(accent: int, meter: int, shift: int) -> None:
    fps = 100.0
    n = 12 * meter
    beats = np.stack([0.5 + 0.6 * np.arange(n), np.tile(np.arange(1, meter + 1), 12)], axis=1)
    env = np.full(int(fps * (beats[-1, 0] + 1)), 0.1)
    for t, pos in beats:
        env[int(round(t * fps))] = 3.0 if pos == accent else 1.0
    assert br.downbeat_phase(beats, env, fps, meter) == shift
    flat = np.ones_like(env)  # no accent: keep the labels' phase
    assert br.downbeat_phase(beats, flat, fps, meter) == 0


# ----------------------------------------------------------------------------- whole importer

BPM = 90.0
SR = 22050


def _skeleton_file(path: Path, n_frames: int, rng: np.random.Generator) -> np.ndarray:
    gen = _rigid_skeleton()
    ang = np.cumsum(rng.normal(0, 3, (n_frames, 28, 3)), axis=0)
    root = np.cumsum(rng.normal(0, 1, (n_frames, 3)), axis=0) + [0, 95, 0]
    pos, _ = forward_kinematics(gen, root, ang)
    pts = pos[:, bsk.POINT_TO_JOINT]
    center = pts.mean(axis=1)
    d = {
        "length": n_frames,
        "center": center.tolist(),
        "skeletons": (pts - center[:, None]).tolist(),
    }
    with gzip.open(path, "wt", encoding="utf-8") as f:
        json.dump(d, f)
    return pts


@pytest.fixture(scope="module")
def synth(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    rng = np.random.default_rng(7)
    src = tmp_path_factory.mktemp("ballroom_src")
    for sub in ("choreography", "music/W", "skeletons"):
        (src / sub).mkdir(parents=True)
    beat = 60 / BPM
    start = 0.5 + 2 * beat  # the clicks start at 0.5 s; the first figure on click 2
    durations = [12, 3, 6, 3, 3, 3]  # 30 beats = 10 bars (4 + 1 + 2 + 1 + 1 + 1)
    movements = ["W-0-2", "W-2-1", "W-1-1", "W-9-1", "W-22-1", "W-5-1"]
    n_beats = sum(durations)
    dances = []
    # 1: aligned, music + skeleton; 2: labels at 81 BPM on 90 BPM music; 3: skeleton only
    for did, label_bpm, music in [
        (1, BPM, True),
        (2, 81.0, True),
        (3, BPM, False),
    ]:
        end = start + n_beats * 60 / label_bpm
        dances.append(
            {
                "name": f"DANCE_W_{did}",
                "dance_type": "W",
                "dance_id": did,
                "start_pos": round(start * 25),
                "end_pos": round(end * 25),
                "movements": movements,
                "durations": durations,
            }
        )
        if music:  # WAV data under an .mp3 name: soundfile reads by content
            sf.write(
                str(src / "music/W" / f"{did}.mp3"), _clicks(BPM, 3, 30.0, SR), SR, format="WAV"
            )
    (src / "choreography/W.json").write_text(json.dumps(dances))
    pts = {}
    for did in (1, 3):
        pts[did] = _skeleton_file(
            src / "skeletons" / f"DANCE_W_{did}.skeletons.json.gz", 4 * n_beats, rng
        )
    out = tmp_path_factory.mktemp("ballroom_out")
    # the data's own root (pinned): the FK checks below are about the angle derivation
    rep = br.import_ballroom(src, out, "W", tracker="librosa", ground=False)
    return out, {"report": rep, "pts": pts, "durations": durations, "start": start, "src": src}


def test_import_grounds_the_pinned_skeleton(synth: tuple[Path, dict], tmp_path: Path) -> None:
    from learn2dance.offline.evaluation.dance_metrics import DanceClip, clip_metrics

    out, info = synth
    rep = br.import_ballroom(info["src"], tmp_path / "g", "W", ids=[1], tracker="librosa")
    assert rep["grounded"] is True
    p = load_corpus(tmp_path / "g").pieces[0]
    raw = next(q for q in load_corpus(out).pieces if q.id == p.id).load_motion()
    m = p.load_motion()
    pos, _ = forward_kinematics(m.skeleton, m.root_pos, m.angles)
    got = clip_metrics(DanceClip(pos, m.fps, m.skeleton, p.beats[:, 0], p.id, m.start_s))
    assert abs(got["lowest_foot_median_cm"]) < 0.5 and got["lowest_foot_p90_cm"] < 3.0
    pos0, _ = forward_kinematics(raw.skeleton, raw.root_pos, raw.angles)
    before = clip_metrics(DanceClip(pos0, raw.fps, raw.skeleton, p.beats[:, 0], p.id, raw.start_s))
    assert before["lowest_foot_median_cm"] > 10  # the random walk around 95 cm floats
    np.testing.assert_allclose(m.root_pos[:, [0, 2]], raw.root_pos[:, [0, 2]])  # only lifted


def test_synthetic_import_report(synth: tuple[Path, dict]) -> None:
    out, info = synth
    rep = info["report"]
    assert rep["imported"] == ["W_1", "W_3"]
    assert list(rep["left_out"]) == ["W_2"] and "misaligned" in rep["left_out"]["W_2"]
    assert rep["pieces"]["W_2"]["tempo_ratio"] == pytest.approx(BPM / 81.0, rel=0.01)
    c = load_corpus(out, deep=True)
    w1, w3 = c.pieces
    assert w1.has_audio and w1.has_motion and not w1.flags
    assert not w3.has_audio and w3.has_motion and "no_audio" in w3.flags


def test_synthetic_bars_on_clicks(synth: tuple[Path, dict]) -> None:
    out, info = synth
    p = load_corpus(out).pieces[0]
    assert p.n_bars == sum(info["durations"]) // 3 == 10
    assert [n for _, n in p.figures] == [4, 1, 2, 1, 1, 1]
    clicks = 0.5 + (60 / BPM) * np.arange(60)
    assert br.median_distance(p.bar_times, clicks) < 0.025
    assert p.bar_times[0] == pytest.approx(info["start"], abs=0.03)
    np.testing.assert_allclose(np.diff(p.bar_times), 3 * 60 / BPM, atol=0.03)


def test_synthetic_motion_warp_and_fk(synth: tuple[Path, dict]) -> None:
    out, info = synth
    p = load_corpus(out).pieces[0]
    m = p.load_motion()
    pts = info["pts"][1]
    fpb = pts.shape[0] / sum(info["durations"])
    # rigid input: FK of the derived angles reproduces every point
    err = bsk.fk_error(m.skeleton, m.root_pos, m.angles, m.positions)
    # cm; only slerped angles vs linearly interpolated positions between source frames differ
    assert err["mean"] < 0.3 and err["max"] < 2.0
    src_err = br.warp_motion(
        pts - pts.mean(1, keepdims=True),
        pts.mean(1),
        p.beats[:, 0].tolist() + [p.bar_times[-1]],
        30.0,
        m.skeleton,
    )
    assert (
        bsk.fk_error(
            m.skeleton,
            src_err["source_root"],
            src_err["source_angles"],
            src_err["source_positions"],
        )["max"]
        < 1e-6
    )
    # at each figure's bar start the motion shows the source frame of the figure's first beat
    for (_lab, bar, _n), beat in zip(p.figure_spans(), p.source["figure_start_beats"], strict=True):
        k = int(round((p.bar_times[bar] - m.start_s) * m.fps))
        exact_src = (m.start_s + k / m.fps - p.bar_times[bar]) / (60 / BPM) * fpb + beat * fpb
        i0 = int(np.floor(exact_src))
        f = exact_src - i0
        ref = (1 - f) * pts[i0] + f * pts[min(i0 + 1, pts.shape[0] - 1)]
        np.testing.assert_allclose(m.positions[k][bsk.POINT_TO_JOINT], ref, atol=0.5)
