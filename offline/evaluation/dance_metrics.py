"""The field's motion-quality metrics, generated against real dance, in numpy.

Per clip (joint positions in skeleton units, y up, the floor at y = 0):

- **BAS** (Bailando's definition, ``utils/beat_align_score.py``): kinematic beats are the
  local minima of the mean joint speed of the 24 SMPL joints at 60 fps, smoothed with a
  Gaussian of 5 frames; ``BAS = mean over music beats of exp(-d^2 / (2 sigma^2))``, d the
  distance from the music beat to the nearest kinematic beat, ``sigma = 50 ms`` (3 frames
  at 60 fps). Averaged over music beats, a motion with very many speed minima scores high,
  so ``kin_beats_per_beat`` (kinematic beats per music beat) is reported beside it.
- **lowest foot height** (cm): per frame the height of the lowest point of both feet
  (each side's foot joint and its descendants: heel, toe); median and 90th percentile
  over the frames outside jumps (:func:`jump_frames`).
- **foot height at contact** (cm): per side, the median height of the foot's lowest point
  over the frames where the foot is planted (horizontal speed below ``plant_mps`` =
  0.2 m/s); mean of both sides. A floating dancer has planted feet in the air.
- **foot skating**: of the frames where a side's lowest foot point is within
  ``contact_m`` = 5 cm of the floor, the fraction where that foot moves horizontally
  faster than ``skate_mps`` = 0.2 m/s.
- **jerk** (m/s^3): mean over frames and joints of the norm of the third finite
  difference of the positions (at the clip's own fps).

Over sets of clips, cut into ``segment_s`` windows (:mod:`.dance_features`):

- **FID_k, FID_g** (Bailando ``utils/metrics_new.py``): both feature sets are normalised
  with the mean and standard deviation of the real features, then the Frechet distance
  between Gaussians fitted to generated and real; **Div_k, Div_g**: the mean pairwise
  Euclidean distance between the normalised feature vectors of a set.
- **real-vs-real floor**: the same FIDs between two halves of the real set (pieces
  alternately assigned), the value a perfect generator would reach with this much data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from learn2dance.offline.evaluation.dance_features import (
    FEATURE_FPS,
    resample,
    segment_features,
    smpl_joint_indices,
)
from learn2dance.offline.evaluation.motion_metrics import kinematic_beats
from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.kinematics import Skeleton

GRAVITY = 9.81


@dataclass
class DanceClip:
    """Joint positions (F, J, 3) in ``skeleton`` units at ``fps``, frame k at ``start_s + k /
    fps``, the music beats (s) it dances to, and the id of the piece it comes from."""

    positions: np.ndarray
    fps: float
    skeleton: Skeleton
    music_beats: np.ndarray
    piece: str = ""
    start_s: float = 0.0


def metres_per_unit(skel: Skeleton) -> float:
    from learn2dance.realtime.outputs.humanoid import metres_per_unit as mpu

    return mpu(skel)


def foot_sides(skel: Skeleton) -> list[list[int]]:
    """Per side (left, right), the foot joint and all its descendants (heel, toes)."""
    from learn2dance.realtime.outputs.humanoid import humanoid_map

    bone_of = {b: j for j, b in humanoid_map(skel).items()}
    sides = []
    for side in ("Left", "Right"):
        j = bone_of.get(f"{side}Foot")
        if j is None:
            raise ParameterError(f"skeleton has no {side} foot joint (HumanBodyBones {side}Foot)")
        sub = [j]
        for i in range(j + 1, skel.n_joints):
            if skel.parents[i] in sub:
                sub.append(i)
        sides.append(sub)
    return sides


# ----------------------------------------------------------------------------- per clip


def bailando_bas(kin_beats: np.ndarray, music_beats: np.ndarray, *, sigma_s: float = 0.05) -> float:
    """Mean over music beats of exp(-d^2 / (2 sigma^2)), d = distance to the nearest
    kinematic beat (Bailando's ``BA``)."""
    kb = np.asarray(kin_beats, float)
    mb = np.asarray(music_beats, float)
    if kb.size == 0 or mb.size == 0:
        return float("nan") if mb.size == 0 else 0.0
    d = np.min(np.abs(mb[:, None] - kb[None, :]), axis=1)
    return float(np.mean(np.exp(-(d**2) / (2 * sigma_s**2))))


def jump_frames(lowest_m: np.ndarray, root_y_m: np.ndarray, fps: float) -> np.ndarray:
    """Frames (bool, F) inside jumps: runs of 3 or more frames, at most 1 s long, with both
    feet more than 2 cm up and a ballistic root (a parabola fitted to its height has an
    acceleration between -2 g and -0.5 g)."""
    up = np.asarray(lowest_m) > 0.02
    out = np.zeros(up.size, bool)
    k = 0
    while k < up.size:
        if not up[k]:
            k += 1
            continue
        e = k
        while e < up.size and up[e]:
            e += 1
        n = e - k
        if 3 <= n <= fps:
            t = np.arange(n) / fps
            acc = 2 * np.polyfit(t, root_y_m[k:e], 2)[0]
            if -2 * GRAVITY <= acc <= -0.5 * GRAVITY:
                out[k:e] = True
        k = e
    return out


def clip_metrics(
    clip: DanceClip,
    *,
    sigma_s: float = 0.05,
    contact_m: float = 0.05,
    skate_mps: float = 0.2,
    plant_mps: float = 0.2,
) -> dict:
    """The per-clip metrics of the module doc for one clip."""
    sk = clip.skeleton
    scale = metres_per_unit(sk)
    p = np.asarray(clip.positions, float) * scale
    if p.ndim != 3 or p.shape[0] < 8:
        raise ParameterError(
            f"clip {clip.piece!r}: positions must be (F >= 8, J, 3), got {p.shape}"
        )
    p60 = resample(p[:, smpl_joint_indices(sk)], clip.fps, FEATURE_FPS)
    kb = kinematic_beats(p60, FEATURE_FPS, start_s=clip.start_s, smooth_s=5 / FEATURE_FPS)
    t_end = clip.start_s + (p.shape[0] - 1) / clip.fps
    mb = np.asarray(clip.music_beats, float)
    mb = mb[(mb >= clip.start_s) & (mb <= t_end)]
    sides = foot_sides(sk)
    side_low = np.stack([p[:, s, 1].min(axis=1) for s in sides], axis=1)  # (F, 2)
    lowest = side_low.min(axis=1)
    jumps = jump_frames(lowest, p[:, 0, 1], clip.fps)
    ground = lowest[~jumps] if np.any(~jumps) else lowest
    skate_n = skate_hit = 0
    plant_h = []
    for i, s in enumerate(sides):
        lowest_pt = np.argmin(p[:, s, 1], axis=1)
        xz = p[np.arange(p.shape[0]), np.asarray(s)[lowest_pt]][:, [0, 2]]
        sp = np.linalg.norm(np.diff(xz, axis=0), axis=1) * clip.fps
        h = side_low[1:, i]
        contact = h < contact_m
        skate_n += int(contact.sum())
        skate_hit += int(np.sum(contact & (sp > skate_mps)))
        planted = sp < plant_mps
        if planted.any():
            plant_h.append(float(np.median(h[planted])))
    jerk = np.diff(p, n=3, axis=0) * clip.fps**3
    return {
        "frames": int(p.shape[0]),
        "bas": bailando_bas(kb, mb, sigma_s=sigma_s),
        "kin_beats_per_beat": float(kb.size / mb.size) if mb.size else float("nan"),
        "lowest_foot_median_cm": float(np.median(ground) * 100),
        "lowest_foot_p90_cm": float(np.percentile(ground, 90) * 100),
        "jump_fraction": float(jumps.mean()),
        "foot_height_contact_cm": float(np.mean(plant_h) * 100) if plant_h else float("nan"),
        "foot_skating": float(skate_hit / skate_n) if skate_n else float("nan"),
        "jerk": float(np.linalg.norm(jerk, axis=2).mean()) if jerk.shape[0] else float("nan"),
    }


# ----------------------------------------------------------------------------- over sets


def normalize(gt: np.ndarray, pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both feature sets standardised with the ground truth's mean and std (Bailando).

    Dimensions constant in the ground truth (std < 1e-8, e.g. a geometric feature that is
    never true in the real set) are left out: Bailando's ``std + 1e-10`` would turn any
    difference there into ~1e10 and the FID into ~1e20."""
    mean, std = gt.mean(axis=0), gt.std(axis=0)
    keep = std >= 1e-8
    return (
        (gt[:, keep] - mean[keep]) / (std[keep] + 1e-10),
        (pred[:, keep] - mean[keep]) / (std[keep] + 1e-10),
    )


def frechet_distance(gen: np.ndarray, gt: np.ndarray) -> float:
    """Frechet distance between Gaussians fitted to two feature sets (N, D) (Bailando's
    ``calc_fid``: scipy's matrix square root, 1e-5 on the diagonals if it is singular)."""
    import warnings

    from scipy import linalg

    if gen.shape[0] < 2 or gt.shape[0] < 2:
        return float("nan")
    mu1, mu2 = gen.mean(axis=0), gt.mean(axis=0)
    s1, s2 = np.cov(gen, rowvar=False), np.cov(gt, rowvar=False)
    with warnings.catch_warnings():  # a singular product is handled below, as Bailando does
        warnings.simplefilter("ignore", linalg.LinAlgWarning)
        covmean = linalg.sqrtm(s1.dot(s2))
    if not np.isfinite(covmean).all():
        off = np.eye(s1.shape[0]) * 1e-5
        covmean = linalg.sqrtm((s1 + off).dot(s2 + off))
    covmean = np.real(covmean)
    diff = mu1 - mu2
    return float(diff.dot(diff) + np.trace(s1) + np.trace(s2) - 2 * np.trace(covmean))


def diversity(feats: np.ndarray) -> float:
    """Mean Euclidean distance over all pairs of rows (Bailando's ``calculate_avg_distance``)."""
    from scipy.spatial.distance import pdist

    return float(pdist(feats).mean()) if feats.shape[0] >= 2 else float("nan")


def clip_features(clip: DanceClip, segment_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Kinetic and geometric features of the clip's ``segment_s`` windows."""
    sk = clip.skeleton
    p = np.asarray(clip.positions, float)[:, smpl_joint_indices(sk)] * metres_per_unit(sk)
    return segment_features(resample(p, clip.fps, FEATURE_FPS), segment_s)


def distribution_metrics(
    gen: tuple[np.ndarray, np.ndarray], real: tuple[np.ndarray, np.ndarray]
) -> dict:
    """FID_k, FID_g, Div_k, Div_g of generated vs real (kinetic, geometric) features."""
    rk, gk = normalize(real[0], gen[0])
    rg, gg = normalize(real[1], gen[1])
    return {
        "fid_k": frechet_distance(gk, rk),
        "fid_g": frechet_distance(gg, rg),
        "div_k": diversity(gk),
        "div_g": diversity(gg),
        "div_k_real": diversity(rk),
        "div_g_real": diversity(rg),
        "segments": int(gk.shape[0]),
        "segments_real": int(rk.shape[0]),
        "dims_k": int(rk.shape[1]),
        "dims_g": int(rg.shape[1]),
    }


def _stack(feats: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    return (
        np.concatenate([f[0] for f in feats]) if feats else np.zeros((0, 72)),
        np.concatenate([f[1] for f in feats]) if feats else np.zeros((0, 32)),
    )


def motion_report(
    real: list[DanceClip], generated: list[DanceClip], *, segment_s: float = 5.0
) -> dict:
    """Per-clip metrics (means over clips) of the real and generated sets, their FIDs and
    diversities, and the real-vs-real floor (pieces alternately into two halves)."""
    out: dict = {"segment_s": segment_s}
    feats = {}
    for who, clips in (("real", real), ("generated", generated)):
        rows = [clip_metrics(c) for c in clips]
        out[who] = {k: float(np.nanmean([r[k] for r in rows])) for k in rows[0]} if rows else {}
        out[who]["clips"] = len(rows)
        feats[who] = [clip_features(c, segment_s) for c in clips]
    out["distribution"] = distribution_metrics(_stack(feats["generated"]), _stack(feats["real"]))
    pieces = sorted({c.piece for c in real})
    half_a = {p for i, p in enumerate(pieces) if i % 2 == 0}
    fa = [f for c, f in zip(real, feats["real"], strict=True) if c.piece in half_a]
    fb = [f for c, f in zip(real, feats["real"], strict=True) if c.piece not in half_a]
    out["real_vs_real"] = distribution_metrics(_stack(fb), _stack(fa))
    return out
