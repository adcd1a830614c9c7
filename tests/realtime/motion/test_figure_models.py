"""Dance figure models H^d: training structure, seeded generation, continuity of batch and
streaming generation, phase re-timing, log-likelihood, model-dir round trip."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.offline.corpus.format import load_corpus
from learn2dance.offline.training.figure_models import train_figure_models
from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.modeldir import load_model_dir, save_model_dir
from learn2dance.realtime.motion.features import motion_features
from learn2dance.realtime.motion.figure_models import FigureModels
from learn2dance.realtime.motion.kinematics import forward_kinematics
from learn2dance.realtime.motion.pose_stream import FigureStream
from tests.support.motion import tiny_corpus

UNITS = ["A", "B", "C#1/2", "C#2/2"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tiny_corpus(tmp_path_factory.mktemp("tiny") / "c")
    corpus = load_corpus(root)
    meta, arrays = train_figure_models(corpus, UNITS + ["NEVER"], n_states=4, seed=0)
    return corpus, meta, arrays


@pytest.fixture(scope="module")
def fm(trained):
    _, meta, arrays = trained
    return FigureModels.from_model(meta, arrays)


def _step(x: np.ndarray) -> np.ndarray:
    """Largest per-frame change (deg) of angles (F, J, 3), wrap-aware."""
    d = np.diff(x.reshape(x.shape[0], -1), axis=0)
    return np.abs((d + 180) % 360 - 180).max(axis=1)


def test_left_to_right_zeros_stay_zero(trained):
    _, meta, arrays = trained
    assert meta["labels"] == UNITS
    for i, lab in enumerate(meta["labels"]):
        a = arrays[f"u{i}_transmat"]
        p = a.shape[0]
        assert p == meta["units"][lab]["n_states"] >= 2
        allowed = np.eye(p, dtype=bool) | np.eye(p, k=1, dtype=bool)
        assert np.all(a[~allowed] == 0.0), lab
        assert np.all(a[allowed] > 0)
        np.testing.assert_allclose(a.sum(axis=1), 1.0)
        # EM did move the allowed entries away from the initial guess
        assert np.all(np.diag(a)[:-1] < 1.0)
        np.testing.assert_array_equal(arrays[f"u{i}_startprob"], np.eye(p)[0])
        np.linalg.cholesky(arrays[f"u{i}_covars"])  # regularised: positive definite
    assert meta["fallback"] == {"NEVER": "A"} or meta["fallback"]["NEVER"] in UNITS
    assert any("NEVER" in n for n in meta["notes"])


def test_hmmlearn_keeps_zeros_with_our_init():
    """The property the training relies on, checked on hmmlearn itself."""
    from hmmlearn.hmm import GaussianHMM

    rng = np.random.default_rng(3)
    x = np.concatenate([rng.normal(m, 1, size=(20, 2)) for m in (0, 4, 8)] * 5)
    h = GaussianHMM(3, covariance_type="full", n_iter=10, init_params="", params="tmc")
    h.startprob_ = np.array([1.0, 0, 0])
    h.transmat_ = np.array([[0.9, 0.1, 0], [0, 0.9, 0.1], [0, 0, 1.0]])
    h.means_ = np.array([[0.0, 0], [4, 4], [8, 8]])
    h.covars_ = np.array([np.eye(2)] * 3)
    h.fit(x, lengths=[60] * 5)
    assert h.transmat_[0, 2] == 0 and np.all(np.tril(h.transmat_, -1) == 0)
    np.testing.assert_array_equal(h.startprob_, [1, 0, 0])


def test_model_dir_round_trip(trained, tmp_path):
    _, meta, arrays = trained
    save_model_dir(tmp_path / "m", {"figure_models": meta}, {"figure_models": arrays})
    m2, a2 = load_model_dir(tmp_path / "m")
    fm2 = FigureModels.from_model(m2["figure_models"], a2["figure_models"])
    fm1 = FigureModels.from_model(meta, arrays)
    g1 = fm1.generate("A", 40, np.random.default_rng(5))
    g2 = fm2.generate("A", 40, np.random.default_rng(5))
    np.testing.assert_array_equal(g1, g2)
    assert fm2.skeleton.names == fm1.skeleton.names and fm2.fps == 30.0


def test_same_seed_same_frames_different_seed_differs(fm):
    a = fm.generate("B", 50, np.random.default_rng(7))
    b = fm.generate("B", 50, np.random.default_rng(7))
    c = fm.generate("B", 50, np.random.default_rng(8))
    assert a.shape == (50, 5, 3)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.1
    s1 = fm.generate_sequence(UNITS, [45, 50, 48, 52], np.random.default_rng(1))
    s2 = fm.generate_sequence(UNITS, [45, 50, 48, 52], np.random.default_rng(1))
    s3 = fm.generate_sequence(UNITS, [45, 50, 48, 52], np.random.default_rng(2))
    np.testing.assert_array_equal(s1[1], s2[1])
    np.testing.assert_array_equal(s1[0], s2[0])
    assert np.abs(s1[1] - s3[1]).max() > 0.1


def test_generation_follows_mean_and_stays_in_range(fm, trained):
    corpus, _, _ = trained
    rng = np.random.default_rng(0)
    gens = np.stack([fm.generate("A", 48, rng) for _ in range(30)])
    assert np.all(gens >= fm.angle_min - 1e-9) and np.all(gens <= fm.angle_max + 1e-9)
    u = fm.units["A"]
    mu = fm.wrap_to_range(u.mean_angles[:-1:1].reshape(-1, 5, 3))
    # the spine's beat curve: generated average close to the mean trajectory (20 deg peak)
    ph = np.arange(48) / 48
    mu_s = np.interp(ph, np.linspace(0, 1, u.mean_angles.shape[0]), u.mean_angles[:, 3])
    assert np.abs(gens.mean(axis=0)[:, 1, 0] - mu_s).max() < 3.0
    assert mu.shape[1:] == (5, 3)
    # bars start and end at the unit's mean pose: no drift within a bar
    np.testing.assert_allclose(gens[:, 0, 1, 0], u.mean_angles[0, 3], atol=1e-6)


def test_wrap_around_data_trains_without_jumps(fm):
    # root yaw sits on the +-180 cut in the data; the mean trajectory must not average
    # +179 and -179 into 0
    for lab in ("A", "B"):
        yaw = (fm.units[lab].mean_angles[:, 0] + 180) % 360 - 180
        assert np.all(np.abs(np.abs(yaw) - 180) < 5), lab
    r, a = fm.generate_sequence(UNITS * 2, [45] * 8, np.random.default_rng(3))
    assert _step(a).max() < 15.0  # a wrap jump would be 180-360 deg


def test_sequence_boundaries_are_smooth(fm):
    lens = [44, 52, 47, 50, 46, 49]
    labels = ["A", "B", "A", "C#1/2", "C#2/2", "B"]
    root, ang = fm.generate_sequence(labels, lens, np.random.default_rng(4), delta=4)
    assert ang.shape == (sum(lens), 5, 3) and root.shape == (sum(lens), 3)
    st = _step(ang)
    b = np.cumsum(lens)[:-1]
    within = np.delete(st, b - 1)
    assert st[b - 1].max() <= 1.5 * np.percentile(within, 99)
    # FK positions too
    pos, _ = forward_kinematics(fm.skeleton, root, ang)
    ch = np.linalg.norm(np.diff(pos, axis=0), axis=2).max(axis=1)
    assert ch[b - 1].max() <= 1.5 * np.percentile(np.delete(ch, b - 1), 99)


def test_stream_continuity_and_seed(fm):
    s = FigureStream(fm, seed=11)
    frames = [
        s.next_bar(lab, n_frames=n)
        for lab, n in zip(["A", "B", "C#1/2", "C#2/2", "A"], [45, 50, 48, 52, 40], strict=True)
    ]
    ang = np.concatenate([f[1] for f in frames])
    root = np.concatenate([f[0] for f in frames])
    st = _step(ang)
    b = np.cumsum([45, 50, 48, 52])
    within = np.delete(st, b - 1)
    assert st[b - 1].max() <= 1.5 * np.percentile(within, 99)
    assert np.abs(np.diff(root, axis=0)).max() < 2.0
    s.reset()
    again = np.concatenate(
        [
            s.next_bar(lab, n_frames=n)[1]
            for lab, n in zip(["A", "B", "C#1/2", "C#2/2", "A"], [45, 50, 48, 52, 40], strict=True)
        ]
    )
    np.testing.assert_array_equal(ang, again)
    other = FigureStream(fm, seed=12)
    diff = other.next_bar("A", n_frames=45)[1]
    assert np.abs(diff - ang[:45]).max() > 0.1


def test_stream_prepare_is_deterministic_and_used(fm):
    """prepare() draws the next bar's normals ahead: the same calls give the same frames;
    the drawn buffer is what the next bar uses (it changes the frames against no prepare
    but not their statistics); a next bar longer than the buffer draws afresh."""
    seq = [("A", 1.5), ("B", 1.6), ("C#1/2", 1.5), ("C#2/2", 3.4), ("A", 1.5)]

    def run(prep: bool) -> np.ndarray:
        s = FigureStream(fm, seed=5, fps=30.0)
        out = []
        for k, (lab, dur) in enumerate(seq):
            s.begin_bar(lab, duration_s=dur)
            for j in range(int(dur * 30)):
                out.append(s.pose(j / (dur * 30)).angles.ravel())
                if prep and j == int(dur * 15) and k + 1 < len(seq):
                    s.prepare(dur)  # mid-bar, sized from this bar (the 3.4 s bar: too big)
        return np.array(out)

    a, b, c = run(True), run(True), run(False)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.01
    assert np.all(np.isfinite(a))
    # same motion statistics either way (the draws are the same kind of normals)
    assert abs(np.std(np.diff(a, axis=0)) / np.std(np.diff(c, axis=0)) - 1) < 0.3


def test_stream_phase_retiming_has_no_jump(fm):
    s = FigureStream(fm, seed=2, fps=30.0)
    s.begin_bar("A", duration_s=1.5)
    # play 0.6 s at 30 fps, then the tempo drifts: the bar now lasts 1.8 s
    t, poses = 0.0, []
    dur = 1.5
    while True:
        ph = t / dur
        if ph >= 1.0:
            break
        p = s.pose(ph)
        poses.append(p.angles)
        if abs(t - 0.6) < 1e-9:
            before = s.pose(ph).angles
            dur = 1.8
            s.set_duration(dur)
            after = s.pose(t / 1.5).angles  # same phase as the last frame: same pose
            np.testing.assert_array_equal(before, after)
            t_phase = t / 1.5
            t = t_phase * dur  # keep the phase, continue at the new rate
        t += 1 / 30
    st = _step(np.stack(poses))
    assert st.max() < 2.0 * np.percentile(st, 95) + 1e-6
    # a bar cut short at phase 0.8: the next bar continues from the last pose returned
    s.begin_bar("B", duration_s=1.5)
    last = s.pose(0.8).angles
    s.begin_bar("A", duration_s=1.5)
    first = s.pose(0.0).angles
    np.testing.assert_allclose(first, last, atol=1e-9)
    with pytest.raises(ParameterError):
        s.set_duration(0.0)


def test_loglik_prefers_the_right_unit(fm, trained):
    corpus, _, _ = trained
    p = corpus.pieces[0]
    m = p.load_motion()
    f = motion_features(m.angles)
    units = p.bar_unit_labels()
    right = wrong = 0
    for i, u in enumerate(units):
        k0 = int(np.ceil((p.bar_times[i] - m.start_s) * 30))
        k1 = int(np.ceil((p.bar_times[i + 1] - m.start_s) * 30))
        ll = {lab: fm.log_likelihood(lab, f[k0:k1]) for lab in UNITS}
        right += max(ll, key=ll.get) == u
        wrong += max(ll, key=ll.get) != u
        assert np.isfinite(ll[u])
    assert right >= 0.8 * (right + wrong)


def test_vectorised_baum_welch_equals_hmmlearn():
    """Our numpy Baum-Welch (all sequences at once) is hmmlearn's EM, number for number."""
    from hmmlearn.hmm import GaussianHMM

    from learn2dance.offline.training.figure_models import _fit_left_to_right

    rng = np.random.default_rng(9)
    lens = np.array([45, 38, 52, 45])
    x = np.concatenate(
        [
            np.concatenate(
                [
                    rng.normal(m, 1 + m / 8, size=(n // 3 + (i < n % 3), 3))
                    for i, m in enumerate((0, 3, 6))
                ]
            )
            for n in lens
        ]
    )
    a0 = np.array([[0.8, 0.2, 0], [0, 0.8, 0.2], [0, 0, 1.0]])
    m0 = np.array([[0.0] * 3, [3.0] * 3, [6.0] * 3])
    c0 = np.array([np.eye(3)] * 3)
    h = GaussianHMM(3, covariance_type="full", n_iter=3, tol=-np.inf, init_params="", params="tmc")
    h.startprob_, h.transmat_, h.means_, h.covars_ = np.eye(3)[0], a0, m0, c0
    h.fit(x, lengths=lens)
    fit = _fit_left_to_right(x, lens, m0, c0, a0, n_iter=3, tol=-np.inf)
    assert fit.n_iter == 3
    np.testing.assert_allclose(fit.transmat, h.transmat_, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(fit.means, h.means_, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(fit.covars, h.covars_, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(fit.loglik, h.score(x, lengths=lens), rtol=1e-9)
    np.testing.assert_allclose(fit.post, h.predict_proba(x, lengths=lens), atol=1e-8)
    np.testing.assert_allclose(fit.history, h.monitor_.history, rtol=1e-9)
    assert fit.transmat[0, 2] == 0 and np.all(np.tril(fit.transmat, -1) == 0)


def test_turning_figure_accumulates_heading(tmp_path):
    """A unit that turns the dancer 90 deg per bar keeps turning when generated (heading is
    modelled relative to each bar's start), without a spin back at bar boundaries."""
    from learn2dance.offline.corpus.format import Motion, write_corpus_json, write_piece
    from learn2dance.realtime.motion.figure_models import root_heading
    from tests.support.motion import FPS, tiny_skeleton

    sk = tiny_skeleton()
    rng = np.random.default_rng(0)
    ids = []
    for i in range(2):
        bars = np.concatenate([[0.0], np.cumsum(rng.uniform(1.4, 1.6, size=8))])
        t = np.arange(int(bars[-1] * FPS)) / FPS
        ph = np.interp(t, bars, np.arange(9.0))  # bar position
        ang = np.zeros((t.size, 5, 3))
        ang[:, 0, 2] = 90.0 * ph + rng.normal(0, 0.2, t.size)  # root yaw (order ZXY: Y last)
        ang[:, 1, 0] = 10 * np.sin(2 * np.pi * ph)
        ang = (ang + 180) % 360 - 180
        write_piece(
            tmp_path,
            f"t{i}",
            meter=3,
            bar_times=bars,
            figures=[("T", 1)] * 8,
            motion=Motion(sk, FPS, 0.0, np.zeros((t.size, 3)), ang),
            skeleton_name="tiny",
        )
        ids.append(f"t{i}")
    write_corpus_json(tmp_path, "turn", ids, {"tiny": sk})
    meta, arrays = train_figure_models(load_corpus(tmp_path), ["T"], n_states=3)
    fm = FigureModels.from_model(meta, arrays)
    root, ang = fm.generate_sequence(["T"] * 6, [45] * 6, np.random.default_rng(1))
    h = np.degrees(root_heading(fm.skeleton, ang[:, 0]))
    assert 5 * 90 - 20 < h[-1] - h[0] < 6 * 90 + 20  # it kept turning: ~540 deg in 6 bars
    assert np.abs(np.diff(h)).max() < 6.0  # ~2 deg/frame, no spin back at boundaries
    s = FigureStream(fm, seed=0)
    hs = np.concatenate(
        [
            np.degrees(root_heading(fm.skeleton, s.next_bar("T", n_frames=45)[1][:, 0]))
            for _ in range(4)
        ]
    )
    hs = np.degrees(np.unwrap(np.radians(hs)))
    assert 3 * 90 - 20 < hs[-1] - hs[0] < 4 * 90 + 20
    assert np.abs(np.diff(hs)).max() < 6.0


def _window_step(fm, root, ang, b, d):
    pos, _ = forward_kinematics(fm.skeleton, root, ang)
    ch = np.linalg.norm(np.diff(pos, axis=0), axis=2).max(axis=1)
    return ch[b - d - 1 : b + d + 1].max()


def test_adaptive_boundary_window_is_never_faster_than_fixed(fm):
    """The adaptive window starts from ``delta`` and only widens when that lowers the
    fastest joint step in the window, so it is never faster than the fixed window; and
    where the two units' poses differ a lot it is strictly slower."""
    for labels in (["A", "B"], ["B", "C#1/2"], ["C#2/2", "A"]):
        lens = [48, 48]
        out = {}
        for adaptive in (False, True):
            r, a = fm.generate_sequence(
                labels, lens, np.random.default_rng(5), delta=2, adaptive=adaptive
            )
            out[adaptive] = _window_step(fm, r, a, 48, 2)
        assert out[True] <= out[False] + 1e-9, labels
    # a large pose gap at the boundary: a 2-frame window must move fast, a wider one less
    both = np.zeros((60, fm._d + 3))
    both[30:, 3] = 40.0  # Spine's Z angle jumps by 40 degrees at frame 30
    d = fm._boundary_window(both, 30, 2, 20)
    assert d > 2
    fixed = fm._boundary_curve(both, 30, 2)
    wide = fm._boundary_curve(both, 30, d)
    assert np.abs(np.diff(wide[:, 3])).max() < np.abs(np.diff(fixed[:, 3])).max()


def test_root_path_retiming_keeps_path_and_restores_step_rhythm():
    """Instances travel forward at a constant rate and sway left or right on every beat
    (half start with either foot): the plain mean walks at constant speed, the re-timed
    mean keeps the mean path (same start, end, shape, height) but slows and speeds up
    with the instances' average stepping rhythm."""
    from learn2dance.offline.training.figure_models import _retime_root_path

    rng = np.random.default_rng(1)
    ph = np.linspace(0, 1, 64)
    inst = []
    for k in range(10):
        r = np.zeros((64, 3))
        r[:, 0] = 30 * ph + rng.normal(0, 0.01, 64)
        r[:, 1] = 90 + np.cos(6 * np.pi * ph)
        r[:, 2] = (1 if k % 2 else -1) * 4 * np.sin(6 * np.pi * ph)
        inst.append(r)
    mean = np.mean(inst, axis=0)
    out = _retime_root_path(mean, inst)
    np.testing.assert_allclose(out[[0, -1]], mean[[0, -1]], atol=1e-9)
    np.testing.assert_array_equal(out[:, 1], mean[:, 1])
    assert np.all(np.diff(out[:, 0]) >= -1e-9)  # moves along the path, never back
    sp_inst = np.mean([np.linalg.norm(np.diff(r[:, [0, 2]], axis=0), axis=1) for r in inst], 0)
    sp_out = np.linalg.norm(np.diff(out[:, [0, 2]], axis=0), axis=1)
    sp_mean = np.linalg.norm(np.diff(mean[:, [0, 2]], axis=0), axis=1)
    assert np.corrcoef(sp_out, sp_inst)[0, 1] > 0.95
    assert sp_mean.std() / sp_mean.mean() < 0.05 < sp_out.std() / sp_out.mean()


def test_beat_accent_warp_keeps_beats_and_inverts():
    from learn2dance.realtime.motion.figure_models import beat_accent, beat_accent_inverse

    ph = np.linspace(0.0, 1.0, 601)
    for meter in (2, 3, 4):
        np.testing.assert_array_equal(beat_accent(ph, meter, 0.0), ph)  # 0 = identity
        w = beat_accent(ph, meter, 0.4)
        assert np.all(np.diff(w) > 0) and w[0] == 0.0 and w[-1] == pytest.approx(1.0)
        beats = np.arange(meter + 1) / meter
        np.testing.assert_allclose(beat_accent(beats, meter, 0.4), beats, atol=1e-12)
        np.testing.assert_allclose(beat_accent_inverse(w, meter, 0.4), ph, atol=1e-5)
        # slope 1 - a on the beat, 1 + a mid-beat (per beat of the bar)
        h = 1e-6
        on = (beat_accent(h, meter, 0.4) - beat_accent(0.0, meter, 0.4)) / h
        mid_ph = 0.5 / meter
        mid = (beat_accent(mid_ph + h, meter, 0.4) - beat_accent(mid_ph - h, meter, 0.4)) / (2 * h)
        assert on == pytest.approx(0.6, abs=1e-4) and mid == pytest.approx(1.4, abs=1e-4)


def test_stream_beat_accent_slows_on_the_beats_and_stays_continuous(fm):
    """With an accent the stream shows the same pose on every beat as without it, moves
    slower around the beats than mid-beat (by the warp's slope), and is as continuous
    across bar boundaries."""
    n, meter = 90, 3
    seq = ["A", "B", "A", "B"]
    plain = FigureStream(fm, seed=3, fps=30.0)
    acc = FigureStream(fm, seed=3, fps=30.0, accent=0.4, meter=meter)
    pa = np.concatenate([plain.next_bar(lab, n_frames=n)[1] for lab in seq])
    aa = np.concatenate([acc.next_bar(lab, n_frames=n)[1] for lab in seq])
    # the first bar has no start correction: beat poses are identical
    for k in range(meter):
        np.testing.assert_allclose(aa[k * n // meter], pa[k * n // meter], atol=1e-9)
    sp, sa = _step(pa), _step(aa)
    ph = (np.arange(sp.size) + 0.5) % n / n * meter % 1.0  # beat phase of each step
    near = (ph < 0.12) | (ph > 0.88)
    midb = np.abs(ph - 0.5) < 0.12
    ratio_plain = sp[near].mean() / sp[midb].mean()
    ratio_acc = sa[near].mean() / sa[midb].mean()
    assert ratio_acc < 0.7 * ratio_plain
    # boundaries: no larger step than the plain stream's worst step
    b = np.arange(1, len(seq)) * n
    assert sa[b - 1].max() <= max(1.5 * np.percentile(np.delete(sa, b - 1), 99), sp.max())
    # a change of the accent (``/l2d/accent``) applies from the next bar: no jump mid-bar
    s = FigureStream(fm, seed=4, fps=30.0, accent=0.2, meter=meter)
    s.begin_bar("A", duration_s=3.0)
    before = s.pose(0.4).angles
    s.accent = 0.6
    np.testing.assert_array_equal(s.pose(0.4).angles, before)
    s.begin_bar("B", duration_s=3.0)
    assert s._bar_accent == 0.6
    with pytest.raises(ParameterError):
        FigureStream(fm, accent=1.0)


@pytest.mark.parametrize(
    "key", ["u0_means", "u1_startprob", "u2_covars", "u0_mean_root", "angle_min", "centre"]
)
def test_figure_model_array_one_row_short_refused_at_load(trained, key):
    """Issue 23: an array one row short gave a traceback seconds into the show."""
    from learn2dance.realtime.errors import ModelError

    _, meta, arrays = trained
    bad = dict(arrays, **{key: arrays[key][:-1]})
    with pytest.raises(ModelError, match=key):
        FigureModels.from_model(meta, bad)


def test_figure_model_active_mask_must_be_bool(trained):
    from learn2dance.realtime.errors import ModelError

    _, meta, arrays = trained
    with pytest.raises(ModelError, match="active"):
        FigureModels.from_model(meta, dict(arrays, active=arrays["active"].astype(float)))


def test_smoothed_deviation_keeps_the_variation_and_drops_the_jitter(fm):
    """``smooth`` low-passes the sampled differences: the deviation from the mean
    trajectory keeps its bar-scale spread (mid-bar std) and loses its frame-to-frame
    jitter (third differences), for the same draws ``z``."""
    from learn2dance.realtime.motion.figure_models import DEFAULT_DEVIATION_SMOOTH

    n, d = 60, fm.units["A"].means.shape[1]
    spread, jerk = {}, {}
    for sm in (0.0, DEFAULT_DEVIATION_SMOOTH):
        devs = []
        for k in range(30):
            z = np.random.default_rng(k).standard_normal((4 * n, d))
            a, _ = fm.generate_bar("A", n, np.random.default_rng(0), smooth=sm, z=z)
            mean, _ = fm.generate_bar("A", n, np.random.default_rng(0), variation=0.0, z=z)
            devs.append((a - mean).reshape(n + 1, -1))
        devs = np.array(devs)
        spread[sm] = devs[:, n // 2].std(axis=0).mean()
        jerk[sm] = np.abs(np.diff(devs, 3, axis=1)).mean()
    assert spread[0.0] > 0.05  # there is a deviation to keep
    assert spread[DEFAULT_DEVIATION_SMOOTH] > 0.7 * spread[0.0]
    assert jerk[DEFAULT_DEVIATION_SMOOTH] < 0.05 * jerk[0.0]


def test_compiled_state_deviation_equals_the_matrix_products() -> None:
    """The sampled deviation kernel: each output frame's oversampled rows, given to the
    states in order, through their factors and averaged, as the plain matrix products
    do; with a lower-triangular factor the angle columns need only its leading block."""
    from learn2dance.realtime.motion.pose_kernels import state_deviation

    rng = np.random.default_rng(3)
    n_states, d, m, k, n_out = 3, 10, 4, 4, 9
    chol = np.tril(rng.normal(0, 1, (n_states, d, d)))
    counts = np.array([7, 20, 9], np.int64)  # cuts frames between states
    z = rng.standard_normal((k * n_out, d))
    state = np.repeat(np.arange(n_states), counts)
    want = np.stack([chol[state[r]] @ z[r] for r in range(k * n_out)])
    want = want.reshape(n_out, k, d).mean(axis=1)
    for tri, width in ((True, m), (False, m), (False, d)):
        x = np.empty((n_out, width))
        lead = np.ascontiguousarray(chol[:, :width, :width])
        state_deviation(z, counts, lead, k, tri, x)
        np.testing.assert_allclose(x, want[:, :width], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("order", ["ZXY", "ZYX", "XYZ", "YXZ"])
def test_compiled_root_turn_equals_the_rotation_formulas(order: str) -> None:
    """place_bar's compiled root turn: Ry(heading) @ R(angles), back to Euler angles and
    unwrapped (period 360), and the bar's own heading change, as euler_to_matrix,
    matrix_to_euler and np.unwrap give them, on a root that turns through the wrap."""
    from learn2dance.realtime.motion.figure_models import _heading_of, _ry
    from learn2dance.realtime.motion.kinematics import euler_to_matrix, matrix_to_euler
    from learn2dance.realtime.motion.pose_kernels import turn_root

    a = np.cumsum(np.random.default_rng(2).normal(0, 4, (151, 3)), axis=0)
    a[:, 0] += np.linspace(0.0, 700.0, 151)  # turns twice round: the angles wrap
    m = euler_to_matrix(a, order)
    raw = matrix_to_euler(_ry(0.7) @ m, order)
    want = np.unwrap(raw, period=360.0, axis=0)
    rel = _heading_of(m)
    out = np.empty_like(a)
    axes = np.array(["XYZ".index(c) for c in order], np.int64)
    turn = turn_root(a, axes, 0.7, out)
    assert np.abs(np.diff(raw, axis=0)).max() > 180  # the test crosses the wrap
    np.testing.assert_allclose(out, want, rtol=0, atol=1e-9)
    assert turn == pytest.approx(float(rel[-1] - rel[0]), abs=1e-12)


def test_root_deviation_has_the_bars_spread_of_length_and_turn():
    """Each bar travels the mean path scaled and turned (x + iz times a complex a_i):
    the basis of ``_root_deviation``, with standard normal weights, draws ``(a - 1) path``
    with the a_i's covariance (step length spread 0.2, turn spread 0.1 rad), is zero at the
    bar start and keeps the path's shape; one bar or a unit that stays in place: none."""
    from learn2dance.offline.training.figure_models import _root_deviation

    rng = np.random.default_rng(3)
    ph = np.linspace(0, 1, 64)
    m = np.zeros((64, 3))
    m[:, 0], m[:, 1], m[:, 2] = 40 * ph, 90.0, 10 * np.sin(np.pi * ph)
    a = 1 + rng.normal(0, 0.2, 400) + 1j * rng.normal(0, 0.1, 400)
    a -= a.mean() - 1
    mc = m[:, 0] + 1j * m[:, 2]
    inst = []
    for ai in a:
        r = m.copy()
        r[:, 0], r[:, 2] = (ai * mc).real, (ai * mc).imag
        inst.append(r)
    dev = _root_deviation(inst, np.mean(inst, axis=0), m)
    assert dev.shape == (2, 64, 2)
    np.testing.assert_allclose(dev[:, 0], 0.0, atol=1e-12)
    z = rng.standard_normal((20000, 2))
    end = np.tensordot(z, dev[:, -1], axes=1)  # (n, 2) end displacement deviations
    got = (end[:, 0] + 1j * end[:, 1]) / mc[-1]  # = a - 1
    assert abs(got.real.std() - a.real.std()) < 0.02
    assert abs(got.imag.std() - a.imag.std()) < 0.01
    assert _root_deviation(inst[:1], inst[0], m).shape == (0, 64, 2)
    still = [np.zeros((64, 3)) for _ in range(5)]
    assert _root_deviation(still, still[0], still[0]).shape == (0, 64, 2)


def test_each_bar_travels_its_own_length_and_the_angles_keep_their_draws(fm):
    """With the trained ``root_dev`` the bars of a unit end at different places (the
    training bars' spread), around the mean path's end; without it (a model trained before
    it existed) every bar travels the mean path. The angles of a bar do not change: the
    root's normals are drawn after the angles' ``z``."""
    u = fm.units["A"]
    assert u.root_dev is not None and u.root_dev.shape[0] > 0
    n, d = 40, u.means.shape[1]
    ends, plain = [], []
    for k in range(200):
        z = np.random.default_rng(100 + k).standard_normal((4 * n, d))
        a, r = fm.generate_bar("A", n, np.random.default_rng(k), z=z)
        ends.append(r[-1, [0, 2]])
        keep, u.root_dev = u.root_dev, None
        try:
            a0, r0 = fm.generate_bar("A", n, np.random.default_rng(k), z=z)
        finally:
            u.root_dev = keep
        np.testing.assert_array_equal(a, a0)
        plain.append(r0[-1, [0, 2]])
    ends, plain = np.array(ends), np.array(plain)
    np.testing.assert_allclose(plain, np.broadcast_to(plain[0], plain.shape), atol=1e-9)
    np.testing.assert_allclose(r[0], r0[0], atol=1e-9)  # bar start unchanged
    want = np.linalg.norm(u.root_dev[:, -1], axis=0)  # std of the end x / z
    np.testing.assert_allclose(ends.std(axis=0), want, rtol=0.25)
    assert np.linalg.norm(ends.mean(axis=0) - plain[0]) < 0.3 * want.max() + 1e-9


def test_figure_model_root_dev_of_the_wrong_shape_is_refused(trained):
    from learn2dance.realtime.errors import ModelError

    _, meta, arrays = trained
    bad = dict(arrays, u0_root_dev=arrays["u0_root_dev"][:, :-1])
    with pytest.raises(ModelError, match="u0_root_dev"):
        FigureModels.from_model(meta, bad)
    old = {k: v for k, v in arrays.items() if not k.endswith("root_dev")}
    assert FigureModels.from_model(meta, old).units["A"].root_dev is None
