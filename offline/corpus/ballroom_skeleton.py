"""A joint hierarchy for the 23-point ballroom skeletons, and joint angles from positions.

The ballroom skeletons (``../shared/data/ballroom/skeletons``, see ``docs/ballroom.md``)
are 23 points per frame, y up, centimetres, with no names and no hierarchy. This module

1. names the points and adds 5 *virtual* joints at the middle of point pairs
   (pelvis = mid(7, 16), neck = mid(3, 12), head = mid(0, 1), and a foot centre per foot),
   giving :data:`JOINTS` (28 joints, root = pelvis) whose bones follow the dataset's own
   viewer (``DATA.md``);
2. builds a :class:`~learn2dance.realtime.motion.kinematics.Skeleton` whose rest pose stands
   upright, facing **+z** with its left side at **+x** (module glossary of
   :mod:`~learn2dance.realtime.motion.kinematics`), bone lengths = medians over the given motion;
3. derives per-frame joint rotations from the bone directions (:func:`positions_to_angles`)
   so that forward kinematics of the angles reproduces the positions up to the dataset's
   bone-length jitter (the points are not a rigid skeleton: bone lengths vary with a
   standard deviation of 1-5 cm within one piece).

Rotation derivation
-------------------
Two kinds of joints:

- **frame joints** (pelvis, neck, head, both foot centres) have two non-parallel
  direction cues from the data (for the pelvis: right hip -> left hip, and pelvis ->
  spine). Their global rotation is the orthonormal frame built from these two vectors
  (Gram-Schmidt, the first one kept exactly), mapped from the cue directions of the rest
  pose. The rest offsets of their children are the medians of the children's positions
  expressed in that frame, so FK of those children is exact up to non-rigidity.
- **swing joints** (everything else with one child) get the *smallest* rotation, relative
  to their parent's frame, that turns the rest bone direction into the observed one
  (:func:`~learn2dance.realtime.motion.kinematics.rotation_between`). **Twist choice:** the twist
  about a swing bone is zero relative to the parent (the points give no twist cue for a
  chain bone such as the upper arm: one point per joint). So a forearm's roll is carried
  by its parent's frame, never invented.
- leaf joints get the identity rotation.

Left / right are not labelled in the data. The hip, shoulder, arm and leg points with
indices 3-11 lie on the dancer's right and 12-20 on the left, when "left" is
``up x forward`` with forward = heel -> toe (checked on every frame of W_4, C_2 and R_3;
``tests/test_ballroom_skeleton.py`` checks it on the data when present). Points 10 / 19
are the heels (nearer the ankle) and 11 / 20 the toes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.kinematics import (
    Skeleton,
    forward_kinematics,
    matrix_to_euler,
    matrix_to_quat,
    quat_to_matrix,
    rotation_between,
)

#: number of points per frame in the ballroom skeleton files
N_POINTS = 23
#: Euler order of every joint (BVH-style, see the kinematics glossary)
ORDER = "ZXY"


@dataclass(frozen=True)
class JointDef:
    """One joint of the hierarchy: ``source`` is a point index or a pair (virtual mid)."""

    name: str
    parent: str | None
    source: int | tuple[int, int]


#: the 28 joints (23 points + 5 virtual mids), parents before children
JOINTS: list[JointDef] = [
    JointDef("pelvis", None, (7, 16)),
    JointDef("r_hip", "pelvis", 7),
    JointDef("r_knee", "r_hip", 8),
    JointDef("r_ankle", "r_knee", 9),
    JointDef("r_foot", "r_ankle", (10, 11)),
    JointDef("r_heel", "r_foot", 10),
    JointDef("r_toe", "r_foot", 11),
    JointDef("l_hip", "pelvis", 16),
    JointDef("l_knee", "l_hip", 17),
    JointDef("l_ankle", "l_knee", 18),
    JointDef("l_foot", "l_ankle", (19, 20)),
    JointDef("l_heel", "l_foot", 19),
    JointDef("l_toe", "l_foot", 20),
    JointDef("spine", "pelvis", 2),
    JointDef("neck", "spine", (3, 12)),
    JointDef("head", "neck", (0, 1)),
    JointDef("head_r", "head", 0),
    JointDef("head_l", "head", 1),
    JointDef("r_shoulder", "neck", 3),
    JointDef("r_elbow", "r_shoulder", 4),
    JointDef("r_wrist", "r_elbow", 5),
    JointDef("r_hand", "r_wrist", 6),
    JointDef("r_hand_dir", "r_hand", 22),
    JointDef("l_shoulder", "neck", 12),
    JointDef("l_elbow", "l_shoulder", 13),
    JointDef("l_wrist", "l_elbow", 14),
    JointDef("l_hand", "l_wrist", 15),
    JointDef("l_hand_dir", "l_hand", 21),
]
NAMES: list[str] = [j.name for j in JOINTS]
_IDX = {n: i for i, n in enumerate(NAMES)}
PARENTS: list[int] = [-1 if j.parent is None else _IDX[j.parent] for j in JOINTS]
#: for each of the 23 source points, its joint index in :data:`JOINTS`
POINT_TO_JOINT: list[int] = [
    next(i for i, j in enumerate(JOINTS) if j.source == p) for p in range(N_POINTS)
]

# frame joints: (first cue (from, to), its rest direction), (second cue, its rest direction)
_FRAMES: dict[
    str, tuple[tuple[str, str], tuple[float, ...], tuple[str, str], tuple[float, ...]]
] = {
    "pelvis": (("r_hip", "l_hip"), (1, 0, 0), ("pelvis", "spine"), (0, 1, 0)),
    "neck": (("r_shoulder", "l_shoulder"), (1, 0, 0), ("neck", "head"), (0, 1, 0)),
    "head": (("head_r", "head_l"), (1, 0, 0), ("neck", "head"), (0, 1, 0)),
    "r_foot": (("r_heel", "r_toe"), (0, 0, 1), ("r_foot", "r_ankle"), (0, 1, 0)),
    "l_foot": (("l_heel", "l_toe"), (0, 0, 1), ("l_foot", "l_ankle"), (0, 1, 0)),
}
# rest direction of the bone *to* a joint whose parent is a swing joint (arms hang down,
# legs straight down); bones to children of frame joints and to frame joints themselves
# come from the data (medians in the child's / parent's frame)
_DOWN = (0.0, -1.0, 0.0)
_REST_DIR: dict[str, tuple[float, ...]] = {
    "r_knee": _DOWN,
    "r_ankle": _DOWN,
    "l_knee": _DOWN,
    "l_ankle": _DOWN,
    "r_elbow": _DOWN,
    "r_wrist": _DOWN,
    "r_hand": _DOWN,
    "r_hand_dir": _DOWN,
    "l_elbow": _DOWN,
    "l_wrist": _DOWN,
    "l_hand": _DOWN,
    "l_hand_dir": _DOWN,
}


def expand_points(points: np.ndarray) -> np.ndarray:
    """The 28 joint positions from the 23 points.

    Parameters
    ----------
    points : (T, 23, 3) positions (any units; the ballroom files are cm, y up)

    Returns
    -------
    (T, 28, 3) positions in :data:`JOINTS` order (virtual joints = mids of their pair)
    """
    p = np.asarray(points, float)
    if p.ndim != 3 or p.shape[1:] != (N_POINTS, 3):
        raise ParameterError(f"points must be (T, {N_POINTS}, 3), got {p.shape}")
    out = np.empty((p.shape[0], len(JOINTS), 3))
    for i, j in enumerate(JOINTS):
        if isinstance(j.source, tuple):
            out[:, i] = 0.5 * (p[:, j.source[0]] + p[:, j.source[1]])
        else:
            out[:, i] = p[:, j.source]
    return out


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def _frame(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Orthonormal frames (..., 3, 3) with columns (a, b_perp, a x b_perp)."""
    e1 = _unit(a)
    e2 = _unit(b - np.sum(b * e1, axis=-1, keepdims=True) * e1)
    e3 = np.cross(e1, e2)
    return np.stack([e1, e2, e3], axis=-1)


def _frame_rotations(pos: np.ndarray) -> dict[int, np.ndarray]:
    """Global rotations (T, 3, 3) of the frame joints from joint positions (T, 28, 3)."""
    out = {}
    for name, (c1, d1, c2, d2) in _FRAMES.items():
        v1 = pos[:, _IDX[c1[1]]] - pos[:, _IDX[c1[0]]]
        v2 = pos[:, _IDX[c2[1]]] - pos[:, _IDX[c2[0]]]
        rest = _frame(np.asarray(d1, float), np.asarray(d2, float))
        out[_IDX[name]] = _frame(v1, v2) @ rest.T
    return out


def build_skeleton(positions: list[np.ndarray]) -> Skeleton:
    """Rest skeleton (cm, facing +z, left +x) from one or more motions of joint positions.

    Parameters
    ----------
    positions : list of (T_i, 28, 3) arrays from :func:`expand_points`

    Bone lengths are medians over all frames. Children of frame joints and frame joints
    whose parent is a swing joint get median offsets measured in the relevant frame
    (so the rest pose keeps the dancer's own hip / shoulder / foot geometry); the other
    bones point along :data:`_REST_DIR` (straight down).
    """
    if not positions:
        raise ParameterError("build_skeleton needs at least one motion")
    pos = np.concatenate([np.asarray(p, float) for p in positions], axis=0)
    if pos.ndim != 3 or pos.shape[1:] != (len(JOINTS), 3):
        raise ParameterError(f"positions must be (T, {len(JOINTS)}, 3)")
    frames = _frame_rotations(pos)
    offsets = np.zeros((len(JOINTS), 3))
    for i in range(1, len(JOINTS)):
        p = PARENTS[i]
        bone = pos[:, i] - pos[:, p]
        length = float(np.median(np.linalg.norm(bone, axis=-1)))
        if p in frames:  # child of a frame joint: median offset in the parent's frame
            local = np.einsum("tba,tb->ta", frames[p], bone)
            offsets[i] = np.median(local, axis=0)
        elif i in frames:  # frame joint below a swing joint: its own frame at rest
            local = np.einsum("tba,tb->ta", frames[i], bone)
            offsets[i] = _unit(np.median(local, axis=0)) * length
        else:
            offsets[i] = np.asarray(_REST_DIR[NAMES[i]], float) * length
    return Skeleton(
        names=list(NAMES),
        parents=list(PARENTS),
        offsets=offsets,
        orders=[ORDER] * len(JOINTS),
        units="cm",
    )


def global_rotations(skel: Skeleton, pos: np.ndarray) -> np.ndarray:
    """Global joint rotations (T, 28, 3, 3) from joint positions (T, 28, 3).

    Frame joints from their two cues; swing joints by the smallest rotation (in the
    parent's frame) from the rest bone to the observed bone; leaves copy their parent.
    """
    pos = np.asarray(pos, float)
    t = pos.shape[0]
    frames = _frame_rotations(pos)
    glob = np.empty((t, len(JOINTS), 3, 3))
    children = {i: skel.children(i) for i in range(len(JOINTS))}
    for i in range(len(JOINTS)):
        p = PARENTS[i]
        gp = glob[:, p] if p >= 0 else np.broadcast_to(np.eye(3), (t, 3, 3))
        if i in frames:
            glob[:, i] = frames[i]
        elif children[i]:
            c = children[i][0]
            bone = pos[:, c] - pos[:, i]
            local_bone = np.einsum("tba,tb->ta", gp, bone)
            glob[:, i] = gp @ rotation_between(np.broadcast_to(skel.offsets[c], (t, 3)), local_bone)
        else:
            glob[:, i] = gp
    return glob


def local_rotations(skel: Skeleton, glob: np.ndarray) -> np.ndarray:
    """Local rotations (T, J, 3, 3) ``R_j = G_parent^T G_j`` from global ones."""
    loc = np.empty_like(glob)
    for i, p in enumerate(skel.parents):
        loc[:, i] = glob[:, i] if p < 0 else np.swapaxes(glob[:, p], -1, -2) @ glob[:, i]
    return loc


def positions_to_angles(skel: Skeleton, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Root translation (T, 3) and Euler angles (T, J, 3) in degrees from positions (T, J, 3).

    ``root_pos`` is the pelvis position minus its rest offset (which is zero), in the
    same world frame as ``pos``. Angles use each joint's order and are unwrapped over time
    (no 360-degree jumps between frames).
    """
    loc = local_rotations(skel, global_rotations(skel, pos))
    return pos[:, 0] - skel.offsets[0], matrices_to_angles(skel, loc)


def matrices_to_angles(skel: Skeleton, loc: np.ndarray) -> np.ndarray:
    """Euler angles (T, J, 3), degrees, from local matrices (T, J, 3, 3), unwrapped in time."""
    ang = np.empty(loc.shape[:2] + (3,))
    for j, order in enumerate(skel.orders):
        ang[:, j] = matrix_to_euler(loc[:, j], order)
    return np.unwrap(ang, axis=0, period=360.0)


def slerp_rotations(loc: np.ndarray, src: np.ndarray) -> np.ndarray:
    """Rotations at fractional frame indices by quaternion slerp.

    Parameters
    ----------
    loc : (N, J, 3, 3) local rotations at integer frames 0..N-1
    src : (F,) fractional source frame indices in [0, N-1]

    Returns
    -------
    (F, J, 3, 3)
    """
    q = matrix_to_quat(loc)  # (N, J, 4)
    # hemisphere continuity along time so slerp takes the short way
    for k in range(1, q.shape[0]):
        flip = np.sum(q[k] * q[k - 1], axis=-1) < 0
        q[k, flip] *= -1
    n = q.shape[0]
    s = np.clip(np.asarray(src, float), 0, n - 1)
    i0 = np.minimum(np.floor(s).astype(int), max(n - 2, 0))
    i1 = np.minimum(i0 + 1, n - 1)
    f = (s - i0)[:, None, None]
    q0, q1 = q[i0], q[i1]
    dot = np.clip(np.sum(q0 * q1, axis=-1, keepdims=True), -1.0, 1.0)
    theta = np.arccos(dot)
    sin = np.sin(theta)
    small = sin < 1e-6
    w0 = np.where(small, 1 - f, np.sin((1 - f) * theta) / np.where(small, 1, sin))
    w1 = np.where(small, f, np.sin(f * theta) / np.where(small, 1, sin))
    return quat_to_matrix(w0 * q0 + w1 * q1)


def fk_error(skel: Skeleton, root_pos: np.ndarray, angles: np.ndarray, pos: np.ndarray) -> dict:
    """FK reconstruction error of the 23 source points, in the skeleton's units.

    Returns ``{"mean": ..., "median": ..., "p95": ..., "max": ...}`` over all frames and
    points of ``|FK(angles) - pos|``.
    """
    fk, _ = forward_kinematics(skel, root_pos, angles)
    err = np.linalg.norm(fk[:, POINT_TO_JOINT] - np.asarray(pos)[:, POINT_TO_JOINT], axis=-1)
    return {
        "mean": float(err.mean()),
        "median": float(np.median(err)),
        "p95": float(np.percentile(err, 95)),
        "max": float(err.max()),
    }
