"""Map any of our skeletons to Unity's ``HumanBodyBones`` (used by VMC out and the avatar).

The mapping is data-driven:

1. **Explicit tables** (:data:`KNOWN_TABLES`): joint name -> HumanBodyBones name, one table
   per skeleton family (CMU "scaled" BVH like ``../shared/data/cmu_salsa``, CMU/cgspeed and
   Mixamo style BVH). A new family is one more dict (:func:`register_table`). Lookups are
   case-insensitive and ignore a namespace prefix (``mixamorig:Hips`` -> ``hips``).
2. **Name heuristics** for joints no table knows: tokens such as ``thigh``/``upleg``/``hip``,
   ``shin``/``knee``/``leg``, ``elbow``/``forearm``, ``spine``/``chest``/``abdomen``, with the
   side from a ``left``/``l_``/``L``/``_l`` affix or, failing that, from the sign of the rest
   position's x (our glossary: the dancer faces +z, so the dancer's **left is +x**).
3. **Structure** fixes what names cannot say: the root is ``Hips``; the spine chain between
   the hips and the neck is numbered ``Spine``, ``Chest``, ``UpperChest`` from the bottom;
   a ``shoulder`` joint whose child is an elbow is the upper arm (not the clavicle);
   a bone name claimed twice goes to the joint nearest the root (or the higher-priority token).

:func:`humanoid_map` returns ``{joint index: HumanBodyBones name}`` for the joints that map;
the others (eyes without a table entry, ``End`` joints, extra spine links) simply do not.
"""

from __future__ import annotations

import re

import numpy as np

from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.kinematics import Skeleton, forward_kinematics

#: Unity HumanBodyBones names used by VMC (body, head and fingers), parent in Unity's humanoid
HUMAN_BONE_PARENT: dict[str, str | None] = {
    "Hips": None,
    "Spine": "Hips",
    "Chest": "Spine",
    "UpperChest": "Chest",
    "Neck": "UpperChest",
    "Head": "Neck",
    "LeftEye": "Head",
    "RightEye": "Head",
    "Jaw": "Head",
    "LeftUpperLeg": "Hips",
    "LeftLowerLeg": "LeftUpperLeg",
    "LeftFoot": "LeftLowerLeg",
    "LeftToes": "LeftFoot",
    "RightUpperLeg": "Hips",
    "RightLowerLeg": "RightUpperLeg",
    "RightFoot": "RightLowerLeg",
    "RightToes": "RightFoot",
    "LeftShoulder": "UpperChest",
    "LeftUpperArm": "LeftShoulder",
    "LeftLowerArm": "LeftUpperArm",
    "LeftHand": "LeftLowerArm",
    "RightShoulder": "UpperChest",
    "RightUpperArm": "RightShoulder",
    "RightLowerArm": "RightUpperArm",
    "RightHand": "RightLowerArm",
}
for _side in ("Left", "Right"):
    for _f in ("Thumb", "Index", "Middle", "Ring", "Little"):
        HUMAN_BONE_PARENT[f"{_side}{_f}Proximal"] = f"{_side}Hand"
        HUMAN_BONE_PARENT[f"{_side}{_f}Intermediate"] = f"{_side}{_f}Proximal"
        HUMAN_BONE_PARENT[f"{_side}{_f}Distal"] = f"{_side}{_f}Intermediate"

#: all HumanBodyBones names we may send
HUMAN_BONES: tuple[str, ...] = tuple(HUMAN_BONE_PARENT)

#: direction of each bone (towards its main child) in Unity's T-pose, in OUR frame
#: (right-handed, y up, dancer faces +z, dancer's left = +x). VRM/Unity humanoids have
#: identity local rotations in this pose, so these directions define the rest we send from.
TPOSE_DIRECTION: dict[str, tuple[float, float, float]] = {
    "Hips": (0.0, 1.0, 0.0),
    "Spine": (0.0, 1.0, 0.0),
    "Chest": (0.0, 1.0, 0.0),
    "UpperChest": (0.0, 1.0, 0.0),
    "Neck": (0.0, 1.0, 0.0),
    "Head": (0.0, 1.0, 0.0),
    "LeftUpperLeg": (0.0, -1.0, 0.0),
    "LeftLowerLeg": (0.0, -1.0, 0.0),
    "LeftFoot": (0.0, -0.4472135955, 0.894427191),  # (0, -1, 2) / sqrt(5)
    "LeftToes": (0.0, 0.0, 1.0),
    "LeftShoulder": (1.0, 0.0, 0.0),
    "LeftUpperArm": (1.0, 0.0, 0.0),
    "LeftLowerArm": (1.0, 0.0, 0.0),
    "LeftHand": (1.0, 0.0, 0.0),
}
for _k, _v in list(TPOSE_DIRECTION.items()):
    if _k.startswith("Left"):
        TPOSE_DIRECTION["Right" + _k[4:]] = (-_v[0], _v[1], _v[2])
for _side, _sx in (("Left", 1.0), ("Right", -1.0)):
    for _f in ("Thumb", "Index", "Middle", "Ring", "Little"):
        for _seg in ("Proximal", "Intermediate", "Distal"):
            TPOSE_DIRECTION[f"{_side}{_f}{_seg}"] = (_sx, 0.0, 0.0)

#: metres per skeleton unit for the units strings we know
UNIT_METRES = {"m": 1.0, "metre": 1.0, "meter": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}


def rest_positions(skel: Skeleton) -> np.ndarray:
    """Joint positions (J, 3) of the rest pose (all angles 0, root at the origin)."""
    z = np.zeros((1, skel.n_joints, 3))
    return forward_kinematics(skel, np.zeros((1, 3)), z)[0][0]


def metres_per_unit(skel: Skeleton) -> float:
    """Metres per skeleton length unit: from ``skel.units`` when known, else guessed from
    the rest height (a standing human is 1.2-2.2 m: ~1.7 -> m, ~170 -> cm, ~1700 -> mm)."""
    u = skel.units.lower().strip()
    if u in UNIT_METRES:
        return UNIT_METRES[u]
    rest = rest_positions(skel)
    pts = [rest]
    for j, o in skel.end_sites.items():
        pts.append(rest[j : j + 1] + o)
    h = float(np.ptp(np.concatenate(pts)[:, 1]))
    if h <= 0:
        return 1.0
    for scale in (1.0, 0.01, 0.001, 0.0254):
        if 0.4 <= h * scale <= 3.0:
            return scale
    return 1.7 / h


# ----------------------------------------------------------------------------- tables

_CMU_SCALED = {  # ../shared/data/cmu_salsa (hip, abdomen, chest, lCollar, lShldr, ...)
    "hip": "Hips",
    "abdomen": "Spine",
    "chest": "Chest",
    "neck": "Neck",
    "head": "Head",
    "lefteye": "LeftEye",
    "righteye": "RightEye",
    "lcollar": "LeftShoulder",
    "lshldr": "LeftUpperArm",
    "lforearm": "LeftLowerArm",
    "lhand": "LeftHand",
    "rcollar": "RightShoulder",
    "rshldr": "RightUpperArm",
    "rforearm": "RightLowerArm",
    "rhand": "RightHand",
    "lbuttock": None,
    "rbuttock": None,
    "lthigh": "LeftUpperLeg",
    "lshin": "LeftLowerLeg",
    "lfoot": "LeftFoot",
    "rthigh": "RightUpperLeg",
    "rshin": "RightLowerLeg",
    "rfoot": "RightFoot",
}
for _s, _S in (("l", "Left"), ("r", "Right")):
    for _short, _f in (
        ("thumb", "Thumb"),
        ("index", "Index"),
        ("mid", "Middle"),
        ("ring", "Ring"),
        ("pinky", "Little"),
    ):
        _CMU_SCALED[f"{_s}{_short}1"] = f"{_S}{_f}Proximal"
        _CMU_SCALED[f"{_s}{_short}2"] = f"{_S}{_f}Intermediate"

_CMU_CGSPEED = {  # CMU BVH conversions (Hips, LHipJoint, LeftUpLeg, LowerBack, Spine1, ...)
    "hips": "Hips",
    "lhipjoint": None,
    "rhipjoint": None,
    "leftupleg": "LeftUpperLeg",
    "leftleg": "LeftLowerLeg",
    "leftfoot": "LeftFoot",
    "lefttoebase": "LeftToes",
    "rightupleg": "RightUpperLeg",
    "rightleg": "RightLowerLeg",
    "rightfoot": "RightFoot",
    "righttoebase": "RightToes",
    "lowerback": "Spine",
    "spine": "Chest",
    "spine1": "UpperChest",
    "neck": "Neck",
    "neck1": None,
    "head": "Head",
    "leftshoulder": "LeftShoulder",
    "leftarm": "LeftUpperArm",
    "leftforearm": "LeftLowerArm",
    "lefthand": "LeftHand",
    "leftfingerbase": None,
    "lefthandindex1": "LeftIndexProximal",
    "lthumb": "LeftThumbProximal",
    "rightshoulder": "RightShoulder",
    "rightarm": "RightUpperArm",
    "rightforearm": "RightLowerArm",
    "righthand": "RightHand",
    "rightfingerbase": None,
    "righthandindex1": "RightIndexProximal",
    "rthumb": "RightThumbProximal",
}

_MIXAMO = {  # mixamorig:Hips, Spine, Spine1, Spine2, LeftArm, LeftUpLeg, LeftToeBase, ...
    "hips": "Hips",
    "spine": "Spine",
    "spine1": "Chest",
    "spine2": "UpperChest",
    "neck": "Neck",
    "head": "Head",
    "leftshoulder": "LeftShoulder",
    "leftarm": "LeftUpperArm",
    "leftforearm": "LeftLowerArm",
    "lefthand": "LeftHand",
    "rightshoulder": "RightShoulder",
    "rightarm": "RightUpperArm",
    "rightforearm": "RightLowerArm",
    "righthand": "RightHand",
    "leftupleg": "LeftUpperLeg",
    "leftleg": "LeftLowerLeg",
    "leftfoot": "LeftFoot",
    "lefttoebase": "LeftToes",
    "rightupleg": "RightUpperLeg",
    "rightleg": "RightLowerLeg",
    "rightfoot": "RightFoot",
    "righttoebase": "RightToes",
}

#: family name -> ({normalised joint name: HumanBodyBones name or None}, detector names)
KNOWN_TABLES: dict[str, dict[str, str | None]] = {
    "cmu_scaled": _CMU_SCALED,
    "cmu_cgspeed": _CMU_CGSPEED,
    "mixamo": _MIXAMO,
}


def register_table(
    family: str, table: dict[str, str | None], signature: tuple[str, ...] | None = None
) -> None:
    """Add (or replace) an explicit table ``{joint name: HumanBodyBones name or None}``.

    Names are matched case-insensitively without namespace prefix; ``None`` means
    "this joint deliberately maps to nothing" (it is absorbed by its neighbours).
    ``signature``: joint names of which at least one must be present for the table to be
    used (default: any skeleton covered >= 60 % by the table).
    """
    bad = [v for v in table.values() if v is not None and v not in HUMAN_BONE_PARENT]
    if bad:
        raise ParameterError(f"register_table({family!r}): unknown HumanBodyBones {bad}")
    KNOWN_TABLES[family] = {_norm(k): v for k, v in table.items()}
    if signature is not None:
        TABLE_SIGNATURES[family] = tuple(_norm(n) for n in signature)
    else:
        TABLE_SIGNATURES.pop(family, None)


def _norm(name: str) -> str:
    base = re.split(r"[:|]", name)[-1]
    return re.sub(r"[^a-z0-9]", "", base.lower())


# ----------------------------------------------------------------------------- heuristics

_SIDE_PATTERNS = (
    (re.compile(r"^(left|lft)"), "Left"),
    (re.compile(r"^(right|rgt)"), "Right"),
    (re.compile(r"(left|lft)$"), "Left"),
    (re.compile(r"(right|rgt)$"), "Right"),
)


def _side_of(raw: str) -> tuple[str | None, str]:
    """(side, remaining lower-case name) from affixes like Left/l_/L/_l/.L."""
    base = re.split(r"[:|]", raw)[-1]
    low = base.lower()
    for pat, side in _SIDE_PATTERNS:
        if pat.search(low):
            return side, _norm(pat.sub("", low))
    m = re.match(r"^([lrLR])(?:[_.\-\s]|(?=[A-Z]))", base)
    if m:
        return ("Left" if m.group(1) in "lL" else "Right"), _norm(base[1:])
    if low[:1] in ("l", "r") and any(
        re.match(pat, _norm(low[1:])) for pat, part, _p in _PART_RULES if part
    ):
        return ("Left" if low[0] == "l" else "Right"), _norm(low[1:])
    m = re.match(r"^([LR])(?=[a-z]{3})", base)
    if m:
        return ("Left" if m.group(1) == "L" else "Right"), _norm(base[1:])
    m = re.search(r"[_.\-]([lr])$", low)
    if m:
        return ("Left" if m.group(1) == "l" else "Right"), _norm(low[: m.start()])
    return None, _norm(base)


#: (regex on the side-less normalised name, part, priority); first match wins
_PART_RULES: tuple[tuple[str, str, int], ...] = (
    (r"(end|site|top|tip|nub)$", "", 0),
    (r"hipjoint|buttock|pelvisside", "", 0),
    (r"eye", "Eye", 2),
    (r"jaw|chin", "Jaw", 2),
    (r"thumb", "Thumb", 2),
    (r"index", "Index", 2),
    (r"middle|mid\d", "Middle", 2),
    (r"ring", "Ring", 2),
    (r"pinky|little", "Little", 2),
    (r"finger", "", 0),
    (r"toe", "Toes", 2),
    (r"foot|ankle", "Foot", 2),
    (r"upleg|upperleg|thigh|femur", "UpperLeg", 2),
    (r"lowerleg|shin|knee|calf|tibia|leg", "LowerLeg", 2),
    (r"hip", "UpperLeg", 1),
    (r"collar|clavicle|clav", "Shoulder", 2),
    (r"forearm|lowerarm|elbow|radius", "LowerArm", 2),
    (r"shoulder", "Shoulder", 1),
    (r"upperarm|shldr|humerus|arm", "UpperArm", 2),
    (r"hand|wrist|palm", "Hand", 2),
)

_CENTRE_RULES: tuple[tuple[str, str], ...] = (
    (r"(end|site|top|tip|nub)$", ""),
    (r"upperchest", "UpperChest"),
    (r"neck", "Neck"),
    (r"head|skull", "Head"),
    (r"jaw", "Jaw"),
    (r"hips?$|pelvis|root", "Hips"),
    (r"spine|chest|abdomen|torso|back|waist|thorax|lumbar", "SPINE"),
)


def _guess(raw: str) -> tuple[str | None, int]:
    side, rest = _side_of(raw)
    if side is not None:
        for pat, part, prio in _PART_RULES:
            if re.search(pat, rest):
                return (f"{side}{part}" if part else None), prio
        return None, 0
    for pat, part in _CENTRE_RULES:
        if re.search(pat, rest):
            return (part or None), 2
    return None, 0


#: names that identify a table's family (at least one must be present to use the table)
TABLE_SIGNATURES: dict[str, tuple[str, ...]] = {
    "cmu_scaled": ("abdomen", "lshldr", "rshldr", "lbuttock"),
    "cmu_cgspeed": ("lowerback", "lhipjoint", "rhipjoint", "neck1"),
    "mixamo": ("spine2",),
}


def _table_for(skel: Skeleton) -> dict[str, str | None] | None:
    """The explicit table whose signature names are present and that covers most of this
    skeleton's names (>= 60 %), if any."""
    names = [_norm(n) for n in skel.names]
    best, best_frac = None, 0.0
    for family, table in KNOWN_TABLES.items():
        sig = TABLE_SIGNATURES.get(family)
        if sig is not None and not any(n in sig for n in names):
            continue
        frac = sum(n in table for n in names) / max(len(names), 1)
        if frac > best_frac:
            best, best_frac = table, frac
    return best if best_frac >= 0.6 else None


def humanoid_map(skel: Skeleton, table: dict[str, str | None] | None = None) -> dict[int, str]:
    """``{joint index: HumanBodyBones name}`` for this skeleton (see the module docstring).

    ``table`` overrides the automatic choice of explicit table (names as in the skeleton).
    Each HumanBodyBones name is used at most once. The root always maps to ``Hips``.
    """
    tab = {_norm(k): v for k, v in table.items()} if table is not None else _table_for(skel)
    guesses: list[tuple[str | None, int]] = []
    for name in skel.names:
        key = _norm(name)
        if tab is not None and key in tab:
            guesses.append((tab[key], 3))
        else:
            guesses.append(_guess(name))
    _sides_from_geometry(skel, guesses, tab)
    guesses[0] = ("Hips", 9)
    _number_spine(skel, guesses)
    _fix_shoulders_and_hips(skel, guesses)
    _number_fingers(skel, guesses)
    for j in range(len(guesses)):
        g = guesses[j][0]
        if g is not None and g not in HUMAN_BONE_PARENT:
            guesses[j] = (None, 0)
    return _claim_bones(guesses)


def _sides_from_geometry(
    skel: Skeleton, guesses: list[tuple[str | None, int]], tab: dict[str, str | None] | None
) -> None:
    """Side from the rest position's x when a limb-ish name had no side affix (in place)."""
    rest = forward_kinematics(skel, np.zeros((1, 3)), np.zeros((1, skel.n_joints, 3)))[0][0]
    for j, (g, _prio) in enumerate(guesses):
        side, rest_name = _side_of(skel.names[j])
        if g is not None or side is not None or (tab is not None and _norm(skel.names[j]) in tab):
            continue
        for pat, part, p2 in _PART_RULES:
            if re.search(pat, rest_name):
                x = rest[j, 0] - rest[0, 0]
                if part and abs(x) > 1e-9:
                    guesses[j] = (("Left" if x > 0 else "Right") + part, p2 - 1)
                break


def _number_spine(skel: Skeleton, guesses: list[tuple[str | None, int]]) -> None:
    """Spine chain numbering: SPINE placeholders from the hips upwards (in place)."""
    for j, (g, prio) in enumerate(guesses):
        if g == "SPINE":
            depth = 0
            p = skel.parents[j]
            while p > 0:
                if guesses[p][0] in ("SPINE", "Spine", "Chest", "UpperChest"):
                    depth += 1
                p = skel.parents[p]
            names = ("Spine", "Chest", "UpperChest")
            guesses[j] = (names[depth] if depth < 3 else None, prio)


def _fix_shoulders_and_hips(skel: Skeleton, guesses: list[tuple[str | None, int]]) -> None:
    """A "shoulder" whose own (mapped) child is an elbow is really the upper arm; an upper
    leg whose child is an upper leg is a LHipJoint-like link (in place)."""
    for j, (g, prio) in enumerate(guesses):
        if g and g.endswith("Shoulder") and prio < 3:
            kids = [guesses[c][0] or "" for c in skel.children(j)]
            if any(k.endswith("LowerArm") for k in kids):
                guesses[j] = (g.replace("Shoulder", "UpperArm"), prio)
        if g and g.endswith("UpperLeg") and prio < 3:
            kids = [guesses[c][0] or "" for c in skel.children(j)]
            if any(k.endswith("UpperLeg") for k in kids):  # LHipJoint-like link
                guesses[j] = (None, 0)


def _number_fingers(skel: Skeleton, guesses: list[tuple[str | None, int]]) -> None:
    """Finger segments numbered along their chain (in place)."""
    for j, (g, prio) in enumerate(guesses):
        if g and any(g.endswith(f) for f in ("Thumb", "Index", "Middle", "Ring", "Little")):
            depth, p = 0, skel.parents[j]
            while p >= 0 and guesses[p][0] == g:
                depth += 1
                p = skel.parents[p]
            segs = ("Proximal", "Intermediate", "Distal")
            guesses[j] = (g + segs[depth] if depth < 3 else None, prio)


def _claim_bones(guesses: list[tuple[str | None, int]]) -> dict[int, str]:
    """Each bone name to one joint: the highest priority, the first (nearest the root) on
    a tie."""
    out: dict[int, str] = {}
    owner: dict[str, tuple[int, int]] = {}
    for j, (g, prio) in enumerate(guesses):
        if g is None:
            continue
        if g in owner:
            oj, op = owner[g]
            if prio <= op:
                continue
            del out[oj]
        owner[g] = (j, prio)
        out[j] = g
    return out


def humanoid_parent(mapping: dict[int, str], j: int) -> int:
    """The joint of the nearest ancestor of bone ``mapping[j]`` **in Unity's humanoid
    hierarchy** (:data:`HUMAN_BONE_PARENT`) that is mapped (-1 for Hips / none).

    This is the parent a receiver applies our local rotation under, so local rotations
    are taken relative to it (e.g. arms hanging off our neck still count from the chest).
    """
    joint_of = {b: i for i, b in mapping.items()}
    b = HUMAN_BONE_PARENT.get(mapping[j])
    while b is not None:
        if b in joint_of:
            return joint_of[b]
        b = HUMAN_BONE_PARENT[b]
    return -1


def humanoid_depth(bone: str) -> int:
    """Depth of a HumanBodyBones name in Unity's hierarchy (Hips = 0)."""
    d, b = 0, HUMAN_BONE_PARENT[bone]
    while b is not None:
        d, b = d + 1, HUMAN_BONE_PARENT[b]
    return d


def mapped_parent(skel: Skeleton, mapping: dict[int, str], j: int) -> int:
    """Index of the nearest ancestor of joint ``j`` that is in ``mapping`` (-1 if none)."""
    p = skel.parents[j]
    while p >= 0 and p not in mapping:
        p = skel.parents[p]
    return p
