"""Hand-built test skeletons and synthetic dance poses for the render / OSC / VMC tests.

Not collected by pytest (no ``test_`` prefix). Two naming styles on purpose:
:func:`humanoid_skeleton` uses joint-location names (``l_hip``, ``l_knee``, ``l_shoulder``
= upper arm), :func:`cgspeed_skeleton` CMU-BVH names (``LeftUpLeg``, ``LeftArm``...).
Rest pose: a T-pose, dancer facing +z, left = +x, centimetres.
"""

from __future__ import annotations

import numpy as np

from learn2dance.realtime.motion.kinematics import Skeleton


def _skel(spec: list[tuple[str, str | None, tuple[float, float, float]]], ends: dict) -> Skeleton:
    names = [n for n, _, _ in spec]
    parents = [names.index(p) if p else -1 for _, p, _ in spec]
    offsets = np.array([o for _, _, o in spec], float)
    end_sites = {names.index(k): np.array(v, float) for k, v in ends.items()}
    return Skeleton(names, parents, offsets, ["ZXY"] * len(names), "cm", end_sites)


def humanoid_skeleton() -> Skeleton:
    """A 20-joint human, 168 cm tall, joint-location names (``l_hip`` ... ``r_toe``)."""
    spec: list[tuple[str, str | None, tuple[float, float, float]]] = [
        ("pelvis", None, (0, 0, 0)),
        ("spine", "pelvis", (0, 10, -1)),
        ("chest", "spine", (0, 16, 0)),
        ("neck", "chest", (0, 21, -1)),
        ("head", "neck", (0, 8, 1)),
    ]
    for s, sx in (("l", 1.0), ("r", -1.0)):
        spec += [
            (f"{s}_collar", "chest", (sx * 3, 17, -1)),
            (f"{s}_shoulder", f"{s}_collar", (sx * 15, -1, 0)),
            (f"{s}_elbow", f"{s}_shoulder", (sx * 28, 0, 0)),
            (f"{s}_wrist", f"{s}_elbow", (sx * 25, 0, 0)),
        ]
    for s, sx in (("l", 1.0), ("r", -1.0)):
        spec += [
            (f"{s}_hip", "pelvis", (sx * 9, -5, 0)),
            (f"{s}_knee", f"{s}_hip", (0, -43, 1)),
            (f"{s}_ankle", f"{s}_knee", (0, -41, -2)),
        ]
    ends = {"head": (0, 19, 1), "l_wrist": (9, 0, 0), "r_wrist": (-9, 0, 0)}
    ends |= {"l_ankle": (0, -7, 14), "r_ankle": (0, -7, 14)}
    return _skel(spec, ends)


def cgspeed_skeleton() -> Skeleton:
    """A CMU-BVH-named human (Hips, LHipJoint, LeftUpLeg, LowerBack, Spine, Spine1, ...)."""
    spec: list[tuple[str, str | None, tuple[float, float, float]]] = [
        ("Hips", None, (0, 0, 0)),
        ("LowerBack", "Hips", (0, 9, 0)),
        ("Spine", "LowerBack", (0, 9, 0)),
        ("Spine1", "Spine", (0, 9, 0)),
        ("Neck", "Spine1", (0, 16, 0)),
        ("Neck1", "Neck", (0, 4, 0)),
        ("Head", "Neck1", (0, 5, 0)),
    ]
    for s, sx in (("Left", 1.0), ("Right", -1.0)):
        spec += [
            (f"{s}Shoulder", "Spine1", (sx * 3, 14, 0)),
            (f"{s}Arm", f"{s}Shoulder", (sx * 16, 0, 0)),
            (f"{s}ForeArm", f"{s}Arm", (sx * 28, 0, 0)),
            (f"{s}Hand", f"{s}ForeArm", (sx * 25, 0, 0)),
        ]
    for s, sx in (("L", 1.0), ("R", -1.0)):
        side = "Left" if s == "L" else "Right"
        spec += [
            (f"{s}HipJoint", "Hips", (sx * 9, -5, 0)),
            (f"{side}UpLeg", f"{s}HipJoint", (0, 0, 0)),
            (f"{side}Leg", f"{side}UpLeg", (0, -43, 0)),
            (f"{side}Foot", f"{side}Leg", (0, -42, 0)),
            (f"{side}ToeBase", f"{side}Foot", (0, -6, 12)),
        ]
    ends = {"Head": (0, 18, 0), "LeftToeBase": (0, 0, 5), "RightToeBase": (0, 0, 5)}
    return _skel(spec, ends)


def dance_pose(skel: Skeleton, phase: float) -> tuple[np.ndarray, np.ndarray]:
    """A deterministic dance-like pose at ``phase`` (cycles, 1 = one step cycle).

    Returns (root_pos (3,) cm, angles (J, 3) degrees in each joint's ZXY order): arms lift
    and swing, knees bend alternately, the hips sway and the body turns. Works on any
    skeleton whose joint names contain the usual keywords.
    """
    a = np.zeros((skel.n_joints, 3))
    w = 2 * np.pi * phase
    for j, n in enumerate(skel.names):
        low = n.lower()
        side = (
            1.0 if (low.startswith(("l_", "left", "l")) and not low.startswith("lower")) else -1.0
        )
        if (
            any(k in low for k in ("shoulder", "shldr"))
            and "collar" not in low
            or low.endswith("arm")
            and "fore" not in low
        ):
            # Z about the forward axis lowers the T-pose arm; X swings it forward
            a[j] = [side * (-55 + 35 * np.sin(w + side)), -30 * np.sin(w), 0.0]
        elif any(k in low for k in ("elbow", "forearm")):
            a[j] = [0.0, 0.0, side * (40 + 30 * np.sin(w * 2))]
        elif low.endswith("hip") or "upleg" in low or "thigh" in low:
            a[j] = [side * 4.0, -25 * max(np.sin(w + (side > 0) * np.pi), 0.0) - 5, 0.0]
        elif "knee" in low or low.endswith("leg") and "up" not in low or "shin" in low:
            a[j] = [0.0, 40 * max(np.sin(w + (side > 0) * np.pi), 0.0) + 5, 0.0]
        elif "spine" in low or "chest" in low or "abdomen" in low:
            a[j] = [6 * np.sin(w), 3.0, 8 * np.sin(w)]
        elif "head" in low:
            a[j] = [0.0, 5.0, -10 * np.sin(w)]
    a[0] = [8 * np.sin(w), 0.0, 30 * phase]
    root = np.array([10 * np.sin(w), 94 - 3 * abs(np.sin(w)), 6 * phase])
    return root, a


def ballroom_like_skeleton() -> Skeleton:
    """The 28-joint naming of the ballroom skeleton (offline/corpus/ballroom_skeleton.py): arms
    hang straight down at rest and leave from the neck, the head joint is the head's
    centre with lateral head points, feet have heel and toe points."""
    spec: list[tuple[str, str | None, tuple[float, float, float]]] = [("pelvis", None, (0, 0, 0))]
    for s, sx in (("r", -1.0), ("l", 1.0)):
        spec += [
            (f"{s}_hip", "pelvis", (sx * 10, 0, 0)),
            (f"{s}_knee", f"{s}_hip", (0, -42, 0)),
            (f"{s}_ankle", f"{s}_knee", (0, -41, 0)),
            (f"{s}_foot", f"{s}_ankle", (0, -6, 4)),
            (f"{s}_heel", f"{s}_foot", (0, 0, -8)),
            (f"{s}_toe", f"{s}_foot", (0, 0, 11)),
        ]
    spec += [
        ("spine", "pelvis", (0, 17, 0)),
        ("neck", "spine", (0, 30, 3)),
        ("head", "neck", (0, 16, 0)),
        ("head_r", "head", (-5, 0, 0)),
        ("head_l", "head", (5, 0, 0)),
    ]
    for s, sx in (("r", -1.0), ("l", 1.0)):
        spec += [
            (f"{s}_shoulder", "neck", (sx * 16, -2, 0)),
            (f"{s}_elbow", f"{s}_shoulder", (0, -28, 0)),
            (f"{s}_wrist", f"{s}_elbow", (0, -25, 0)),
            (f"{s}_hand", f"{s}_wrist", (0, -7, 0)),
            (f"{s}_hand_dir", f"{s}_hand", (0, -4, 2)),
        ]
    return _skel(spec, {})
