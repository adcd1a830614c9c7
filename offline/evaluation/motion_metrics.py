"""Motion-quality metrics for generated and real dance (issue 5, item 6).

All metrics take FK joint positions (F, J, 3) in skeleton units with y up (kinematics
glossary) at ``fps`` frames per second, frame k at time ``start_s + k / fps``.

- **Beat Alignment Score** (AIST++ / FACT definition): kinematic beats are the local
  minima of the mean joint speed (mean over joints of ``|p[k+1] - p[k]| * fps``, smoothed
  with a Gaussian of ``smooth_s`` = 5/60 s, as the AIST++ code smooths 5 frames at 60 fps);
  ``BAS = mean over kinematic beats of exp(-d^2 / (2 sigma^2))`` with d the distance (s) to
  the nearest music beat. ``sigma_s = 0.05`` s by default (AIST++'s 3 frames at 60 fps).
- **Foot-skating ratio**: of the frames where a foot point is in contact with the floor
  (height within ``contact_m`` = 5 cm of the floor, the take's 1st-percentile foot height),
  the fraction where it moves horizontally faster than ``skate_mps`` = 0.2 m/s. Foot
  points are the joints named ``*toe*`` and ``*foot*`` (case-insensitive).
- **Boundary discontinuity**: per frame the pose change ``max_j |p[k] - p[k-1]|`` (units per
  frame) and the velocity jump ``max_j |v[k] - v[k-1]|`` with ``v[k] = p[k+1] - p[k]``;
  their maxima at bar-start frames are compared with their 99th percentile within bars.
- **Log-likelihood** under H^d: mean per-frame log-likelihood of each bar's motion
  features under its unit's HMM (:meth:`FigureModels.log_likelihood`), overall and per
  figure label (``loglik_by_figure``).
- **Angle range**: fraction of angle values outside the per-joint range seen in training
  (after 360° wrapping to the training branch) and the largest excess (degrees).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from learn2dance.offline.corpus.format import split_unit_label
from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.figure_models import FigureModels
from learn2dance.realtime.motion.kinematics import Skeleton

UNIT_TO_M = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}


def mean_joint_speed(positions: np.ndarray, fps: float, *, smooth_s: float = 5 / 60) -> np.ndarray:
    """Mean over joints of the joint speed (units/s), (F-1,), Gaussian-smoothed."""
    from scipy.ndimage import gaussian_filter1d

    p = np.asarray(positions, float)
    if p.ndim != 3 or p.shape[0] < 3:
        raise ParameterError(f"positions must be (F >= 3, J, 3), got {p.shape}")
    v = np.linalg.norm(np.diff(p, axis=0), axis=2).mean(axis=1) * fps
    if smooth_s > 0:
        v = gaussian_filter1d(v, smooth_s * fps, mode="nearest")
    return v


def kinematic_beats(
    positions: np.ndarray, fps: float, *, start_s: float = 0.0, smooth_s: float = 5 / 60
) -> np.ndarray:
    """Times (s) of the local minima of the mean joint speed (strict minima, plateaus once)."""
    from scipy.signal import argrelextrema

    v = mean_joint_speed(positions, fps, smooth_s=smooth_s)
    idx = argrelextrema(v, np.less)[0]
    # speed sample k is between frames k and k+1
    return start_s + (idx + 0.5) / fps


def beat_alignment_score(
    kin_beats: np.ndarray, music_beats: np.ndarray, *, sigma_s: float = 0.05
) -> float:
    """Mean over kinematic beats of exp(-d^2 / (2 sigma^2)), d = distance to nearest music beat."""
    kb = np.asarray(kin_beats, float)
    mb = np.sort(np.asarray(music_beats, float))
    if kb.size == 0 or mb.size == 0:
        return float("nan")
    d = np.min(np.abs(kb[:, None] - mb[None, :]), axis=1)
    return float(np.mean(np.exp(-(d**2) / (2 * sigma_s**2))))


def foot_points(skeleton: Skeleton) -> list[int]:
    """Indices of joints named like toes or feet."""
    idx = [i for i, n in enumerate(skeleton.names) if "toe" in n.lower()]
    idx += [i for i, n in enumerate(skeleton.names) if "foot" in n.lower()]
    return sorted(set(idx))


def foot_skating_ratio(
    positions: np.ndarray,
    fps: float,
    skeleton: Skeleton,
    *,
    contact_m: float = 0.05,
    skate_mps: float = 0.2,
) -> float:
    """Fraction of foot-contact frames with horizontal foot speed above ``skate_mps``."""
    scale = UNIT_TO_M.get(skeleton.units, 0.01)
    feet = foot_points(skeleton)
    if not feet:
        return float("nan")
    p = np.asarray(positions, float)[:, feet] * scale  # metres
    floor = np.percentile(p[:, :, 1].min(axis=1), 1)
    h = p[1:, :, 1] - floor
    sp = np.linalg.norm(np.diff(p[:, :, [0, 2]], axis=0), axis=2) * fps
    contact = h < contact_m
    n = int(contact.sum())
    return float(np.sum(contact & (sp > skate_mps)) / n) if n else float("nan")


def frame_changes(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame k >= 1: pose change ``max_j |p[k] - p[k-1]|`` (F-1,) and velocity jump
    ``max_j |(p[k+1] - p[k]) - (p[k] - p[k-1])|`` (F-2,) for k = 1..F-2 (units/frame)."""
    p = np.asarray(positions, float)
    v = np.diff(p, axis=0)
    change = np.linalg.norm(v, axis=2).max(axis=1)
    jump = np.linalg.norm(np.diff(v, axis=0), axis=2).max(axis=1)
    return change, jump


def boundary_discontinuity(positions: np.ndarray, bar_start_frames: np.ndarray) -> dict:
    """Largest pose change and velocity jump at bar starts vs within bars (units/frame).

    ``bar_start_frames`` are the frame indices where a bar begins (the first bar's start
    is ignored). Frame k's change is ``p[k] - p[k-1]``; its velocity jump is centred on k.
    """
    change, jump = frame_changes(positions)
    b = np.asarray(bar_start_frames, int)
    b = b[(b >= 2) & (b < len(change))]
    at_c = change[b - 1]  # change index k-1 is p[k] - p[k-1]
    at_j = jump[np.clip(b - 1, 0, len(jump) - 1)]
    mask = np.ones(len(change), bool)
    mask[b - 1] = False
    jmask = np.ones(len(jump), bool)
    jmask[np.clip(b - 1, 0, len(jump) - 1)] = False
    return {
        "boundary_change_max": float(at_c.max()) if b.size else float("nan"),
        "within_change_p99": float(np.percentile(change[mask], 99)),
        "boundary_jump_max": float(at_j.max()) if b.size else float("nan"),
        "within_jump_p99": float(np.percentile(jump[jmask], 99)),
        "n_boundaries": int(b.size),
    }


def angle_range_violation(models: FigureModels, angles: np.ndarray) -> dict:
    """Fraction of angle values outside the training range and the largest excess (deg)."""
    a = models.wrap_to_range(np.asarray(angles, float))
    lo, hi = models.angle_min, models.angle_max
    exc = np.maximum(lo - a, 0.0) + np.maximum(a - hi, 0.0)
    return {
        "outside_fraction": float(np.mean(exc > 1e-6)),
        "max_excess_deg": float(exc.max()) if exc.size else 0.0,
    }


@dataclass
class MotionClip:
    """A motion to evaluate: angles (F, J, 3) degrees, root (F, 3), frame k at
    ``start_s + k / fps``, with bar start times (s) and the bar-unit label of every bar."""

    root_pos: np.ndarray
    angles: np.ndarray
    fps: float
    start_s: float
    bar_times: np.ndarray  # (T + 1,)
    units: list[str]


def bar_frame_ranges(clip: MotionClip) -> list[tuple[int, int, str]]:
    """(first frame, end frame exclusive, unit) of each bar inside the clip."""
    n = clip.angles.shape[0]
    out = []
    for i, u in enumerate(clip.units):
        k0 = int(np.ceil((clip.bar_times[i] - clip.start_s) * clip.fps - 1e-9))
        k1 = int(np.ceil((clip.bar_times[i + 1] - clip.start_s) * clip.fps - 1e-9))
        if k0 >= 1 and k1 <= n - 1 and k1 - k0 >= 3:
            out.append((k0, k1, u))
    return out


def evaluate_clip(
    models: FigureModels,
    clip: MotionClip,
    music_beats: np.ndarray,
    *,
    sigma_s: float = 0.05,
) -> dict:
    """All metrics for one clip (positions by FK with the models' skeleton)."""
    from learn2dance.realtime.motion.kinematics import forward_kinematics

    sk = models.skeleton
    pos, _ = forward_kinematics(sk, clip.root_pos, clip.angles)
    kb = kinematic_beats(pos, clip.fps, start_s=clip.start_s)
    t_end = clip.start_s + (clip.angles.shape[0] - 1) / clip.fps
    mb = np.asarray(music_beats, float)
    mb = mb[(mb >= clip.start_s - 1.0) & (mb <= t_end + 1.0)]
    change, jump = frame_changes(pos)
    bars = bar_frame_ranges(clip)
    starts = np.array([k0 for k0, _, _ in bars], int)
    bd = boundary_discontinuity(pos, starts)
    # log-likelihood per bar at the model fps (resample the clip's angles if needed)
    ang = clip.angles
    if abs(clip.fps - models.fps) > 1e-6:
        t = np.arange(ang.shape[0]) / clip.fps
        tn = np.arange(int(t[-1] * models.fps) + 1) / models.fps
        flat = np.unwrap(ang.reshape(ang.shape[0], -1), period=360.0, axis=0)
        ang = np.stack([np.interp(tn, t, flat[:, d]) for d in range(flat.shape[1])], 1)
        ang = ang.reshape(len(tn), -1, 3)
        scale = models.fps / clip.fps
    else:
        scale = 1.0
    feats = models.features(ang)
    ll = []
    by_figure: dict[str, list[float]] = {}
    for k0, k1, u in bars:
        a0, a1 = round(k0 * scale), round(k1 * scale)
        if a1 - a0 >= 2 and u in models.units:
            ll.append(models.log_likelihood(u, feats[a0:a1]))
            by_figure.setdefault(split_unit_label(u)[0], []).append(ll[-1])
    return {
        "frames": int(clip.angles.shape[0]),
        "fps": float(clip.fps),
        "n_kinematic_beats": int(kb.size),
        "bas": beat_alignment_score(kb, mb, sigma_s=sigma_s),
        "bas_sigma_0.1": beat_alignment_score(kb, mb, sigma_s=0.1),
        "foot_skating": foot_skating_ratio(pos, clip.fps, sk),
        **bd,
        "change_p99": float(np.percentile(change, 99)),
        "jump_p99": float(np.percentile(jump, 99)),
        "loglik_per_frame": float(np.mean(ll)) if ll else float("nan"),
        "loglik_bars": len(ll),
        # per figure label (all bars of a multi-bar figure): [sum of per-frame LL, bars]
        "loglik_by_figure": {f: [float(np.sum(v)), len(v)] for f, v in sorted(by_figure.items())},
        **{f"angle_{k}": v for k, v in angle_range_violation(models, clip.angles).items()},
    }
