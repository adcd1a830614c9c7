"""The field's dance-feature extractors (AIST++ / Bailando), in numpy from joint positions.

Both feature sets are computed as the AIST++ API (``aist_plusplus/features``) and
Bailando (``utils/features/kinetic.py``, ``manual_new.py``, ``utils.py``) compute them,
on the 24 SMPL joints in metres, y up, at 60 frames per second:

- **kinetic** (72 = 24 joints x 3): per joint, the mean over frames of the squared
  horizontal (x, z) and vertical (y) speed, each speed the norm of the mean frame velocity
  in a sliding window of +-2 frames, and the mean norm of the windowed acceleration
  (the "energy expenditure"); ``frame_time = 1/60``.
- **geometric** ("manual", 32 boolean relational features of Mueller et al., as in
  Bailando's ``manual_new.py``): per frame, e.g. "right wrist moves forward faster than
  1.8 humerus lengths / s", "right knee bent less than 110 degrees", "ankle higher than
  1.2 humerus lengths above the lowest joint"; the feature is the fraction of frames
  where it holds. The thresholds use the SMPL rest humerus length, shoulder width and
  hip width (metres), and velocities use Bailando's ``time_per_frame = 1/120`` although
  the frames are 1/60 s apart: we keep both, the features are the field's.

Our skeletons are mapped onto the SMPL joints through their Unity HumanBodyBones map
(:func:`~learn2dance.realtime.outputs.humanoid.humanoid_map`, the one VMC uses); an SMPL
joint the skeleton lacks takes the nearest mapped stand-in (``SMPL_STAND_INS``), e.g.
``chest`` -> UpperChest, else Chest, else Spine. Positions are resampled linearly to 60 fps.
"""

from __future__ import annotations

import numpy as np

from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.kinematics import Skeleton

#: the 24 SMPL joints in the order of Bailando's ``manual_new.py``
SMPL_JOINTS: tuple[str, ...] = (
    "root", "lhip", "rhip", "belly", "lknee", "rknee", "spine", "lankle", "rankle", "chest",
    "ltoes", "rtoes", "neck", "linshoulder", "rinshoulder", "head", "lshoulder", "rshoulder",
    "lelbow", "relbow", "lwrist", "rwrist", "lhand", "rhand",
)  # fmt: skip

#: SMPL joint -> HumanBodyBones names to try in order (``+child`` = the first child joint
#: of the bone before it in our skeleton: SMPL's hand joint lies beyond the wrist)
SMPL_STAND_INS: dict[str, tuple[str, ...]] = {
    "root": ("Hips",),
    "belly": ("Spine", "Hips"),
    "spine": ("Chest", "Spine", "Hips"),
    "chest": ("UpperChest", "Chest", "Spine"),
    "neck": ("Neck", "UpperChest", "Chest"),
    "head": ("Head", "Neck"),
}
for _s, _side in (("l", "Left"), ("r", "Right")):
    SMPL_STAND_INS.update(
        {
            f"{_s}hip": (f"{_side}UpperLeg",),
            f"{_s}knee": (f"{_side}LowerLeg",),
            f"{_s}ankle": (f"{_side}Foot",),
            f"{_s}toes": (f"{_side}Toes", f"{_side}Foot"),
            f"{_s}inshoulder": (f"{_side}Shoulder", "UpperChest", "Chest", "Neck"),
            f"{_s}shoulder": (f"{_side}UpperArm",),
            f"{_s}elbow": (f"{_side}LowerArm",),
            f"{_s}wrist": (f"{_side}Hand",),
            f"{_s}hand": (f"{_side}Hand+child", f"{_side}Hand"),
        }
    )

FEATURE_FPS = 60.0
#: Bailando's SMPL rest lengths (metres) used by the geometric thresholds
_L_SHOULDER = np.array([1.99113488e-01, 2.36807942e-01, -1.80702247e-02])
_L_ELBOW = np.array([4.54445392e-01, 2.21158922e-01, -4.10167128e-02])
_R_SHOULDER = np.array([-1.91692337e-01, 2.36928746e-01, -1.23055102e-02])
_L_HIP = np.array([5.64076714e-02, -3.23069185e-01, 1.09197125e-02])
_R_HIP = np.array([-6.24834076e-02, -3.31302464e-01, 1.50412619e-02])
HUMERUS = float(np.linalg.norm(_L_SHOULDER - _L_ELBOW))
SHOULDER_WIDTH = float(np.linalg.norm(_L_SHOULDER - _R_SHOULDER))
HIP_WIDTH = float(np.linalg.norm(_L_HIP - _R_HIP))
_TIME_PER_FRAME = 1 / 120.0  # Bailando's utils.py default, used as is


def smpl_joint_indices(skel: Skeleton) -> list[int]:
    """For each SMPL joint, the index of its stand-in joint in ``skel`` (see module doc).

    Raises :class:`ParameterError` naming the SMPL joint when no stand-in maps."""
    from learn2dance.realtime.outputs.humanoid import humanoid_map

    bone_of = {b: j for j, b in humanoid_map(skel).items()}
    out = []
    for name in SMPL_JOINTS:
        for cand in SMPL_STAND_INS[name]:
            if cand.endswith("+child"):
                j = bone_of.get(cand[: -len("+child")])
                kids = skel.children(j) if j is not None else []
                if kids:
                    out.append(kids[0])
                    break
            elif cand in bone_of:
                out.append(bone_of[cand])
                break
        else:
            raise ParameterError(
                f"skeleton has no joint for SMPL joint {name!r} (tried {SMPL_STAND_INS[name]})"
            )
    return out


def smpl_positions(
    positions: np.ndarray, fps: float, skel: Skeleton, metres_per_unit: float
) -> np.ndarray:
    """Joint positions (F, J, 3) in skeleton units at ``fps`` -> (F', 24, 3) SMPL joints in
    metres at 60 fps (linear interpolation in time)."""
    p = np.asarray(positions, float)
    if p.ndim != 3 or p.shape[1] != skel.n_joints or p.shape[0] < 2:
        raise ParameterError(f"positions must be (F >= 2, {skel.n_joints}, 3), got {p.shape}")
    p = p[:, smpl_joint_indices(skel)] * metres_per_unit
    return resample(p, fps, FEATURE_FPS)


def resample(p: np.ndarray, fps: float, new_fps: float) -> np.ndarray:
    """Frames (F, ...) at ``fps`` linearly resampled to ``new_fps`` (same first frame)."""
    if abs(fps - new_fps) < 1e-9:
        return p
    t = np.arange(p.shape[0]) / fps
    tn = np.arange(int(np.floor(t[-1] * new_fps + 1e-9)) + 1) / new_fps
    flat = p.reshape(p.shape[0], -1)
    out = np.empty((tn.size, flat.shape[1]))
    for d in range(flat.shape[1]):
        out[:, d] = np.interp(tn, t, flat[:, d])
    return out.reshape((tn.size,) + p.shape[1:])


def _window_mean(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Mean of rows ``x[lo[i]:hi[i] + 1]`` for each i (inclusive bounds, clipped)."""
    c = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)])
    n = (hi - lo + 1).astype(float)
    return (c[hi + 1] - c[lo]) / n.reshape((-1,) + (1,) * (x.ndim - 1))


def kinetic_features(
    p: np.ndarray, frame_time: float = 1 / FEATURE_FPS, window: int = 2
) -> np.ndarray:
    """AIST++ / Bailando kinetic features (J * 3,) of positions (T, J, 3) metres, y up."""
    p = np.asarray(p, float)
    t = p.shape[0]
    if t < 4:
        raise ParameterError(f"kinetic features need at least 4 frames, got {t}")
    i = np.arange(1, t)
    d = np.diff(p, axis=0)  # d[m] = p[m+1] - p[m]; frame i's window uses m = i+j-1
    v = _window_mean(d, np.maximum(i - window - 1, 0), np.minimum(i + window - 1, t - 2))
    v /= frame_time
    vh = np.linalg.norm(v[..., [0, 2]], axis=-1)
    vv = np.abs(v[..., 1])
    a = p[2:] - 2 * p[1:-1] + p[:-2]  # a[m - 1] = acceleration at frame m, m = 1..T-2
    lo = np.maximum(i - window, 1) - 1
    hi = np.minimum(i + window, t - 2) - 1
    acc = np.linalg.norm(_window_mean(a, lo, hi), axis=-1) / frame_time**2
    n = t - 1.0
    feats = np.stack([(vh**2).sum(0) / n, (vv**2).sum(0) / n, acc.sum(0) / n], axis=1)
    return feats.reshape(-1).astype(np.float32)


# ----------------------------------------------------------------------------- geometric


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=-1)


def _unit_along(v: np.ndarray, direction: np.ndarray) -> np.ndarray:
    # a zero direction (two stand-ins on one joint) gives NaN, and NaN > t is False
    with np.errstate(invalid="ignore", divide="ignore"):
        return _dot(v, direction) / np.linalg.norm(direction, axis=-1)


class _Frames:
    """Positions of named SMPL joints (and the manual features' specials) per frame n >= 1
    (``cur``) and at n - 1 (``prev``)."""

    def __init__(self, p: np.ndarray) -> None:
        self.p = p
        self.n = p.shape[0] - 1

    def cur(self, name: str) -> np.ndarray:
        if name == "y_unit":
            return np.broadcast_to([0.0, 1.0, 0.0], (self.n, 3))
        if name == "minus_y_unit":
            return np.broadcast_to([0.0, -1.0, 0.0], (self.n, 3))
        if name == "zero":
            return np.zeros((self.n, 3))
        if name == "y_min":
            out = np.zeros((self.n, 3))
            out[:, 1] = self.p[1:, :, 1].min(axis=1)
            return out
        return self.p[1:, SMPL_JOINTS.index(name)]

    def prev(self, name: str) -> np.ndarray:
        return self.p[:-1, SMPL_JOINTS.index(name)]

    def move(self, j1: str, j2: str, j3: str, _j4: str, thr: float) -> np.ndarray:
        vel = (self.cur(j3) - self.cur(j1)) - (self.prev(j3) - self.prev(j1))
        along = _unit_along(vel, self.cur(j2) - self.cur(j1)) / _TIME_PER_FRAME
        return along > thr

    def nmove(self, j1: str, j2: str, j3: str, j4: str, thr: float) -> np.ndarray:
        vel = (self.cur(j4) - self.cur(j1)) - (self.prev(j4) - self.prev(j1))
        normal = np.cross(self.cur(j3) - self.cur(j1), self.cur(j2) - self.cur(j1))
        return _unit_along(vel, normal) / _TIME_PER_FRAME > thr

    def plane(self, j1: str, j2: str, j3: str, j4: str, thr: float) -> np.ndarray:
        a = self.cur(j1)
        cross = np.cross(self.cur(j3) - a, self.cur(j2) - a)
        return _unit_along(self.cur(j4) - a, cross) > thr

    def nplane(self, j1: str, j2: str, j3: str, j4: str, thr: float) -> np.ndarray:
        normal = self.cur(j2) - self.cur(j1)
        return _unit_along(self.cur(j4) - self.cur(j3), normal) > thr

    def angle(self, j1: str, j2: str, k1: str, k2: str, rng: tuple[float, float]) -> np.ndarray:
        j = self.cur(j2) - self.cur(j1)
        k = self.cur(k2) - self.cur(k1)
        with np.errstate(invalid="ignore", divide="ignore"):
            c = _dot(j, k) / (np.linalg.norm(j, axis=-1) * np.linalg.norm(k, axis=-1))
            ang = np.degrees(np.arccos(c))
        return (ang > rng[0]) & (ang < rng[1])

    def fast(self, j1: str, thr: float) -> np.ndarray:
        return np.linalg.norm(self.cur(j1) - self.prev(j1), axis=-1) / _TIME_PER_FRAME > thr


def geometric_features(p: np.ndarray) -> np.ndarray:
    """Bailando's 32 geometric ("manual") features of SMPL positions (T, 24, 3) metres."""
    p = np.asarray(p, float)
    if p.ndim != 3 or p.shape[1:] != (len(SMPL_JOINTS), 3) or p.shape[0] < 2:
        raise ParameterError(f"positions must be (T >= 2, 24, 3), got {p.shape}")
    f = _Frames(p)
    hl, sw, hw = HUMERUS, SHOULDER_WIDTH, HIP_WIDTH
    rows = [
        f.nmove("neck", "rhip", "lhip", "rwrist", 1.8 * hl),
        f.nmove("neck", "lhip", "rhip", "lwrist", 1.8 * hl),
        f.nplane("chest", "neck", "neck", "rwrist", 0.2 * hl),
        f.nplane("chest", "neck", "neck", "lwrist", 0.2 * hl),
        f.move("belly", "chest", "chest", "rwrist", 1.8 * hl),
        f.move("belly", "chest", "chest", "lwrist", 1.8 * hl),
        f.angle("relbow", "rshoulder", "relbow", "rwrist", (0, 110)),
        f.angle("lelbow", "lshoulder", "lelbow", "lwrist", (0, 110)),
        f.nplane("lshoulder", "rshoulder", "lwrist", "rwrist", 2.5 * sw),
        f.move("lwrist", "rwrist", "rwrist", "lwrist", 1.4 * hl),
        f.move("rwrist", "root", "lwrist", "root", 1.4 * hl),
        f.move("lwrist", "root", "rwrist", "root", 1.4 * hl),
        f.fast("rwrist", 2.5 * hl),
        f.fast("lwrist", 2.5 * hl),
        f.plane("root", "lhip", "ltoes", "rankle", 0.38 * hl),
        f.plane("root", "rhip", "rtoes", "lankle", 0.38 * hl),
        f.nplane("zero", "y_unit", "y_min", "rankle", 1.2 * hl),
        f.nplane("zero", "y_unit", "y_min", "lankle", 1.2 * hl),
        f.nplane("lhip", "rhip", "lankle", "rankle", 2.1 * hw),
        f.angle("rknee", "rhip", "rknee", "rankle", (0, 110)),
        f.angle("lknee", "lhip", "lknee", "lankle", (0, 110)),
        f.fast("rankle", 2.5 * hl),
        f.fast("lankle", 2.5 * hl),
        f.angle("neck", "root", "rshoulder", "relbow", (25, 180)),
        f.angle("neck", "root", "lshoulder", "lelbow", (25, 180)),
        f.angle("neck", "root", "rhip", "rknee", (50, 180)),
        f.angle("neck", "root", "lhip", "lknee", (50, 180)),
        f.plane("rankle", "neck", "lankle", "root", 0.5 * hl),
        f.angle("neck", "root", "zero", "y_unit", (70, 110)),
        f.nplane("zero", "minus_y_unit", "y_min", "rwrist", -1.2 * hl),
        f.nplane("zero", "minus_y_unit", "y_min", "lwrist", -1.2 * hl),
        f.fast("root", 2.3 * hl),
    ]
    return np.stack(rows, axis=1).astype(np.float32).mean(axis=0)


def segment_features(p60: np.ndarray, segment_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Kinetic (N, 72) and geometric (N, 32) features of the non-overlapping
    ``segment_s`` windows of SMPL positions at 60 fps (each window made root-relative to
    its first frame, as Bailando does per sequence; a remainder shorter than a window is
    dropped)."""
    n = int(round(segment_s * FEATURE_FPS))
    if n < 4:
        raise ParameterError(f"segment_s must be at least 4 frames at 60 fps, got {segment_s}")
    k, g = [], []
    for s in range(0, p60.shape[0] - n + 1, n):
        w = p60[s : s + n] - p60[s, 0]
        k.append(kinetic_features(w))
        g.append(geometric_features(w))
    if not k:
        return np.zeros((0, 3 * len(SMPL_JOINTS))), np.zeros((0, 32))
    return np.stack(k), np.stack(g)
