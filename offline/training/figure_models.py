"""Training the dance figure models H^d (paper Section IV-A).

:func:`train_figure_models` fits, for every bar-unit label, a left-to-right
Gaussian HMM (full covariances; Baum-Welch in numpy, :func:`_fit_left_to_right`, the
same EM as ``hmmlearn.hmm.GaussianHMM`` but vectorised over the unit's bars) on the
motion features of that unit's bars
(:func:`learn2dance.realtime.motion.features.motion_features`: ``[Δf, Δ²f]`` of the joint
angles, degrees/frame), plus the unit's mean joint-angle trajectory and mean root
trajectory on a common phase grid. The result is plain JSON + arrays, loaded at run time
by :class:`learn2dance.realtime.motion.figure_models.FigureModels` (no hmmlearn there).

Left-to-right structure: ``startprob = [1, 0, ...]`` and ``a_ik = 0`` unless
``k in (i, i + 1)`` at initialisation; Baum-Welch re-estimation keeps zero transitions
at zero, and the start probabilities are not re-estimated (hmmlearn's ``params="tmc"``), so the
structure survives training (checked after fitting; a violation raises).

Mean root path: the bars' heading-relative root trajectories are averaged on the
(beat-warped) phase grid, then the mean x/z path is re-timed to the instances' mean
horizontal speed profile (``retime="root"``, :func:`_retime_root_path`): vector averaging
keeps the path but flattens the per-step speed rhythm where the steps differ in direction
(sways to either side), so the generated dancer glided at near-constant speed. The mean
path is also shorter than a bar's and the same in every bar: ``root_dev``
(:func:`_root_deviation`) stores how the bars' paths are scaled and turned copies of it
(step length and direction), which generation samples per bar.

Instance variation: besides the HMM, every state stores ``resid_covars``, the covariance
of the features' residuals from the unit's mean feature trajectory at the same phase
(weighted by the state posteriors). A state's emission covariance mixes two things: how
the velocity changes *within* the state (the figure's own shape, already in the mean
trajectory) and how one performance differs from another; generation samples the
latter only, so generated bars vary as much as real repetitions do, not more.

Covariances: hmmlearn's default covariance prior during EM, then every state covariance is made
symmetric and its eigenvalues floored at ``max(reg * mean variance, 1e-6)`` so sampling
and Cholesky factorisation never fail. Feature dimensions that never vary in training
(unused channels, fingers) are dropped (``active`` mask) and generated as the mean.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import solve_triangular

from learn2dance.offline.corpus.format import Corpus, Piece
from learn2dance.realtime.errors import ModelError, ParameterError
from learn2dance.realtime.motion.features import motion_features
from learn2dance.realtime.motion.figure_models import (
    SECTION_VERSION,
    bar_phase_knots,
    heading_relative,
    root_heading,
)
from learn2dance.realtime.motion.kinematics import Skeleton

#: phase samples of the stored mean trajectories (0 = bar start, 1 = next bar start)
N_MEAN = 64


def _circ_mean_deg(a: np.ndarray, axis: int = 0) -> np.ndarray:
    r = np.deg2rad(a)
    return np.rad2deg(np.arctan2(np.sin(r).mean(axis=axis), np.cos(r).mean(axis=axis)))


def _resample_motion(ang: np.ndarray, root: np.ndarray, fps: float, fps_to: float):
    """Resample unwrapped angles (F, D) and root (F, 3) from ``fps`` to ``fps_to``."""
    if abs(fps - fps_to) < 1e-9:
        return ang, root
    t = np.arange(ang.shape[0]) / fps
    tn = np.arange(int(np.floor(t[-1] * fps_to)) + 1) / fps_to
    a = np.stack([np.interp(tn, t, ang[:, d]) for d in range(ang.shape[1])], axis=1)
    r = np.stack([np.interp(tn, t, root[:, d]) for d in range(3)], axis=1)
    return a, r


def _piece_bars(p: Piece, n_frames: int, fps: float, start_s: float):
    """Per bar: (unit label, first frame, end frame exclusive, phases of frames k0..k1)."""
    out = []
    units = p.bar_unit_labels()
    for i, lab in enumerate(units):
        t0, t1 = p.bar_times[i], p.bar_times[i + 1]
        k0 = int(np.ceil((t0 - start_s) * fps - 1e-9))
        k1 = int(np.ceil((t1 - start_s) * fps - 1e-9))  # first frame of the next bar
        if k0 < 0 or k1 >= n_frames or k1 - k0 < 3:
            continue
        out.append((lab, k0, k1))
    return out


def _retime_root_path(mean_root: np.ndarray, inst_roots: list[np.ndarray]) -> np.ndarray:
    """Re-time the mean root path so its horizontal speed follows the instances' mean
    speed profile.

    ``mean_root`` (N, 3) is the average of the bars' root trajectories ``inst_roots``
    (each (N, 3), x/z from the bar start in its heading frame, on the same phase grid).
    Averaging *vectors* keeps the path but flattens the per-step speed rhythm wherever
    the instances' steps differ in direction or length (a dancer's per-beat steps:
    accelerate, land, accelerate): ``|mean v| < mean |v|`` and its minima wash out.
    Here the path stays the mean path (same start, end and shape) but the arc length
    covered by phase φ is ``L * S(φ) / S(1)``, with L the mean path's length and S the
    cumulative mean over instances of their own horizontal speed, so the stepping
    rhythm (where the dancer slows and speeds up within the bar) is the instances'
    average. Height (y) is left as the plain mean.
    """
    xz = mean_root[:, [0, 2]]
    seg = np.linalg.norm(np.diff(xz, axis=0), axis=1)
    c = np.concatenate([[0.0], np.cumsum(seg)])
    sp = np.mean([np.linalg.norm(np.diff(r[:, [0, 2]], axis=0), axis=1) for r in inst_roots], 0)
    if c[-1] < 1e-9 or sp.sum() < 1e-9:
        return mean_root
    target = np.concatenate([[0.0], np.cumsum(sp)]) / sp.sum() * c[-1]
    k = np.arange(xz.shape[0], dtype=float)
    phi = np.interp(target, c + 1e-12 * k, k)  # phase (grid index) at that arc length
    out = mean_root.copy()
    out[:, 0] = np.interp(phi, k, xz[:, 0])
    out[:, 2] = np.interp(phi, k, xz[:, 1])
    return out


def _retime_pose_path(
    skel: Skeleton, mean_angles: np.ndarray, mean_root: np.ndarray, ma: list, mr: list
) -> tuple[np.ndarray, np.ndarray]:
    """Re-time the whole mean trajectory (angles (N, D) and root (N, 3)) so that its mean
    joint speed follows the instances' average speed profile (the speed BAS measures).

    The same construction as :func:`_retime_root_path` with the pose path measured by
    forward kinematics: arc length = cumulative mean over joints of the joint
    displacement (a norm on the stacked joint positions); the mean trajectory keeps its
    poses, in order, but passes them at the rate at which the instances, on average,
    move: where every performance slows down (a step landing, a turn's end) the mean
    slows down too, even where the instances' exact timing differs a little and plain
    averaging blurs the slow-down.
    """
    from learn2dance.realtime.motion.kinematics import forward_kinematics

    n_j = skel.n_joints

    def speed(a: np.ndarray, r: np.ndarray) -> np.ndarray:
        pos, _ = forward_kinematics(skel, r, a.reshape(a.shape[0], n_j, 3))
        return np.linalg.norm(np.diff(pos, axis=0), axis=2).mean(axis=1)

    c = np.concatenate([[0.0], np.cumsum(speed(mean_angles, mean_root))])
    sp = np.mean([speed(a, r) for a, r in zip(ma, mr, strict=True)], axis=0)
    if c[-1] < 1e-9 or sp.sum() < 1e-9:
        return mean_angles, mean_root
    target = np.concatenate([[0.0], np.cumsum(sp)]) / sp.sum() * c[-1]
    k = np.arange(c.size, dtype=float)
    phi = np.interp(target, c + 1e-12 * k, k)
    a_out = np.stack([np.interp(phi, k, mean_angles[:, j]) for j in range(mean_angles.shape[1])], 1)
    r_out = np.stack([np.interp(phi, k, mean_root[:, j]) for j in range(3)], 1)
    return a_out, r_out


def _init_transmat(n_states: int, mean_len: float) -> np.ndarray:
    stay = float(np.clip(1.0 - n_states / max(mean_len, 1.0), 0.5, 0.98))
    a = np.zeros((n_states, n_states))
    for i in range(n_states - 1):
        a[i, i], a[i, i + 1] = stay, 1.0 - stay
    a[-1, -1] = 1.0
    return a


def _floor_cov(c: np.ndarray, reg: float) -> np.ndarray:
    c = 0.5 * (c + c.T)
    w, v = np.linalg.eigh(c)
    fl = max(reg * float(np.mean(np.diag(c))), 1e-6)
    w = np.maximum(w, fl)
    out = (v * w) @ v.T
    return 0.5 * (out + out.T)


class _LtrFit:
    """Result of :func:`_fit_left_to_right`: parameters, posteriors, log-likelihoods."""

    def __init__(self, transmat, means, covars, post, loglik, n_iter, history):
        self.transmat = transmat  # (P, P)
        self.means = means  # (P, D)
        self.covars = covars  # (P, D, D)
        self.post = post  # (T, P) state posteriors of the final parameters
        self.loglik = loglik  # total log-likelihood of the final parameters
        self.n_iter = n_iter  # EM iterations run
        self.history = history  # log-likelihood before each M-step


def _log_emissions(x: np.ndarray, means: np.ndarray, covars: np.ndarray, reg: float):
    """Log N(x_t; mu_i, Sigma_i) for all frames and states: (T, D) -> (T, P).

    One Cholesky factorisation and one triangular solve per state over all frames (no
    per-sequence work). A covariance that is not positive definite is eigenvalue-floored
    (``_floor_cov(c, reg)``) first.
    """
    t, d = x.shape
    out = np.empty((t, means.shape[0]))
    for i, (m, c) in enumerate(zip(means, covars, strict=True)):
        try:
            lc = np.linalg.cholesky(c)
        except np.linalg.LinAlgError:
            lc = np.linalg.cholesky(_floor_cov(c, reg))
        li = solve_triangular(lc, np.eye(d), lower=True, check_finite=False)  # L^-1
        z = li @ (x - m).T  # a GEMM: much faster than a triangular solve on T columns
        logdet = 2.0 * np.log(np.diag(lc)).sum()
        out[:, i] = -0.5 * (d * np.log(2.0 * np.pi) + logdet + np.einsum("ij,ij->j", z, z))
    return out


def _lse(x: np.ndarray, axis: int) -> np.ndarray:
    """log-sum-exp along ``axis`` that returns -inf (no warning) where all terms are -inf."""
    m = np.max(x, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        return np.log(np.exp(x - m).sum(axis=axis)) + np.squeeze(m, axis=axis)


def _forward_backward(logb: np.ndarray, lens: np.ndarray, transmat: np.ndarray):
    """Forward-backward in the log domain of an HMM starting in state 0, vectorised over
    sequences (padded to the longest; the time loop runs once for all of them).

    logb : (T, P) log emission densities of the concatenated sequences; lens : (S,);
    transmat : (P, P) (zeros allowed: log 0 = -inf, as hmmlearn).
    Returns ``(gamma (T, P), xi_sum (P, P), loglik)`` (loglik summed over sequences).
    """
    p = logb.shape[1]
    s_n, l_max = len(lens), int(lens.max())
    starts = np.concatenate([[0], np.cumsum(lens)[:-1]])
    tt = np.arange(l_max)
    valid = tt[None, :] < lens[:, None]  # (S, L)
    idx = np.where(valid, starts[:, None] + tt[None, :], 0)
    lb = np.where(valid[:, :, None], logb[idx], 0.0)  # (S, L, P)
    with np.errstate(divide="ignore"):
        la_t = np.log(transmat)
        log_start = np.log(np.eye(p)[0])
    alpha = np.empty((s_n, l_max, p))
    alpha[:, 0] = log_start + lb[:, 0]
    for k in range(1, l_max):
        a = _lse(alpha[:, k - 1, :, None] + la_t[None], axis=1) + lb[:, k]
        alpha[:, k] = np.where(valid[:, k, None], a, alpha[:, k - 1])
    beta = np.zeros((s_n, l_max, p))
    for k in range(l_max - 2, -1, -1):
        nb = _lse(la_t[None] + (lb[:, k + 1] + beta[:, k + 1])[:, None, :], axis=2)
        beta[:, k] = np.where(valid[:, k + 1, None], nb, 0.0)
    ll_seq = _lse(alpha[np.arange(s_n), lens - 1], axis=1)  # (S,)
    gamma = np.exp(alpha + beta - ll_seq[:, None, None])
    # xi summed over time: alpha_k(i) a_ij b_{k+1}(j) beta_{k+1}(j) / P(sequence)
    lx = (
        alpha[:, :-1, :, None]
        + la_t[None, None]
        + (lb[:, 1:] + beta[:, 1:])[:, :, None, :]
        - ll_seq[:, None, None, None]
    )
    xi = (np.exp(lx) * valid[:, 1:, None, None]).sum(axis=(0, 1))
    return gamma[valid], xi, float(ll_seq.sum())


def _fit_left_to_right(
    x: np.ndarray,
    lens: np.ndarray,
    means: np.ndarray,
    covars: np.ndarray,
    transmat: np.ndarray,
    *,
    n_iter: int,
    tol: float,
    covars_prior: float = 1e-2,
    reg: float = 1e-3,
) -> _LtrFit:
    """Baum-Welch for a left-to-right full-covariance Gaussian HMM (start in state 0).

    The same EM as ``hmmlearn.hmm.GaussianHMM(covariance_type="full", params="tmc",
    init_params="")`` with its default priors (means_weight 0, covars_prior added to
    every entry of the scatter, transmat_prior 1; tested equal), but with the emission
    densities computed for all frames at once and the forward-backward recursion
    vectorised over sequences, instead of hmmlearn's per-sequence Python loop.
    Zero transitions stay zero (xi of a zero transition is zero). Stops after ``n_iter``
    iterations or when the log-likelihood gain is below ``tol`` (nats, whole data); if an
    iteration lowers the likelihood (round-off only), the previous parameters are kept.

    x : (T, D) features of the concatenated sequences; lens : (S,) their lengths;
    means (P, D), covars (P, D, D), transmat (P, P): initial parameters.
    """
    lens = np.asarray(lens, int)
    a, mu, cv = transmat.copy(), means.copy(), covars.copy()
    hist: list[float] = []
    it = 0
    prev = None
    while it < n_iter:
        it += 1
        gamma, xi, ll = _forward_backward(_log_emissions(x, mu, cv, reg), lens, a)
        if not np.isfinite(ll) or (hist and ll < hist[-1]):
            # EM cannot decrease the likelihood except by round-off (a state collapsing
            # on a near-singular covariance): keep the previous parameters and stop
            if prev is None:
                raise ValueError("non-finite log-likelihood at the initial parameters")
            a, mu, cv = prev
            break
        hist.append(ll)
        prev = (a.copy(), mu.copy(), cv.copy())
        # M-step
        a = np.where(transmat == 0, 0.0, xi)
        a /= np.maximum(a.sum(axis=1, keepdims=True), 1e-300)
        w = gamma.sum(axis=0)  # (P,)
        wd = np.maximum(w, 1e-300)
        mu = (gamma.T @ x) / wd[:, None]
        for i in range(mu.shape[0]):
            xc = x - mu[i]
            cv[i] = (covars_prior + (xc * gamma[:, i : i + 1]).T @ xc) / max(wd[i], 1e-5)
        if len(hist) > 1 and hist[-1] - hist[-2] < tol:
            break
    gamma, _, ll = _forward_backward(_log_emissions(x, mu, cv, reg), lens, a)
    return _LtrFit(a, mu, cv, gamma, ll, it, hist)


@dataclass
class _TrainingMotion:
    """The corpus motion the figure models learn from: the first moving piece's skeleton
    and frame rate, and per piece ``(piece, angles (F, D) unwrapped, root (F, 3), start_s)``
    resampled to that rate."""

    skel: Skeleton
    fps: float
    pieces: list[tuple[Piece, np.ndarray, np.ndarray, float]]


@dataclass
class _UnitFit:
    """Settings of one unit's HMM fit (see :func:`train_figure_models`)."""

    n_states: int
    n_iter: int
    tol: float
    reg: float
    retime: str


#: one training bar of a unit: (features (n, 2D), heading-relative angles (n + 1, D),
#: root (n + 1, 3), n frames, meter, phases (n + 1,))
_Bar = tuple[np.ndarray, np.ndarray, np.ndarray, int, int, np.ndarray]


def train_figure_models(
    corpus: Corpus,
    labels: list[str],
    *,
    n_states: int = 5,
    seed: int = 0,
    n_iter: int = 15,
    tol: float = 1e-3,
    reg: float = 1e-3,
    beat_phase: bool = True,
    retime: str = "root",
    progress: Callable[[int, int, str], None] | None = None,
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Train one H^d model per bar-unit label.

    Parameters
    ----------
    corpus : training corpus (pieces without motion are skipped with a note)
    labels : the bar-unit labels to model (``corpus.unit_label``); a label without any
        training bar gets a fallback (another bar of the same figure, else the most
        frequent unit) recorded in ``meta["fallback"]``
    n_states : states P per left-to-right HMM (fewer for units with short bars: at most a
        quarter of the median bar length in frames, at least 1)
    seed : kept for API compatibility (training is deterministic: uniform-segmentation
        initialisation, no random restarts)
    n_iter : at most this many Baum-Welch iterations
    tol : EM stops when the log-likelihood gains less than this per training frame (nats)
    reg : covariance eigenvalue floor relative to the mean variance
    beat_phase : average the bars on beat-warped phase (each of a bar's beats from
        ``piece.json["beats"]`` at phase k / meter; see
        :func:`~learn2dance.realtime.motion.figure_models.bar_phase_knots`) instead of time-linear
        phase, for pieces that list their beats
    retime : ``"root"``: re-time the mean root path to the instances' mean horizontal
        speed profile (:func:`_retime_root_path`), keeping the per-step speed rhythm
        that vector averaging flattens; ``"pose"``: re-time the whole mean trajectory to
        the instances' mean joint-speed profile (:func:`_retime_pose_path`);
        ``"none"``: plain means
    progress : called as ``progress(done, total, label)`` after each unit

    Returns
    -------
    ``(meta, arrays)``: ``meta`` is the JSON section ``model.json["figure_models"]``
    (version, skeleton, fps, labels, per-unit info, notes, fallback); ``arrays`` the npz
    group ``figure_models`` (per unit ``u{i}_transmat``, ``_startprob``, ``_means``,
    ``_covars``, ``_resid_covars`` (instance variation per state, see the module
    docstring), ``_occupancy``, ``_mean_angles`` (N_MEAN, J*3), ``_mean_root``
    (N_MEAN, 3), ``_root_dev`` (C, N_MEAN, 2), C = 2 or 0 (:func:`_root_deviation`); global
    ``active`` (2 J 3,) bool, ``angle_min``/``angle_max``/``centre``
    (J, 3) degrees, ``home_root`` (3,)).
    """
    from threadpoolctl import threadpool_limits

    if n_states < 1:
        raise ParameterError(f"n_states must be >= 1, got {n_states}")
    if retime not in ("none", "root", "pose"):
        raise ParameterError(f"retime must be 'none', 'root' or 'pose', got {retime!r}")
    notes: list[str] = []
    motion = _training_motion(corpus, notes)
    skel, fps = motion.skel, motion.fps
    allang = np.concatenate([a for _, a, _, _ in motion.pieces])
    centre = _circ_mean_deg(allang, axis=0)
    feats_all, bars = _unit_bars(motion, centre, labels, beat_phase, notes)
    fa = np.concatenate(feats_all)
    active = fa.std(axis=0) > 1e-6
    if not active.any():
        raise ModelError(corpus.dir, "figure models: the motion never moves")

    fit = _UnitFit(n_states, n_iter, tol, reg, retime)
    keys, meter_fallback = _model_keys(labels, bars)
    with threadpool_limits(1):
        meta_units, arrays = _train_units(corpus, keys, skel, active, fit, notes, progress)
    trained = list(meta_units)
    if not trained:
        raise ModelError(corpus.dir, "figure models: no bar of any label has motion")
    arrays.update(_global_arrays(motion, allang, centre, active))
    fallback = _label_fallbacks(labels, trained, meta_units, meter_fallback)
    meta = _section_meta(skel, fps, n_states, beat_phase, retime, meta_units, fallback)
    meta["n_active_dims"] = int(active.sum())
    meta["notes"] = notes
    return meta, arrays


def _global_arrays(
    motion: _TrainingMotion, allang: np.ndarray, centre: np.ndarray, active: np.ndarray
) -> dict[str, np.ndarray]:
    """The section's arrays shared by all units: active dimensions, angle ranges and
    centre (degrees), the mean root position."""
    angle_min, angle_max = _angle_ranges(allang, centre)
    return {
        "active": active,
        "angle_min": angle_min,
        "angle_max": angle_max,
        "centre": centre.reshape(-1, 3),
        "home_root": np.concatenate([r for _, _, r, _ in motion.pieces]).mean(axis=0),
    }


def _section_meta(
    skel: Skeleton,
    fps: float,
    n_states: int,
    beat_phase: bool,
    retime: str,
    meta_units: dict[str, Any],
    fallback: dict[str, Any],
) -> dict[str, Any]:
    """``model.json["figure_models"]`` up to the label fallbacks (the caller adds the
    active dimensions and the notes)."""
    return {
        "version": SECTION_VERSION,
        "kind": "left-to-right GaussianHMM per bar unit, full covariances",
        "features": "[d1, d2] of joint angles (eq. 4-6), degrees/frame at fps; wrap rule",
        "rule": "wrap",
        "root_heading": True,
        "beat_phase": bool(beat_phase),
        "retime": retime,
        "skeleton": skel.to_dict(),
        "fps": float(fps),
        "n_states": int(n_states),
        "n_mean": N_MEAN,
        "labels": list(meta_units),
        "units": meta_units,
        "fallback": fallback,
    }


def _train_units(
    corpus: Corpus,
    keys: list[tuple[str, str, list[_Bar]]],
    skel: Skeleton,
    active: np.ndarray,
    fit: _UnitFit,
    notes: list[str],
    progress: Callable[[int, int, str], None] | None,
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """One H^d per model key with training bars (the others get a note): the per-unit
    meta (in training order, ``index`` i) and the arrays ``u{i}_*``."""
    meta_units: dict[str, Any] = {}
    arrays: dict[str, np.ndarray] = {}
    for done, (key, lab, inst) in enumerate(keys, start=1):
        if not inst:
            notes.append(f"unit {lab}: no training bars with motion")
        else:
            unit_arrays, info = _train_unit(corpus, key, inst, skel, active, fit, notes)
            i = len(meta_units)
            arrays.update({f"u{i}_{k}": v for k, v in unit_arrays.items()})
            meta_units[key] = {"index": i, "unit": lab, **info}
        if progress is not None:
            progress(done, len(keys), lab)
    return meta_units, arrays


def _training_motion(corpus: Corpus, notes: list[str]) -> _TrainingMotion:
    """The motion of the corpus pieces that have it and share the first one's skeleton
    (the others get a note); raises :class:`ModelError` if no piece has motion."""
    skel: Skeleton | None = None
    fps = None
    pieces = []
    for p in corpus.pieces:
        if not p.has_motion:
            notes.append(f"piece {p.id}: no motion, skipped")
            continue
        m = p.load_motion()
        if skel is None:
            skel, fps = m.skeleton, m.fps
        elif m.skeleton.names != skel.names:
            notes.append(f"piece {p.id}: skeleton differs from the first piece's, skipped")
            continue
        ang = np.unwrap(m.angles.reshape(m.n_frames, -1), period=360.0, axis=0)
        root = m.root_pos
        ang, root = _resample_motion(ang, root, m.fps, fps)
        pieces.append((p, ang, root, m.start_s))
    if skel is None or fps is None:
        raise ModelError(corpus.dir, "figure models: no piece of the corpus has motion")
    return _TrainingMotion(skel, fps, pieces)


def _unit_bars(
    motion: _TrainingMotion,
    centre: np.ndarray,
    labels: list[str],
    beat_phase: bool,
    notes: list[str],
) -> tuple[list[np.ndarray], dict[str, list[_Bar]]]:
    """Every piece's motion features, and the training bars of each label (each on the
    360° branch nearest ``centre``, heading-relative, with its bar phases); bars of units
    not in ``labels`` are counted in a note."""
    skel, fps = motion.skel, motion.fps
    feats_all: list[np.ndarray] = []
    bars: dict[str, list[_Bar]] = {lab: [] for lab in labels}
    unknown: dict[str, int] = {}
    for p, ang, root, start_s in motion.pieces:
        # put every piece on the branch nearest the global circular mean
        ang = ang - 360.0 * np.round((ang.mean(axis=0) - centre) / 360.0)
        f = motion_features(ang)
        heading = root_heading(skel, ang[:, :3])
        feats_all.append(f)
        beats = p.beats[:, 0] if beat_phase and p.beats is not None and len(p.beats) else None
        bar_i = {}
        for lab, k0, k1 in _piece_bars(p, ang.shape[0], fps, start_s):
            bar_i[k0] = int(np.searchsorted(p.bar_times, start_s + k0 / fps, side="right") - 1)
            if lab not in bars:
                unknown[lab] = unknown.get(lab, 0) + 1
                continue
            a_rel, r_rel = heading_relative(
                skel, ang[k0 : k1 + 1], root[k0 : k1 + 1], float(heading[k0])
            )
            # Euler conversion resets the 360° branch: back to the one nearest the centre
            a_rel[:, :3] -= 360.0 * np.round((a_rel[:, :3].mean(axis=0) - centre[:3]) / 360.0)
            tk = start_s + np.arange(k0, k1 + 1) / fps
            kt, kp = bar_phase_knots(
                p.bar_times[bar_i[k0]], p.bar_times[bar_i[k0] + 1], beats, p.meter
            )
            phases = np.interp(tk, kt, kp, left=0.0, right=1.0)
            bars[lab].append((f[k0:k1], a_rel, r_rel, k1 - k0, p.meter, phases))
    if unknown:
        notes.append(f"bar units not in labels, ignored: {sorted(unknown)}")
    return feats_all, bars


def _angle_ranges(allang: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(angle_min, angle_max) (J, 3) degrees of the training angles around ``centre``."""
    wrapped = centre + (allang - centre + 180.0) % 360.0 - 180.0
    angle_min = wrapped.min(axis=0).reshape(-1, 3)
    angle_max = wrapped.max(axis=0).reshape(-1, 3)
    # the root's orientation carries the dancer's heading, which accumulates over a dance
    # (a waltz turns): no range for it
    angle_min[0] = centre[:3] - 180.0
    angle_max[0] = centre[:3] + 180.0
    return angle_min, angle_max


def _model_keys(
    labels: list[str], bars: dict[str, list[_Bar]]
) -> tuple[list[tuple[str, str, list[_Bar]]], dict[str, str]]:
    """The models to train, ``(model key, unit label, bars)``, and the meter fallbacks.

    A unit danced in several meters (a figure used in 3/4 and 4/4) gets one model per
    meter, keyed ``"LABEL@METER"``; the plain label falls back to its most frequent meter.
    """
    keys: list[tuple[str, str, list[_Bar]]] = []
    meter_fallback: dict[str, str] = {}
    for lab in labels:
        inst = bars[lab]
        meters = sorted({b[4] for b in inst})
        if len(meters) <= 1:
            keys.append((lab, lab, inst))
            continue
        counts = {m: sum(b[4] == m for b in inst) for m in meters}
        for m in meters:
            keys.append((f"{lab}@{m}", lab, [b for b in inst if b[4] == m]))
        meter_fallback[lab] = f"{lab}@{max(meters, key=lambda m: counts[m])}"
    return keys, meter_fallback


def _train_unit(
    corpus: Corpus,
    key: str,
    inst: list[_Bar],
    skel: Skeleton,
    active: np.ndarray,
    fit: _UnitFit,
    notes: list[str],
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Train the model ``key`` on its bars ``inst``: the unit's arrays (without the
    ``u{i}_`` prefix) and its ``meta["units"]`` entry (without index and unit)."""
    lens = np.array([b[3] for b in inst])
    med = float(np.median(lens))
    p_u = int(max(1, min(fit.n_states, med // 4)))
    x = np.concatenate([f[:, active] for f, *_ in inst])
    mean_angles, mean_root, root_dev = _mean_trajectories(inst, skel, fit.retime)
    hmm = _fit_unit_hmm(x, lens, p_u, med, fit, key, notes)
    a = hmm.transmat
    mask = np.eye(p_u, dtype=bool) | np.eye(p_u, k=1, dtype=bool)
    if np.any(a[~mask] != 0.0):
        raise ModelError(corpus.dir, f"figure model {key}: left-to-right structure lost")
    covs = np.array([_floor_cov(c, fit.reg) for c in hmm.covars])
    rcov = _residual_covars(inst, active, hmm.post, covs, fit.reg)
    unit_arrays = {
        "transmat": a,
        "startprob": np.eye(p_u)[0],
        "means": np.asarray(hmm.means, float),
        "covars": covs,
        "resid_covars": np.array(rcov),
        "occupancy": hmm.occupancy,
        "mean_angles": mean_angles,
        "mean_root": mean_root,
        "root_dev": root_dev,
    }
    ll = hmm.loglik
    info = {
        "n_bars": len(inst),
        "n_frames_median": med,
        "n_states": p_u,
        "train_loglik_per_frame": round(ll, 4) if np.isfinite(ll) else None,
        "em_iterations": int(hmm.n_iter) if np.isfinite(ll) else 0,
    }
    return unit_arrays, info


def _mean_trajectories(
    inst: list[_Bar], skel: Skeleton, retime: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The unit's mean joint-angle (N_MEAN, D) and root (N_MEAN, 3) trajectories on the
    phase grid, re-timed as ``retime`` says, and the bars' root travel deviation
    (:func:`_root_deviation`)."""
    grid = np.linspace(0.0, 1.0, N_MEAN)
    d = skel.n_joints * 3
    ma, mr = [], []
    for _, a, r, _n, _m, ph in inst:
        ma.append(np.stack([np.interp(grid, ph, a[:, j]) for j in range(d)], axis=1))
        rr = r  # already x/z relative to the bar start, in its heading frame
        mr.append(np.stack([np.interp(grid, ph, rr[:, j]) for j in range(3)], axis=1))
    mean_angles = np.mean(ma, axis=0)
    mean_root = np.mean(mr, axis=0)
    plain = mean_root
    if retime == "root":
        mean_root = _retime_root_path(mean_root, mr)
    elif retime == "pose":
        mean_angles, mean_root = _retime_pose_path(skel, mean_angles, mean_root, ma, mr)
    return mean_angles, mean_root, _root_deviation(mr, plain, mean_root)


def _root_deviation(
    inst_roots: list[np.ndarray], mean_root: np.ndarray, path: np.ndarray
) -> np.ndarray:
    """How far and in which direction the unit's bars travel, relative to the mean path.

    The mean path is the average of the bars' travel vectors (``mean_root``, each bar
    ``inst_roots[i]`` (N, 3), x/z from the bar start in its heading frame): where the bars
    differ in step length or direction it travels less far than a bar does
    (``|mean| < mean |.|``), and every generated bar of the unit would travel the same,
    so the generated trunk moved slower and more evenly than the real one. Each bar's
    x/z path ``p_i`` is fitted (least squares) as the mean path ``m`` scaled and turned,
    ``p_i ~ a_i m`` with ``a_i`` complex (x + iz); the ``a_i`` average 1, and their
    covariance (real, imaginary parts) is the unit's spread of step length and turn.
    Returns the deviation basis ``(2, N, 2)`` of the final (re-timed) mean path ``path``:
    ``sum_c z_c dev[c]`` with standard normal ``z_c`` is ``(a - 1) path`` for an ``a`` of
    that covariance (generation draws one per bar, ``FigureModels.generate_bar``; the
    path's shape and smoothness are kept, only its length and direction vary). (0, N, 2)
    for a unit with a single bar or one that stays in place."""
    m = mean_root[:, 0] + 1j * mean_root[:, 2]
    mm = float(np.sum(np.abs(m) ** 2))
    n = len(inst_roots)
    if n < 2 or mm < 1e-12:
        return np.zeros((0, path.shape[0], 2))
    a = np.array([np.sum(np.conj(m) * (r[:, 0] + 1j * r[:, 2])) / mm for r in inst_roots])
    cov = np.cov(np.stack([a.real, a.imag])) + 1e-12 * np.eye(2)
    chol = np.linalg.cholesky(cov)
    px, pz = path[:, 0], path[:, 2]
    along, across = np.stack([px, pz], 1), np.stack([-pz, px], 1)  # m and i m
    dev0 = chol[0, 0] * along + chol[1, 0] * across
    dev1 = chol[1, 1] * across
    return np.stack([dev0, dev1])


@dataclass
class _UnitHmm:
    """A unit's fitted (or, if EM failed, initial) HMM: transitions (P, P), means (P, D),
    covariances (P, D, D), state posteriors (T, P), occupancy (P,) frames per bar,
    log-likelihood per frame (nan if EM failed) and EM iterations."""

    transmat: np.ndarray
    means: np.ndarray
    covars: np.ndarray
    post: np.ndarray
    occupancy: np.ndarray
    loglik: float
    n_iter: int


def _fit_unit_hmm(
    x: np.ndarray,
    lens: np.ndarray,
    p_u: int,
    med: float,
    fit: _UnitFit,
    key: str,
    notes: list[str],
) -> _UnitHmm:
    """Left-to-right HMM of ``p_u`` states on the unit's features ``x`` (bars of
    ``lens`` frames), initialised by uniform segmentation (a near-converged start: EM
    then needs a few iterations); if EM fails the initial model is kept (noted)."""
    seg = [np.minimum((np.arange(n) * p_u) // n, p_u - 1) for n in lens]
    s = np.concatenate(seg)
    means = np.stack([x[s == i].mean(axis=0) for i in range(p_u)])
    var = x.var(axis=0).mean()
    covs = []
    for i in range(p_u):
        xi = x[s == i]
        c = np.cov(xi, rowvar=False) if xi.shape[0] > 1 else np.eye(x.shape[1]) * var
        covs.append(_floor_cov(np.atleast_2d(c), max(fit.reg, 1e-2)))
    a0 = _init_transmat(p_u, med)
    try:
        res = _fit_left_to_right(
            x,
            lens,
            means,
            np.array(covs),
            a0,
            n_iter=fit.n_iter,
            tol=fit.tol * float(lens.sum()),
            reg=fit.reg,
        )
        ll = res.loglik / x.shape[0]
        occ = res.post.sum(axis=0) / len(lens)
        if not np.isfinite(ll):
            raise ValueError("non-finite log-likelihood")
    except (ValueError, np.linalg.LinAlgError) as e:
        notes.append(f"unit {key}: EM failed ({e}); kept the initial segmentation model")
        post = np.eye(p_u)[s]
        return _UnitHmm(a0, means, np.array(covs), post, np.full(p_u, med / p_u), np.nan, 0)
    return _UnitHmm(res.transmat, res.means, res.covars, res.post, occ, ll, res.n_iter)


def _residual_covars(
    inst: list[_Bar], active: np.ndarray, post: np.ndarray, covs: np.ndarray, reg: float
) -> list[np.ndarray]:
    """Instance variation per state: the covariance of the features' residuals from the
    unit's mean feature trajectory at the same phase, weighted by the state posteriors
    (a state with under 2 frames of weight keeps its emission covariance)."""
    grid = np.linspace(0.0, 1.0, N_MEAN)
    n_dims = int(active.sum())
    fbar = np.mean(
        [
            np.stack([np.interp(grid, np.arange(n) / n, f[:, k]) for k in range(n_dims)], 1)
            for f, n in ((b[0][:, active], b[3]) for b in inst)
        ],
        axis=0,
    )
    res = np.concatenate(
        [
            f[:, active]
            - np.stack(
                [np.interp(np.arange(n) / n, grid, fbar[:, k]) for k in range(n_dims)],
                1,
            )
            for f, n in ((b[0], b[3]) for b in inst)
        ]
    )
    rcov = []
    for st in range(post.shape[1]):
        w = post[:, st]
        if w.sum() < 2:
            rcov.append(covs[st])
            continue
        c = (res * w[:, None]).T @ res / w.sum()
        rcov.append(_floor_cov(c, reg))
    return rcov


def _label_fallbacks(
    labels: list[str],
    trained: list[str],
    meta_units: dict[str, Any],
    meter_fallback: dict[str, str],
) -> dict[str, str]:
    """``meta["fallback"]``: the model of a label without its own (its most frequent
    meter's for a multi-meter unit, else another bar of the same figure, else the most
    frequent unit)."""
    counts = {lab: meta_units[lab]["n_bars"] for lab in trained}
    most = max(trained, key=lambda k: counts[k])
    fallback = dict(meter_fallback)
    for lab in labels:
        if lab in meta_units or lab in fallback:
            continue
        base = lab.split("#", 1)[0]
        same = [t for t in trained if t.split("#", 1)[0] == base]
        fallback[lab] = same[0] if same else most
    return fallback
