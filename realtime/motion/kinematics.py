"""Skeletons, rotations and forward kinematics in plain numpy.

Glossary (every module of learn2dance follows it)
-------------------------------------------------
- **Frame**: right-handed, **y up**, the dancer faces +z at rest. Lengths are in the
  skeleton's ``units`` (``"cm"`` for all built-in skeletons).
- **Angles**: degrees, Euler angles per joint in the joint's ``order`` string, BVH-style:
  for ``order = "ZXY"`` the local rotation is ``R = Rz(a0) @ Rx(a1) @ Ry(a2)`` (intrinsic
  rotations in the listed order, as a BVH ``CHANNELS ... Zrotation Xrotation Yrotation``
  line means). ``angles[..., j, k]`` is the angle about axis ``order[j][k]``.
- **Pose**: ``root_pos`` (T, 3) plus ``angles`` (T, J, 3). A joint's global transform is
  ``G_j = G_parent(j) @ [R_j | offset_j]``; its position is the translation of ``G_j``;
  the root's translation is ``root_pos + offset_root``.
- **Quaternions**: arrays ``(..., 4)`` ordered **(w, x, y, z)**, unit norm, ``w >= 0``
  canonical form where it matters. Wire formats that want (x, y, z, w) convert at the
  edge (see the OSC module).
- **Matrices**: (..., 3, 3) act on column vectors: ``v_parent = R @ v_child``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from learn2dance.realtime.errors import CorpusError, ParameterError

_AXES = {"X": 0, "Y": 1, "Z": 2}


def axis_rotation(axis: str, angle_deg: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) about one of ``"X"``, ``"Y"``, ``"Z"`` by degrees."""
    if axis not in _AXES:
        raise ParameterError(f"axis must be X, Y or Z, got {axis!r}")
    a = np.deg2rad(np.asarray(angle_deg, dtype=float))
    c, s = np.cos(a), np.sin(a)
    m = np.zeros(a.shape + (3, 3))
    # filled entry by entry (no nested-list array + moveaxis: this is on the live path)
    i = _AXES[axis]
    j, k = (i + 1) % 3, (i + 2) % 3  # the rotated plane, in right-handed order
    m[..., i, i] = 1.0
    m[..., j, j] = c
    m[..., k, k] = c
    m[..., j, k] = -s
    m[..., k, j] = s
    return m


def euler_to_matrix(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """Euler angles (..., 3) in degrees and ``order`` (e.g. ``"ZXY"``) -> matrices (..., 3, 3)."""
    _check_order(order)
    ang = np.asarray(angles_deg, dtype=float)
    r = axis_rotation(order[0], ang[..., 0])
    r = r @ axis_rotation(order[1], ang[..., 1])
    return r @ axis_rotation(order[2], ang[..., 2])


def matrix_to_euler(r: np.ndarray, order: str) -> np.ndarray:
    """Inverse of :func:`euler_to_matrix` for Tait-Bryan orders (all three axes distinct).

    Returns angles (..., 3) in degrees with the middle angle in [-90, 90].
    """
    _check_order(order)
    r = np.asarray(r, dtype=float)
    i, j, k = (_AXES[c] for c in order)
    # sign of the permutation (i, j, k): +1 for cyclic XYZ/YZX/ZXY
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    # R = Ri(a) Rj(b) Rk(c); R[i, k] = sign * sin(b)
    sb = np.clip(sign * r[..., i, k], -1.0, 1.0)
    b = np.arcsin(sb)
    cb = np.cos(b)
    gimbal = cb < 1e-8
    a = np.arctan2(-sign * r[..., j, k], r[..., k, k])
    c = np.arctan2(-sign * r[..., i, j], r[..., i, i])
    if np.any(gimbal):
        # put everything into a, c = 0
        a_g = np.arctan2(sign * r[..., k, j], r[..., j, j])
        a = np.where(gimbal, a_g, a)
        c = np.where(gimbal, 0.0, c)
    return np.rad2deg(np.stack([a, b, c], axis=-1))


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) as (w, x, y, z), w >= 0."""
    r = np.asarray(r, dtype=float)
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    tr = m00 + m11 + m22
    q = np.empty(r.shape[:-2] + (4,))
    # Shepperd's method: pick the largest of 4 candidates for numerical stability
    cand = np.stack([tr, m00, m11, m22], axis=-1)
    best = np.argmax(cand, axis=-1)
    w = np.sqrt(np.maximum(0.0, 1 + tr)) / 2
    x = np.sqrt(np.maximum(0.0, 1 + m00 - m11 - m22)) / 2
    y = np.sqrt(np.maximum(0.0, 1 - m00 + m11 - m22)) / 2
    z = np.sqrt(np.maximum(0.0, 1 - m00 - m11 + m22)) / 2
    r21, r12 = r[..., 2, 1], r[..., 1, 2]
    r02, r20 = r[..., 0, 2], r[..., 2, 0]
    r10, r01 = r[..., 1, 0], r[..., 0, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        q0 = np.stack([w, (r21 - r12) / (4 * w), (r02 - r20) / (4 * w), (r10 - r01) / (4 * w)], -1)
        q1 = np.stack([(r21 - r12) / (4 * x), x, (r01 + r10) / (4 * x), (r02 + r20) / (4 * x)], -1)
        q2 = np.stack([(r02 - r20) / (4 * y), (r01 + r10) / (4 * y), y, (r12 + r21) / (4 * y)], -1)
        q3 = np.stack([(r10 - r01) / (4 * z), (r02 + r20) / (4 * z), (r12 + r21) / (4 * z), z], -1)
    for idx, qq in enumerate((q0, q1, q2, q3)):
        sel = best == idx
        q[sel] = qq[sel]
    q *= np.where(q[..., :1] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) as (w, x, y, z) -> rotation matrices (..., 3, 3)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return np.moveaxis(np.array(m), (0, 1), (-2, -1))


def rotation_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Smallest rotation matrices (..., 3, 3) taking direction u to direction v (both (..., 3))."""
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    u = u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-12)
    v = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
    ax = np.cross(u, v)
    s = np.linalg.norm(ax, axis=-1)
    c = np.sum(u * v, axis=-1)
    # Rodrigues with K = [ax]x ; R = I + K + K^2 * (1 - c) / s^2
    kx = np.zeros(u.shape[:-1] + (3, 3))
    kx[..., 0, 1], kx[..., 0, 2] = -ax[..., 2], ax[..., 1]
    kx[..., 1, 0], kx[..., 1, 2] = ax[..., 2], -ax[..., 0]
    kx[..., 2, 0], kx[..., 2, 1] = -ax[..., 1], ax[..., 0]
    eye = np.broadcast_to(np.eye(3), kx.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(s > 1e-9, (1 - c) / np.maximum(s * s, 1e-18), 0.5)
    r = eye + kx + (kx @ kx) * f[..., None, None]
    # antiparallel: rotate 180 degrees about any axis perpendicular to u
    anti = (s <= 1e-9) & (c < 0)
    if np.any(anti):
        perp = np.cross(u[anti], np.array([1.0, 0, 0]))
        bad = np.linalg.norm(perp, axis=-1) < 1e-6
        perp[bad] = np.cross(u[anti][bad], np.array([0, 1.0, 0]))
        perp /= np.linalg.norm(perp, axis=-1, keepdims=True)
        r[anti] = 2 * perp[..., :, None] * perp[..., None, :] - np.eye(3)
    return r


def _check_order(order: str) -> None:
    if len(order) != 3 or any(c not in _AXES for c in order) or len(set(order)) != 3:
        raise ParameterError(
            f"rotation order must be X, Y and Z once each, like 'ZXY'; got {order!r}"
        )


@dataclass
class Skeleton:
    """A joint hierarchy with rest offsets, BVH-style.

    Attributes
    ----------
    names : joint names, unique; joint 0 is the root
    parents : parent index per joint, -1 for the root; parents[j] < j
    offsets : (J, 3) rest offset of each joint from its parent, in ``units``
    orders : rotation order per joint, like ``"ZXY"`` (see module glossary)
    units : length unit, ``"cm"`` by default
    end_sites : optional {joint index: (3,) offset} for BVH ``End Site`` blocks
    """

    names: list[str]
    parents: list[int]
    offsets: np.ndarray
    orders: list[str]
    units: str = "cm"
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.offsets = np.asarray(self.offsets, dtype=float).reshape(-1, 3)
        j = len(self.names)
        if not (len(self.parents) == j == len(self.orders) == self.offsets.shape[0]):
            raise ParameterError(
                f"skeleton: names ({j}), parents ({len(self.parents)}), orders "
                f"({len(self.orders)}) and offsets ({self.offsets.shape[0]}) must have one entry per joint"
            )
        if len(set(self.names)) != j:
            raise ParameterError("skeleton: joint names must be unique")
        bad = np.flatnonzero(~np.isfinite(self.offsets).all(axis=1))
        if bad.size:
            raise ParameterError(
                f"skeleton: joint {self.names[int(bad[0])]!r} has a non-finite offset "
                f"{self.offsets[int(bad[0])].tolist()}"
            )
        for k, e in self.end_sites.items():
            if np.asarray(e).shape != (3,) or not np.isfinite(e).all():
                raise ParameterError(f"skeleton: end site of joint {k} must be 3 finite numbers")
        for i, p in enumerate(self.parents):
            if (i == 0 and p != -1) or (i > 0 and not (0 <= p < i)):
                raise ParameterError(
                    f"skeleton: joint {self.names[i]!r} has parent {p}; the root must be joint 0 "
                    "with parent -1 and every parent must come before its child"
                )
        for o in self.orders:
            _check_order(o)

    @property
    def n_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise ParameterError(f"no joint named {name!r} in skeleton") from None

    def children(self, j: int) -> list[int]:
        return [i for i, p in enumerate(self.parents) if p == j]

    # --- serialisation -------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "units": self.units,
            "joints": [
                {
                    "name": n,
                    "parent": int(p),
                    "offset": [float(x) for x in o],
                    "order": od,
                    **(
                        {"end_site": [float(x) for x in self.end_sites[i]]}
                        if i in self.end_sites
                        else {}
                    ),
                }
                for i, (n, p, o, od) in enumerate(
                    zip(self.names, self.parents, self.offsets, self.orders, strict=True)
                )
            ],
        }

    @classmethod
    def from_dict(cls, d: dict, source: str | Path = "<skeleton>") -> Skeleton:
        if not isinstance(d, dict) or not isinstance(d.get("joints"), list) or not d["joints"]:
            raise CorpusError(source, "joints", "must be a non-empty list of joints")
        names, parents, offsets, orders, ends = [], [], [], [], {}
        for i, jd in enumerate(d["joints"]):
            if not isinstance(jd, dict):
                raise CorpusError(source, f"joints[{i}]", "must be an object")
            for key in ("name", "parent", "offset", "order"):
                if key not in jd:
                    raise CorpusError(source, f"joints[{i}].{key}", "missing")
            off = jd["offset"]
            if not (isinstance(off, list) and len(off) == 3 and all(_is_num(x) for x in off)):
                raise CorpusError(source, f"joints[{i}].offset", "must be a list of 3 numbers")
            if not _is_num(jd["parent"]) or int(jd["parent"]) != jd["parent"]:
                raise CorpusError(source, f"joints[{i}].parent", "must be a joint index")
            names.append(str(jd["name"]))
            parents.append(int(jd["parent"]))
            offsets.append([float(x) for x in off])
            orders.append(str(jd["order"]))
            if "end_site" in jd:
                es = jd["end_site"]
                if not (isinstance(es, list) and len(es) == 3 and all(_is_num(x) for x in es)):
                    raise CorpusError(source, f"joints[{i}].end_site", "must be 3 numbers")
                ends[i] = np.asarray(es, float)
        try:
            return cls(names, parents, np.array(offsets), orders, str(d.get("units", "cm")), ends)
        except ParameterError as e:
            raise CorpusError(source, "joints", str(e)) from e

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=1) + "\n", encoding="utf-8")

    @classmethod
    def load(cls, path: str | Path) -> Skeleton:
        p = Path(path)
        if not p.is_file():
            raise CorpusError(p, None, "skeleton file not found")
        try:
            d = json.loads(p.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as e:
            raise CorpusError(p, None, f"corrupt JSON ({e})") from e
        return cls.from_dict(d, p)


def _is_num(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def local_matrices(skel: Skeleton, angles_deg: np.ndarray) -> np.ndarray:
    """Local rotation matrices (T, J, 3, 3) from angles (T, J, 3) in each joint's order."""
    ang = np.asarray(angles_deg, float)
    if ang.ndim != 3 or ang.shape[1:] != (skel.n_joints, 3):
        raise ParameterError(f"angles must be (T, {skel.n_joints}, 3), got {ang.shape}")
    out = np.empty(ang.shape[:2] + (3, 3))
    # group joints by order to vectorise
    for order in set(skel.orders):
        idx = [j for j, o in enumerate(skel.orders) if o == order]
        out[:, idx] = euler_to_matrix(ang[:, idx], order)
    return out


def forward_kinematics(
    skel: Skeleton, root_pos: np.ndarray, angles_deg: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Global joint positions (T, J, 3) and global rotations (T, J, 3, 3).

    ``root_pos`` (T, 3) is the root translation channel; ``angles_deg`` (T, J, 3).
    """
    root_pos = np.asarray(root_pos, float).reshape(-1, 3)
    loc = local_matrices(skel, angles_deg)
    t, j = loc.shape[:2]
    if root_pos.shape[0] != t:
        raise ParameterError(f"root_pos has {root_pos.shape[0]} frames, angles {t}")
    grot = np.empty_like(loc)
    gpos = np.empty((t, j, 3))
    for i, p in enumerate(skel.parents):
        if p < 0:
            grot[:, i] = loc[:, i]
            gpos[:, i] = root_pos + skel.offsets[i]
        else:
            grot[:, i] = grot[:, p] @ loc[:, i]
            gpos[:, i] = gpos[:, p] + np.einsum("tab,b->ta", grot[:, p], skel.offsets[i])
    return gpos, grot


def wrap_degrees(a: np.ndarray) -> np.ndarray:
    """Wrap angles in degrees to [-180, 180)."""
    return (np.asarray(a, float) + 180.0) % 360.0 - 180.0
