"""Training the dance figure models H^d (paper Section IV-A) with hmmlearn.

:func:`train_figure_models` fits, for every bar-unit label, a left-to-right
``hmmlearn.hmm.GaussianHMM`` (full covariances) on the motion features of that unit's bars
(:func:`learn2dance.realtime.motion_features.motion_features`: ``[Δf, Δ²f]`` of the joint
angles, degrees/frame), plus the unit's mean joint-angle trajectory and mean root
trajectory on a common phase grid. The result is plain JSON + arrays, loaded at run time
by :class:`learn2dance.realtime.figure_models.FigureModels` (no hmmlearn there).

Left-to-right structure: ``startprob = [1, 0, ...]`` and ``a_ik = 0`` unless
``k in (i, i + 1)`` at initialisation; Baum-Welch re-estimation keeps zero transitions
at zero, and the start probabilities are not re-estimated (``params="tmc"``), so the
structure survives training (checked after fitting; a violation raises).

Instance variation: besides the HMM, every state stores ``resid_covars``, the covariance
of the features' residuals from the unit's mean feature trajectory at the same phase
(weighted by the state posteriors). A state's emission covariance mixes two things: how
the velocity changes *within* the state (the figure's own shape, already in the mean
trajectory) and how one performance differs from another; generation samples the
latter only, so generated bars vary as much as real repetitions do, not more.

Covariances: hmmlearn's ``min_covar`` during EM, then every state covariance is made
symmetric and its eigenvalues floored at ``max(reg * mean variance, 1e-6)`` so sampling
and Cholesky factorisation never fail. Feature dimensions that never vary in training
(unused channels, fingers) are dropped (``active`` mask) and generated as the mean.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from typing import Any

import numpy as np

from learn2dance.realtime.errors import ModelError, ParameterError
from learn2dance.realtime.figure_models import (
    SECTION_VERSION,
    bar_phase_knots,
    heading_relative,
    root_heading,
)
from learn2dance.realtime.kinematics import Skeleton
from learn2dance.realtime.motion_features import motion_features

from .corpus import Corpus, Piece

#: phase samples of the stored mean trajectories (0 = bar start, 1 = next bar start)
N_MEAN = 64


def _fast_full_hmm_class():
    """hmmlearn's GaussianHMM with the full-covariance E-step statistics computed by
    BLAS matrix products instead of a 3-operand ``np.einsum`` (same numbers, ~10x faster
    for 100+ dimensional features)."""
    from hmmlearn.hmm import GaussianHMM

    class FastFullGaussianHMM(GaussianHMM):
        _skip_cov = False

        def _needs_sufficient_statistics_for_covars(self):
            return False if self._skip_cov else super()._needs_sufficient_statistics_for_covars()

        def _accumulate_sufficient_statistics(
            self, stats, X, lattice, posteriors, fwdlattice, bwdlattice
        ):
            need = super()._needs_sufficient_statistics_for_covars()
            self._skip_cov = True
            try:
                super()._accumulate_sufficient_statistics(
                    stats=stats,
                    X=X,
                    lattice=lattice,
                    posteriors=posteriors,
                    fwdlattice=fwdlattice,
                    bwdlattice=bwdlattice,
                )
            finally:
                self._skip_cov = False
            if need:
                for c in range(self.n_components):
                    stats["obs*obs.T"][c] += (X * posteriors[:, c : c + 1]).T @ X

    return FastFullGaussianHMM


@contextlib.contextmanager
def _quiet_hmmlearn():
    """Silence hmmlearn's "model is not converging" log lines during training."""
    log = logging.getLogger("hmmlearn")
    old = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(old)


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


def train_figure_models(
    corpus: Corpus,
    labels: list[str],
    *,
    n_states: int = 5,
    seed: int = 0,
    n_iter: int = 15,
    reg: float = 1e-3,
    beat_phase: bool = True,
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
    seed : random state of hmmlearn
    n_iter : Baum-Welch iterations
    reg : covariance eigenvalue floor relative to the mean variance
    beat_phase : average the bars on beat-warped phase (each of a bar's beats from
        ``piece.json["beats"]`` at phase k / meter; see
        :func:`~learn2dance.realtime.figure_models.bar_phase_knots`) instead of time-linear
        phase, for pieces that list their beats
    progress : called as ``progress(done, total, label)`` after each unit

    Returns
    -------
    ``(meta, arrays)``: ``meta`` is the JSON section ``model.json["figure_models"]``
    (version, skeleton, fps, labels, per-unit info, notes, fallback); ``arrays`` the npz
    group ``figure_models`` (per unit ``u{i}_transmat``, ``_startprob``, ``_means``,
    ``_covars``, ``_resid_covars`` (instance variation per state, see below), ``_occupancy``, ``_mean_angles`` (N_MEAN, J*3), ``_mean_root``
    (N_MEAN, 3); global ``active`` (2 J 3,) bool, ``angle_min``/``angle_max``/``centre``
    (J, 3) degrees, ``home_root`` (3,)).
    """
    from threadpoolctl import threadpool_limits

    GaussianHMM = _fast_full_hmm_class()

    if n_states < 1:
        raise ParameterError(f"n_states must be >= 1, got {n_states}")
    notes: list[str] = []
    skel: Skeleton | None = None
    fps = None
    pieces = []  # (piece, angles (F, D) unwrapped, root (F, 3))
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
    d = skel.n_joints * 3
    allang = np.concatenate([a for _, a, _, _ in pieces])
    centre = _circ_mean_deg(allang, axis=0)

    feats_all, bars = [], {lab: [] for lab in labels}
    unknown: dict[str, int] = {}
    for p, ang, root, start_s in pieces:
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
    fa = np.concatenate(feats_all)
    active = fa.std(axis=0) > 1e-6
    if not active.any():
        raise ModelError(corpus.dir, "figure models: the motion never moves")
    wrapped = centre + (allang - centre + 180.0) % 360.0 - 180.0
    angle_min = wrapped.min(axis=0).reshape(-1, 3)
    angle_max = wrapped.max(axis=0).reshape(-1, 3)
    # the root's orientation carries the dancer's heading, which accumulates over a dance
    # (a waltz turns): no range for it
    angle_min[0] = centre[:3] - 180.0
    angle_max[0] = centre[:3] + 180.0
    home_root = np.concatenate([r for _, _, r, _ in pieces]).mean(axis=0)

    grid = np.linspace(0.0, 1.0, N_MEAN)
    meta_units: dict[str, Any] = {}
    arrays: dict[str, np.ndarray] = {}
    trained: list[str] = []
    # a unit danced in several meters (a figure used in 3/4 and 4/4) gets one model per
    # meter, keyed "LABEL@METER"; the plain label falls back to its most frequent meter
    keys: list[tuple[str, str, list]] = []  # (model key, unit label, bars)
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
    total = len(keys)
    with threadpool_limits(1), _quiet_hmmlearn():
        for done, (key, lab, inst) in enumerate(keys, start=1):
            if not inst:
                notes.append(f"unit {lab}: no training bars with motion")
                if progress is not None:
                    progress(done, total, lab)
                continue
            lens = np.array([b[3] for b in inst])
            med = float(np.median(lens))
            p_u = int(max(1, min(n_states, med // 4)))
            x = np.concatenate([f[:, active] for f, *_ in inst])
            # mean trajectories on the phase grid
            ma, mr = [], []
            for _, a, r, _n, _m, ph in inst:
                ma.append(np.stack([np.interp(grid, ph, a[:, j]) for j in range(d)], axis=1))
                rr = r  # already x/z relative to the bar start, in its heading frame
                mr.append(np.stack([np.interp(grid, ph, rr[:, j]) for j in range(3)], axis=1))
            mean_angles = np.mean(ma, axis=0)
            mean_root = np.mean(mr, axis=0)
            # left-to-right HMM, uniform-segmentation initialisation
            h = GaussianHMM(
                n_components=p_u,
                covariance_type="full",
                n_iter=n_iter,
                tol=1e-3 * float(lens.sum()),  # 0.001 nats per frame
                min_covar=1e-4,
                init_params="",
                params="tmc",
                random_state=seed,
            )
            seg = [np.minimum((np.arange(n) * p_u) // n, p_u - 1) for n in lens]
            s = np.concatenate(seg)
            means = np.stack([x[s == i].mean(axis=0) for i in range(p_u)])
            var = x.var(axis=0).mean()
            covs = []
            for i in range(p_u):
                xi = x[s == i]
                c = np.cov(xi, rowvar=False) if xi.shape[0] > 1 else np.eye(x.shape[1]) * var
                covs.append(_floor_cov(np.atleast_2d(c), max(reg, 1e-2)))
            h.startprob_ = np.eye(p_u)[0]
            h.transmat_ = _init_transmat(p_u, med)
            h.means_ = means
            h.covars_ = np.array(covs)
            try:
                h.fit(x, lengths=lens)
            except (ValueError, np.linalg.LinAlgError) as e:
                notes.append(f"unit {key}: EM failed ({e}); kept the initial segmentation model")
            a = np.asarray(h.transmat_, float)
            mask = np.eye(p_u, dtype=bool) | np.eye(p_u, k=1, dtype=bool)
            if np.any(a[~mask] != 0.0):
                raise ModelError(corpus.dir, f"figure model {key}: left-to-right structure lost")
            covs = np.array([_floor_cov(c, reg) for c in np.asarray(h.covars_)])
            try:
                post = h.predict_proba(x, lengths=lens)
                occ = post.sum(axis=0) / len(inst)
                ll = float(h.score(x, lengths=lens) / x.shape[0])
            except (ValueError, np.linalg.LinAlgError):
                post = np.repeat(np.eye(p_u), 1, axis=0)[s]
                occ = np.full(p_u, med / p_u)
                ll = float("nan")
            # instance variation per state: residuals of the features from the unit's mean
            # feature trajectory at the same phase, weighted by the state posteriors
            fbar = np.mean(
                [
                    np.stack(
                        [np.interp(grid, np.arange(n) / n, f[:, k]) for k in range(x.shape[1])], 1
                    )
                    for f, n in ((b[0][:, active], b[3]) for b in inst)
                ],
                axis=0,
            )
            res = np.concatenate(
                [
                    f[:, active]
                    - np.stack(
                        [np.interp(np.arange(n) / n, grid, fbar[:, k]) for k in range(x.shape[1])],
                        1,
                    )
                    for f, n in ((b[0], b[3]) for b in inst)
                ]
            )
            rcov = []
            for st in range(p_u):
                w = post[:, st]
                if w.sum() < 2:
                    rcov.append(covs[st])
                    continue
                c = (res * w[:, None]).T @ res / w.sum()
                rcov.append(_floor_cov(c, reg))
            i = len(trained)
            g = f"u{i}_"
            arrays[g + "transmat"] = a
            arrays[g + "startprob"] = np.asarray(h.startprob_, float)
            arrays[g + "means"] = np.asarray(h.means_, float)
            arrays[g + "covars"] = covs
            arrays[g + "resid_covars"] = np.array(rcov)
            arrays[g + "occupancy"] = occ
            arrays[g + "mean_angles"] = mean_angles
            arrays[g + "mean_root"] = mean_root
            meta_units[key] = {
                "index": i,
                "unit": lab,
                "n_bars": len(inst),
                "n_frames_median": med,
                "n_states": p_u,
                "train_loglik_per_frame": round(ll, 4) if np.isfinite(ll) else None,
            }
            trained.append(key)
            if progress is not None:
                progress(done, total, lab)
    if not trained:
        raise ModelError(corpus.dir, "figure models: no bar of any label has motion")
    counts = {lab: meta_units[lab]["n_bars"] for lab in trained}
    most = max(trained, key=lambda k: counts[k])
    fallback = dict(meter_fallback)
    for lab in labels:
        if lab in meta_units or lab in fallback:
            continue
        base = lab.split("#", 1)[0]
        same = [t for t in trained if t.split("#", 1)[0] == base]
        fallback[lab] = same[0] if same else most
    arrays["active"] = active
    arrays["angle_min"] = angle_min
    arrays["angle_max"] = angle_max
    arrays["centre"] = centre.reshape(-1, 3)
    arrays["home_root"] = home_root
    meta = {
        "version": SECTION_VERSION,
        "kind": "left-to-right GaussianHMM per bar unit, full covariances",
        "features": "[d1, d2] of joint angles (eq. 4-6), degrees/frame at fps; wrap rule",
        "rule": "wrap",
        "root_heading": True,
        "beat_phase": bool(beat_phase),
        "skeleton": skel.to_dict(),
        "fps": float(fps),
        "n_states": int(n_states),
        "n_mean": N_MEAN,
        "labels": trained,
        "units": meta_units,
        "fallback": fallback,
        "n_active_dims": int(active.sum()),
        "notes": notes,
    }
    return meta, arrays
