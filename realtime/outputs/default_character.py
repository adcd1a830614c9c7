"""The default character: a skinned mannequin built procedurally and written as glTF 2.0
binary (``.glb``) by our own code (no third-party asset, so no licence question).

The skeleton is a T-pose humanoid whose nodes are named with Unity's HumanBodyBones (the
loader maps such names directly). The mesh is smooth closed tubes (limbs, neck, a torso
of elliptic cross-sections from hips to shoulders), an ellipsoid head with hair, hands and
shoes, with vertex colours; each ring of a tube is weighted to its bone, blended with the
parent bone over the first 25 % of the tube and with the child over the last 25 %, so the
skin bends smoothly at the joints. :func:`default_character_glb` returns the file's bytes;
``python -m learn2dance.realtime.outputs.default_character OUT.glb`` writes it.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

SKIN = (0.93, 0.75, 0.62, 1.0)
SHIRT = (0.78, 0.16, 0.22, 1.0)
TROUSERS = (0.13, 0.15, 0.26, 1.0)
SHOES = (0.07, 0.07, 0.08, 1.0)
HAIR = (0.24, 0.14, 0.08, 1.0)

#: (bone, parent, world rest position in metres): T-pose, faces +z, left = +x
BONES: list[tuple[str, str | None, tuple[float, float, float]]] = [
    ("Hips", None, (0.0, 0.96, 0.0)),
    ("Spine", "Hips", (0.0, 1.06, 0.0)),
    ("Chest", "Spine", (0.0, 1.20, 0.0)),
    ("Neck", "Chest", (0.0, 1.46, 0.0)),
    ("Head", "Neck", (0.0, 1.56, 0.0)),
]
for _s, _x in (("Left", 1.0), ("Right", -1.0)):
    BONES += [
        (f"{_s}Shoulder", "Chest", (0.03 * _x, 1.40, 0.0)),
        (f"{_s}UpperArm", f"{_s}Shoulder", (0.18 * _x, 1.41, 0.0)),
        (f"{_s}LowerArm", f"{_s}UpperArm", (0.46 * _x, 1.41, 0.0)),
        (f"{_s}Hand", f"{_s}LowerArm", (0.71 * _x, 1.41, 0.0)),
        (f"{_s}UpperLeg", "Hips", (0.09 * _x, 0.92, 0.0)),
        (f"{_s}LowerLeg", f"{_s}UpperLeg", (0.09 * _x, 0.51, 0.0)),
        (f"{_s}Foot", f"{_s}LowerLeg", (0.09 * _x, 0.09, 0.0)),
        (f"{_s}Toes", f"{_s}Foot", (0.09 * _x, 0.03, 0.13)),
    ]
_INDEX = {b: i for i, (b, _, _) in enumerate(BONES)}
_POS = {b: np.array(p) for b, _, p in BONES}
_PARENT = {b: p for b, p, _ in BONES}


class _Mesh:
    def __init__(self) -> None:
        self.pos: list[np.ndarray] = []
        self.col: list[np.ndarray] = []
        self.jnt: list[np.ndarray] = []
        self.wgt: list[np.ndarray] = []
        self.idx: list[np.ndarray] = []
        self.n = 0

    def tube(self, path: np.ndarray, radii: np.ndarray, bones: list[tuple[str, str, float]],
             color, sides: int = 16, squash: tuple[float, float] = (1.0, 1.0)) -> None:  # fmt: skip
        """A closed tube along ``path`` (R, 3) with ``radii`` (R,); ring r is weighted
        ``(bone_a, bone_b, weight of b)`` = ``bones[r]``; ``squash`` scales the cross-section
        along the two axes perpendicular to the path."""
        d = np.gradient(path, axis=0)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        ref = np.where(np.abs(d[:, 1:2]) > 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
        u = np.cross(d, ref)
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        v = np.cross(d, u)
        ang = np.linspace(0, 2 * np.pi, sides, endpoint=False)
        ring = (
            np.cos(ang)[None, :, None] * u[:, None] * squash[0]
            + np.sin(ang)[None, :, None] * v[:, None] * squash[1]
        )
        pts = path[:, None] + radii[:, None, None] * ring  # (R, S, 3)
        r = len(path)
        verts = np.concatenate([pts.reshape(-1, 3), path[[0, -1]]])
        jt = np.zeros((len(verts), 4), np.int64)
        wt = np.zeros((len(verts), 4))
        for k, (a, b, wb) in enumerate(list(bones) + [bones[0], bones[-1]]):
            rows = (
                slice(k * sides, (k + 1) * sides)
                if k < r
                else slice(r * sides + k - r, r * sides + k - r + 1)
            )
            jt[rows, 0], jt[rows, 1] = _INDEX[a], _INDEX[b]
            wt[rows, 0], wt[rows, 1] = 1.0 - wb, wb
        tri = []
        for i in range(r - 1):
            for s in range(sides):
                a0, a1 = i * sides + s, i * sides + (s + 1) % sides
                b0, b1 = a0 + sides, a1 + sides
                tri += [(a0, a1, b0), (a1, b1, b0)]  # counter-clockwise seen from outside
        c0, c1 = r * sides, r * sides + 1
        for s in range(sides):
            tri += [
                (c0, (s + 1) % sides, s),
                (c1, (r - 1) * sides + s, (r - 1) * sides + (s + 1) % sides),
            ]
        self.add(verts, np.array(tri), jt, wt, color)

    def add(self, verts, tri, jt, wt, color) -> None:  # noqa: ANN001
        col = np.tile(np.asarray(color, float), (len(verts), 1)) if np.ndim(color) == 1 else color
        self.pos.append(verts)
        self.col.append(col)
        self.jnt.append(jt)
        self.wgt.append(wt)
        self.idx.append(tri.reshape(-1) + self.n)
        self.n += len(verts)


def _limb(
    m: _Mesh, a: str, b: str, r0: float, r1: float, color, tip: np.ndarray | None = None
) -> None:  # noqa: ANN001
    """A tube from bone ``a`` to ``b`` (or to ``tip``), blended with a's parent and with b."""
    p0, p1 = _POS[a], (_POS[b] if tip is None else tip)
    axis = (p1 - p0) / np.linalg.norm(p1 - p0)
    p0, p1 = p0 - 0.5 * r0 * axis, p1 + 0.5 * r1 * axis  # overlap the neighbours at the joints
    t = np.linspace(0, 1, 12)
    path = p0[None] + t[:, None] * (p1 - p0)[None]
    radii = r0 + (r1 - r0) * t
    radii = radii * np.sqrt(
        np.clip(1 - (2 * np.maximum(0, np.abs(t - 0.5) - 0.42) / 0.16) ** 2, 0.05, 1)
    )
    par = _PARENT[a] or a
    bones = []
    for x in t:
        if x < 0.25 and par != a:
            bones.append((a, par, 0.5 * (1 - x / 0.25)))
        elif x > 0.75 and tip is None:
            bones.append((a, b, 0.5 * (x - 0.75) / 0.25))
        else:
            bones.append((a, a, 0.0))
    m.tube(path, radii, bones, color)


def _torso(m: _Mesh) -> None:
    ys = np.linspace(0.86, 1.44, 16)
    half_w = np.interp(
        ys, [0.86, 0.98, 1.10, 1.25, 1.38, 1.44], [0.15, 0.16, 0.135, 0.155, 0.17, 0.09]
    )
    half_d = np.interp(ys, [0.86, 1.10, 1.30, 1.44], [0.10, 0.085, 0.10, 0.07])
    path = np.c_[np.zeros_like(ys), ys, np.zeros_like(ys)]
    bones = []
    for y in ys:
        if y < 1.06:
            bones.append(("Hips", "Spine", float(np.clip((y - 0.98) / 0.08, 0, 1)) * 0.5))
        elif y < 1.20:
            bones.append(("Spine", "Chest", float(np.clip((y - 1.12) / 0.08, 0, 1)) * 0.5))
        else:
            bones.append(("Chest", "Chest", 0.0))
    colors = [TROUSERS if y < 1.0 else SHIRT for y in ys]
    n0 = m.n
    m.tube(path, np.ones_like(ys), bones, SHIRT, sides=24, squash=(1.0, 1.0))
    verts = m.pos[-1]
    rel = verts - np.c_[0, 0, 0]
    # the ring lies in the x-z plane: scale x by the half width, z by the half depth
    ring_rows = np.repeat(np.arange(len(ys)), 24)
    verts[: len(ring_rows), 0] = rel[: len(ring_rows), 0] * half_w[ring_rows]
    verts[: len(ring_rows), 2] = rel[: len(ring_rows), 2] * half_d[ring_rows]
    m.col[-1][: len(ring_rows)] = np.asarray(colors)[ring_rows]
    m.col[-1][len(ring_rows)] = TROUSERS
    assert m.n - n0 == len(verts)


def _ellipsoid(m: _Mesh, centre, radii, bone: str, color_fn) -> None:  # noqa: ANN001
    lat = np.linspace(-np.pi / 2, np.pi / 2, 14)[1:-1]
    path = np.c_[np.zeros_like(lat), np.sin(lat) * radii[1], np.zeros_like(lat)] + centre
    rr = np.cos(lat)
    n0 = len(m.pos)
    m.tube(path, rr, [(bone, bone, 0.0)] * len(lat), (1, 1, 1, 1), sides=20)
    v = m.pos[n0]
    v[:, 0] = centre[0] + (v[:, 0] - centre[0]) * radii[0]
    v[:, 2] = centre[2] + (v[:, 2] - centre[2]) * radii[2]
    v[-2] = centre - [0, radii[1], 0]
    v[-1] = centre + [0, radii[1], 0]
    m.col[n0] = np.array([color_fn(p - centre) for p in v])


def build_character() -> dict[str, np.ndarray]:
    """The character's mesh arrays: positions, colors, joints, weights, indices."""
    m = _Mesh()
    _torso(m)
    _limb(m, "Neck", "Head", 0.05, 0.048, SKIN)
    _ellipsoid(m, _POS["Head"] + [0, 0.08, 0.01], np.array([0.085, 0.11, 0.095]), "Head",
               lambda d: HAIR if (d[1] > 0.02 and d[2] < 0.06) or (d[1] > -0.03 and d[2] < -0.04) else SKIN)  # fmt: skip
    for s in ("Left", "Right"):
        x = 1.0 if s == "Left" else -1.0
        _limb(m, f"{s}Shoulder", f"{s}UpperArm", 0.055, 0.052, SHIRT)
        _limb(m, f"{s}UpperArm", f"{s}LowerArm", 0.052, 0.042, SHIRT)
        _limb(m, f"{s}LowerArm", f"{s}Hand", 0.040, 0.030, SKIN)
        hand = _POS[f"{s}Hand"]
        t = np.linspace(0, 1, 8)
        path = hand + t[:, None] * np.array([0.17 * x, -0.005, 0.0])
        radii = 0.03 * np.sqrt(
            np.clip(1 - (2 * np.maximum(0, np.abs(t - 0.5) - 0.3) / 0.4) ** 2, 0.05, 1)
        )
        m.tube(
            path,
            radii,
            [(f"{s}Hand", f"{s}LowerArm", 0.4 * max(0.0, 1 - x_ / 0.2)) for x_ in t],
            SKIN,
            squash=(0.55, 1.5),
        )
        _limb(m, f"{s}UpperLeg", f"{s}LowerLeg", 0.085, 0.06, TROUSERS)
        _limb(m, f"{s}LowerLeg", f"{s}Foot", 0.058, 0.042, TROUSERS)
        foot = _POS[f"{s}Foot"]
        heel, toe = foot + [0, -0.04, -0.06], foot + [0, -0.045, 0.19]
        t = np.linspace(0, 1, 10)
        path = heel + t[:, None] * (toe - heel)
        radii = 0.045 * np.sqrt(
            np.clip(1 - (2 * np.maximum(0, np.abs(t - 0.5) - 0.35) / 0.3) ** 2, 0.05, 1)
        )
        bones = [(f"{s}Foot", f"{s}Toes", float(np.clip((x_ - 0.7) / 0.3, 0, 1))) for x_ in t]
        m.tube(path, radii, bones, SHOES, squash=(1.15, 0.75))
    out = {
        "positions": np.concatenate(m.pos),
        "colors": np.concatenate(m.col),
        "joints": np.concatenate(m.jnt),
        "weights": np.concatenate(m.wgt),
        "indices": np.concatenate(m.idx).astype(np.uint32),
    }
    return out


def default_character_glb() -> bytes:
    """The default character as glTF 2.0 binary bytes (skin, T-pose rest)."""
    from learn2dance.realtime.outputs.avatar_model import _vertex_normals
    from learn2dance.realtime.outputs.gltf_write import write_skinned_glb

    mesh = build_character()
    mesh["normals"] = _vertex_normals(mesh["positions"], mesh["indices"])
    return write_skinned_glb(BONES, mesh)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print(
            "usage: python -m learn2dance.realtime.outputs.default_character OUT.glb",
            file=sys.stderr,
        )
        return 2
    Path(args[0]).write_bytes(default_character_glb())
    print(f"wrote {args[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
