"""The avatar's body: capsules (tapered, shaded in :mod:`.renderer`) attached to joints.

:meth:`BodyModel.build` turns any skeleton into a human-looking body from its
HumanBodyBones map (:mod:`.humanoid`): the procedural skeleton, the 23-joint ballroom one
and CMU BVH skeletons all read as a human, with limbs and torso, knees and elbows, a head
with hair and a nose (so the facing reads). Radii are in metres for a 1.75 m body, scaled
by the body's height; points are in skeleton units in their joint's frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from learn2dance.realtime.motion.kinematics import Skeleton, forward_kinematics
from learn2dance.realtime.outputs.humanoid import humanoid_map, metres_per_unit, rest_positions

_SPINE = ("Spine", "Chest", "UpperChest")
_FINGERS = ("Thumb", "Index", "Middle", "Ring", "Little")

#: part -> (radius at the parent end, radius at the child end) in metres for a 1.75 m body
PART_RADII: dict[str, tuple[float, float]] = {
    "pelvis": (0.088, 0.062),
    "abdomen": (0.1, 0.096),
    "torso": (0.102, 0.11),
    "chest_top": (0.095, 0.052),
    "chest_side": (0.085, 0.058),
    "clavicle": (0.06, 0.054),
    "upper_arm": (0.05, 0.038),
    "forearm": (0.037, 0.027),
    "hand": (0.03, 0.022),
    "thigh": (0.066, 0.048),
    "shin": (0.05, 0.036),
    "foot": (0.036, 0.03),
    "toe": (0.03, 0.024),
    "neck": (0.046, 0.042),
    "generic": (0.03, 0.025),
}


@dataclass
class Style:
    """Colours (linear-ish RGB 0..1) of the dancer, the floor and the sky."""

    shirt: tuple[float, float, float] = (0.74, 0.09, 0.13)
    trousers: tuple[float, float, float] = (0.10, 0.11, 0.16)
    skin: tuple[float, float, float] = (0.93, 0.72, 0.60)
    shoes: tuple[float, float, float] = (0.05, 0.05, 0.06)
    hair: tuple[float, float, float] = (0.17, 0.10, 0.07)
    generic: tuple[float, float, float] = (0.62, 0.62, 0.68)
    floor: tuple[float, float, float] = (0.42, 0.38, 0.36)
    grid: tuple[float, float, float] = (0.62, 0.58, 0.54)
    background: tuple[float, float, float] = (0.11, 0.11, 0.15)
    accent: tuple[float, float, float] = (1.0, 0.72, 0.2)
    #: opaque HUD panels behind the text (costs ~1.3 ms / frame on llvmpipe at 720p);
    #: False draws the text with a drop shadow instead
    hud_panels: bool = False


_NO_SHADOW = ("nose", "hair", "knee", "elbow")

_PART_COLOR = {
    "pelvis": "trousers",
    "thigh": "trousers",
    "shin": "trousers",
    "abdomen": "trousers",
    "torso": "shirt",
    "chest_top": "shirt",
    "chest_side": "shirt",
    "clavicle": "shirt",
    "upper_arm": "shirt",
    "forearm": "skin",
    "knee": "trousers",
    "elbow": "skin",
    "hand": "skin",
    "neck": "skin",
    "head": "skin",
    "nose": "skin",
    "hair": "hair",
    "foot": "shoes",
    "toe": "shoes",
    "generic": "generic",
}

#: side-less HumanBodyBones name of a limb bone's parent end -> part
_LIMB_PART = {
    "Shoulder": "clavicle",
    "UpperArm": "upper_arm",
    "LowerArm": "forearm",
    "UpperLeg": "thigh",
    "LowerLeg": "shin",
    "Foot": "foot",
    "Toes": "toe",
    "Neck": "neck",
}

#: one capsule while building: (point a, point b, radius a, radius b (metres), part)
_Capsule = tuple[int, int, float, float, str]


def _side_less(b: str | None) -> str:
    if b is None:
        return ""
    for pre in ("Left", "Right"):
        if b.startswith(pre):
            return b[len(pre) :]
    return b


def _is_finger(b: str | None) -> bool:
    return b is not None and any(_side_less(b).startswith(f) for f in _FINGERS)


def _bone_part(bp: str | None, bd: str | None) -> str | None:
    """The body part of a bone whose nearest mapped bone at or above its parent end is
    ``bp`` and at or below its child end is ``bd`` (None: not drawn as its own capsule)."""
    sp, sd = _side_less(bp), _side_less(bd)
    if bp is None:
        return "generic"
    if bp == "Hips":
        if sd == "UpperLeg":
            return "pelvis"
        return "abdomen" if sd in _SPINE + ("Neck", "Head") else "generic"
    if bp in _SPINE:
        if sd in _SPINE:
            return "torso"
        if sd in ("Neck", "Head"):
            return "chest_top"
        return "chest_side" if sd in ("Shoulder", "UpperArm") else "generic"
    if sp == "Hand":
        return None if (_is_finger(bd) or bd is None) else "hand"
    if _is_finger(bp) or sp in ("Eye", "Jaw", "Head"):
        return None
    if sp == "Neck" and sd in ("Shoulder", "UpperArm"):
        return "chest_side"  # skeletons whose arms hang off the neck
    return _LIMB_PART.get(sp, "generic")


def _rest_height_m(skel: Skeleton, s: float) -> float:
    """Rest height of the skeleton (joints and end sites) in metres; 1.75 when implausible."""
    rest = rest_positions(skel)
    ends = [rest[j] + o for j, o in skel.end_sites.items()]
    allp = np.concatenate([rest] + ([np.array(ends)] if ends else []))
    h_m = float(np.ptp(allp[:, 1])) * s
    return h_m if 0.3 <= h_m <= 4.0 else 1.75


class _BodyBuilder:
    """Collects the points and capsules of one skeleton's body (see :meth:`BodyModel.build`)."""

    def __init__(self, skel: Skeleton, mapping: dict[int, str], s: float, h_m: float) -> None:
        self.skel, self.m, self.s, self.h_m = skel, mapping, s, h_m
        self.k = h_m / 1.75  # body scale relative to the reference radii
        self.unit_per_m = 1.0 / s
        self.pj: list[int] = []
        self.po: list[np.ndarray] = []
        self.point_of: dict[tuple[int, tuple[float, float, float]], int] = {}
        self.caps: list[_Capsule] = []
        self.min_len = 0.004 * h_m * self.unit_per_m
        self.hand_fingers: dict[int, list[np.ndarray]] = {}

    def point(self, j: int, off: np.ndarray | None = None) -> int:
        o = np.zeros(3) if off is None else np.asarray(off, float)
        key = (j, tuple(np.round(o, 9)))
        if key not in self.point_of:
            self.point_of[key] = len(self.pj)
            self.pj.append(j)
            self.po.append(o)
        return self.point_of[key]

    def add(
        self, a: int, b: int, part: str, ra: float | None = None, rb: float | None = None
    ) -> None:
        r0, r1 = PART_RADII.get(part, PART_RADII["generic"])
        k = self.k
        self.caps.append(
            (a, b, (ra if ra is not None else r0) * k, (rb if rb is not None else r1) * k, part)
        )

    def up(self, j: int) -> str | None:
        while j >= 0:
            if j in self.m:
                return self.m[j]
            j = self.skel.parents[j]
        return None

    def down(self, j: int) -> str | None:
        todo = [j]
        while todo:
            i = todo.pop(0)
            if i in self.m:
                return self.m[i]
            todo.extend(self.skel.children(i))
        return None

    def bones(self) -> None:
        """One capsule per bone long enough to see (fingers collected for the hands)."""
        skel = self.skel
        seg_into: dict[int, tuple[str, float]] = {}  # joint -> (part, radius) of its bone
        for j in range(1, skel.n_joints):
            p = skel.parents[j]
            if np.linalg.norm(skel.offsets[j]) < self.min_len:
                continue
            bp, bd = self.up(p), self.down(j)
            if _side_less(bp) == "Hand" and (_is_finger(bd) or bd is None):
                self.hand_fingers.setdefault(p, []).append(skel.offsets[j])
            part = _bone_part(bp, bd)
            if part is not None:
                prev = seg_into.get(p)
                if prev is not None and prev[0] == part:  # a part split in links (CMU
                    r1 = PART_RADII.get(part, PART_RADII["generic"])[1]  # lButtock): keep
                    self.add(self.point(p), self.point(j), part, r1, r1)  # tapering, no bulge
                else:
                    self.add(self.point(p), self.point(j), part)
                seg_into[j] = (part, self.caps[-1][3])

    def end_sites(self) -> set[int]:
        """Feet and toes from end sites (finger tips collected); returns the feet drawn."""
        feet_done: set[int] = set()
        for j, off in self.skel.end_sites.items():
            b = _side_less(self.up(j))
            if np.linalg.norm(off) < self.min_len:
                continue
            if b == "Hand" and j in self.m:
                self.hand_fingers.setdefault(j, []).append(np.asarray(off))
            elif b in ("Foot", "Toes"):
                self.add(self.point(j), self.point(j, off), "foot" if b == "Foot" else "toe")
                feet_done.add(j)
        return feet_done

    def hands_and_feet(self, feet_done: set[int]) -> None:
        """A hand capsule towards the fingers; a foot for a foot joint with no end site."""
        k, u = self.k, self.unit_per_m
        for j, b in self.m.items():
            sb = _side_less(b)
            if sb == "Hand":
                offs = self.hand_fingers.get(j)
                if offs:
                    tip = np.mean(offs, axis=0) * 1.35
                else:
                    d = self.skel.offsets[j]
                    d = d / max(np.linalg.norm(d), 1e-9)
                    tip = d * 0.095 * k * u
                self.add(self.point(j), self.point(j, tip), "hand")
            elif sb == "Foot" and j not in feet_done and not self.skel.children(j):
                foot = np.array([0.0, -0.06, 0.14]) * k * u
                self.add(self.point(j), self.point(j, foot), "foot")

    def joint_spheres(self) -> None:
        """Knees and elbows: a slightly larger sphere so the joint reads."""
        k = self.k
        radius_at: dict[int, float] = {}
        for a, _b, ra, _rb, _part in self.caps:
            radius_at[self.pj[a]] = max(radius_at.get(self.pj[a], 0.0), ra)
        for j, b in self.m.items():
            if _side_less(b) in ("LowerArm", "LowerLeg") and j in radius_at:
                r = radius_at[j] * 1.08 / k
                p = self.point(j)
                self.caps.append(
                    (p, self.point(j), r * k, r * k, "knee" if "Leg" in b else "elbow")
                )

    def head(self) -> None:
        """Capsule along the head's rest up axis, hair cap behind/above, nose in front."""
        skel, s, h_m = self.skel, self.s, self.h_m
        head = next((j for j, b in self.m.items() if b == "Head"), None)
        if head is None:
            return
        off = skel.offsets[head]
        upv = (
            off / np.linalg.norm(off)
            if np.linalg.norm(off) > 0 and off[1] > 0.7 * np.linalg.norm(off)
            else np.array([0.0, 1.0, 0.0])
        )
        fwd = np.array([0.0, 0.0, 1.0])
        fwd = fwd - upv * float(fwd @ upv)
        fwd /= np.linalg.norm(fwd)
        u = self.k * self.unit_per_m
        # the head joint is either at the skull base (CMU: a short neck bone) or at
        # the head's centre (position-derived skeletons: a long neck bone, or
        # lateral head points as children): c = head centre above the joint, metres
        lateral = any(
            abs(skel.offsets[c][0]) > 2 * abs(skel.offsets[c][1]) for c in skel.children(head)
        )
        centred = lateral or np.linalg.norm(off) * s > 0.11 * h_m
        c = 0.01 if centred else 0.0925
        point = self.point
        self.add(
            point(head, upv * (c - 0.0325) * u),
            point(head, upv * (c + 0.0325) * u),
            "head",
            0.09,
            0.088,
        )
        self.add(
            point(head, (upv * (c + 0.022) - fwd * 0.024) * u),
            point(head, (upv * (c + 0.047) - fwd * 0.03) * u),
            "hair",
            0.089,
            0.082,
        )
        nose = point(head, (upv * (c - 0.0075) + fwd * 0.088) * u)
        self.add(nose, nose, "nose", 0.017, 0.017)

    def drawn_height_m(self, h_m: float) -> float:
        """Rest height of the drawn body (capsule extents), for the camera's framing;
        ``h_m`` when implausible."""
        skel, caps = self.skel, self.caps
        gpos0, grot0 = forward_kinematics(skel, np.zeros((1, 3)), np.zeros((1, skel.n_joints, 3)))
        pj = self.pj
        pts0 = (gpos0[0][pj] + np.einsum("pab,pb->pa", grot0[0][pj], np.array(self.po))) * self.s
        ya = pts0[[c[0] for c in caps], 1]
        yb = pts0[[c[1] for c in caps], 1]
        ra, rb = np.array([c[2] for c in caps]), np.array([c[3] for c in caps])
        drawn_h = float(
            max((ya + ra).max(), (yb + rb).max()) - min((ya - ra).min(), (yb - rb).min())
        )
        return drawn_h if 0.3 <= drawn_h <= 4.0 else h_m


@dataclass
class BodyModel:
    """Capsules of a skeleton's body, as points attached to joints.

    Each point ``i`` is ``pos[point_joint[i]] + G[point_joint[i]] @ point_offset[i]``
    (skeleton units, joint frame). Capsule ``c`` joins points ``cap_a[c]`` and ``cap_b[c]``
    with radii ``cap_r[c]`` (metres) and colour ``cap_color[c]``; the first ``n_shadow``
    capsules cast the floor shadow.
    """

    point_joint: np.ndarray  # (P,) int
    point_offset: np.ndarray  # (P, 3)
    cap_a: np.ndarray  # (C,) int
    cap_b: np.ndarray  # (C,) int
    cap_r: np.ndarray  # (C, 2) metres
    cap_color: np.ndarray  # (C, 3)
    parts: list[str]
    n_shadow: int  # the first n_shadow capsules cast the floor shadow
    height_m: float
    scale: float  # metres per skeleton unit
    mapping: dict[int, str] = field(default_factory=dict)

    @classmethod
    def build(
        cls, skel: Skeleton, style: Style | None = None, mapping: dict[int, str] | None = None
    ) -> BodyModel:
        """Build the capsule body of ``skel`` (HumanBodyBones map from :mod:`.humanoid`)."""
        style = style or Style()
        m = humanoid_map(skel) if mapping is None else dict(mapping)
        s = metres_per_unit(skel)
        h_m = _rest_height_m(skel, s)
        bb = _BodyBuilder(skel, m, s, h_m)
        bb.bones()
        bb.hands_and_feet(bb.end_sites())
        bb.joint_spheres()
        bb.head()
        caps = bb.caps
        # shadow casters first (the shadow pass draws the first n_shadow capsules)
        caps.sort(key=lambda c: c[4] in _NO_SHADOW)
        colors = np.array([getattr(style, _PART_COLOR.get(c[4], "generic")) for c in caps], float)
        parts = [c[4] for c in caps]
        return cls(
            point_joint=np.array(bb.pj, int),
            point_offset=np.array(bb.po, float).reshape(-1, 3),
            cap_a=np.array([c[0] for c in caps], int),
            cap_b=np.array([c[1] for c in caps], int),
            cap_r=np.array([[c[2], c[3]] for c in caps], float).reshape(-1, 2),
            cap_color=colors.reshape(-1, 3),
            parts=parts,
            n_shadow=sum(p not in _NO_SHADOW for p in parts),
            height_m=bb.drawn_height_m(h_m),
            scale=s,
            mapping=m,
        )

    def points(self, gpos: np.ndarray, grot: np.ndarray) -> np.ndarray:
        """World points (P, 3) in metres from one frame's joint positions (J, 3) and
        global rotations (J, 3, 3), both in skeleton units / the skeleton's frame."""
        pj = self.point_joint
        return (gpos[pj] + np.einsum("pab,pb->pa", grot[pj], self.point_offset)) * self.scale
