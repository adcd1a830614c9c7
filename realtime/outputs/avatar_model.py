"""Skinned avatars from glTF 2.0 / VRM 0.x / VRM 1.0 files (parsed with pygltflib).

:func:`load_avatar` reads the node hierarchy, every triangle mesh of the default scene
(positions, normals, vertex colours or the material's base colour factor; textures are not
drawn), the skins (``JOINTS_0`` / ``WEIGHTS_0``, inverse bind matrices) and the humanoid
bone map: VRM 1.0 ``VRMC_vrm.humanoid.humanBones`` ({bone: {node}}), VRM 0.x
``VRM.humanoid.humanBones`` ([{bone, node}]), else the node names through our
:func:`~.humanoid.humanoid_map` heuristics. VRM bone names (``leftUpperArm``) are Unity's
HumanBodyBones (``LeftUpperArm``), the names VMC uses.

Frames: glTF is y up, metres. VRM 1.0 avatars face +z with their left at +x, as ours
(kinematics glossary); VRM 0.x avatars face -z, so the whole avatar is turned 180 degrees
about y. A mesh without a skin is bound rigidly to its node (one joint, weight 1).

Skinning (linear blend, in the vertex shader): a vertex ``v`` with joints ``s`` and weights
``w`` goes to ``sum_s w_s * G_node(s) @ IBM_s @ v``, with ``G`` the node's posed global
matrix and ``IBM`` the skin's inverse bind matrix (identity for rigid meshes).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from learn2dance.realtime.errors import ParameterError

_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
_DTYPES = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
_NORM = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}


@dataclass
class AvatarModel:
    """A loaded avatar (see the module doc), in our frame (y up, faces +z, metres).

    nodes : names; node_parent : parent node index (-1 for a scene root); rest_local :
    (N, 4, 4) each node's local rest matrix; rest_global : (N, 4, 4); skin_node /
    skin_ibm : per skin joint, its node and inverse bind matrix (S, 4, 4); vertices:
    positions (V, 3), normals (V, 3), colors (V, 4), joints (V, 4) skin-joint indices,
    weights (V, 4); indices (3T,); humanoid : {HumanBodyBones name: node index};
    double_sided : draw back faces too (a material says ``doubleSided``, or a skin joint's
    rest matrix mirrors); else the triangles are counter-clockwise seen from outside, as
    glTF defines, and back faces are culled (half the triangles to rasterise)."""

    source: str
    nodes: list[str]
    node_parent: list[int]
    rest_local: np.ndarray
    rest_global: np.ndarray
    skin_node: list[int]
    skin_ibm: np.ndarray
    positions: np.ndarray
    normals: np.ndarray
    colors: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    indices: np.ndarray
    humanoid: dict[str, int] = field(default_factory=dict)
    double_sided: bool = True

    @property
    def order(self) -> list[int]:
        """Node indices, parents before children."""
        depth = [0] * len(self.nodes)
        for i in range(len(self.nodes)):
            p, d = self.node_parent[i], 0
            while p >= 0:
                p, d = self.node_parent[p], d + 1
            depth[i] = d
        return sorted(range(len(self.nodes)), key=lambda i: (depth[i], i))


def _trs(node) -> np.ndarray:  # noqa: ANN001 - pygltflib Node
    if node.matrix is not None:
        return np.asarray(node.matrix, float).reshape(4, 4).T  # glTF is column-major
    m = np.eye(4)
    if node.rotation is not None:
        from learn2dance.realtime.motion.kinematics import quat_to_matrix

        x, y, z, w = node.rotation
        m[:3, :3] = quat_to_matrix(np.array([w, x, y, z], float))
    if node.scale is not None:
        m[:3, :3] = m[:3, :3] * np.asarray(node.scale, float)[None, :]
    if node.translation is not None:
        m[:3, 3] = node.translation
    return m


class _Reader:
    """Accessor data of one glTF file as numpy arrays."""

    def __init__(self, g, path: Path) -> None:  # noqa: ANN001 - GLTF2
        self.g, self.path = g, path
        self.blob = g.binary_blob() or b""

    def buffer(self, i: int) -> bytes:
        b = self.g.buffers[i]
        if b.uri is None:
            return self.blob
        if b.uri.startswith("data:"):
            import base64

            return base64.b64decode(b.uri.split(",", 1)[1])
        return (self.path.parent / b.uri).read_bytes()

    def accessor(self, i: int) -> np.ndarray:
        a = self.g.accessors[i]
        n, dt = _COMPONENTS[a.type], np.dtype(_DTYPES[a.componentType])
        if a.bufferView is None:
            return np.zeros((a.count, n), float)
        bv = self.g.bufferViews[a.bufferView]
        data = self.buffer(bv.buffer)
        start = (bv.byteOffset or 0) + (a.byteOffset or 0)
        stride = bv.byteStride or n * dt.itemsize
        rows = np.ndarray((a.count, n), dt, data, start, (stride, dt.itemsize))
        out = rows.astype(float)
        if a.normalized and a.componentType in _NORM:
            out /= _NORM[a.componentType]
        return out


def _humanoid(g, names: list[str]) -> dict[str, int]:  # noqa: ANN001
    ext = g.extensions or {}
    bones: dict[str, int] = {}
    if "VRMC_vrm" in ext:
        for b, v in ext["VRMC_vrm"].get("humanoid", {}).get("humanBones", {}).items():
            bones[b[0].upper() + b[1:]] = int(v["node"])
    elif "VRM" in ext:
        for v in ext["VRM"].get("humanoid", {}).get("humanBones", []):
            if v.get("node", -1) >= 0:
                bones[v["bone"][0].upper() + v["bone"][1:]] = int(v["node"])
    return bones


def _names_humanoid(names: list[str], parent: list[int], rest_global: np.ndarray) -> dict[str, int]:
    """HumanBodyBones of a plain glTF's nodes: nodes named exactly like them (Unity
    exports, our default character), else our name heuristics."""
    from learn2dance.realtime.motion.kinematics import Skeleton
    from learn2dance.realtime.outputs.humanoid import HUMAN_BONES, humanoid_map

    exact = {n: i for i, n in enumerate(names) if n in HUMAN_BONES}
    if "Hips" in exact:
        return exact

    roots = [i for i, p in enumerate(parent) if p < 0]
    keep = [i for i in range(len(names)) if i not in roots or len(roots) == 1]
    order = sorted(keep, key=lambda i: (_depth(parent, i), i))
    idx = {n: k for k, n in enumerate(order)}
    par = [idx.get(parent[n], -1) if parent[n] in idx else -1 for n in order]
    if sum(p < 0 for p in par) != 1 or par[0] != -1:
        return {}
    off = [
        rest_global[n][:3, 3] - (rest_global[parent[n]][:3, 3] if parent[n] >= 0 else 0)
        for n in order
    ]
    sk = Skeleton(
        [names[n] or f"node{n}" for n in order], par, np.array(off), ["ZXY"] * len(order), "m"
    )
    return {b: order[j] for j, b in humanoid_map(sk).items()}


def _depth(parent: list[int], i: int) -> int:
    d = 0
    while parent[i] >= 0:
        i, d = parent[i], d + 1
    return d


def load_avatar_bytes(data: bytes, name: str) -> AvatarModel:
    """Load a glTF binary held in memory (``name`` is only for messages)."""
    from pygltflib import GLTF2

    return _build(GLTF2.load_from_bytes(data), Path(name))


def load_avatar(path: str | Path) -> AvatarModel:
    """Load a ``.glb`` / ``.vrm`` / ``.gltf`` avatar (see the module doc).

    Raises :class:`ParameterError` naming the file and what is wrong."""
    p = Path(path)
    if not p.is_file():
        raise ParameterError(f"--avatar {p}: file not found")
    try:
        from pygltflib import GLTF2

        g = (
            GLTF2.load_binary(str(p))
            if p.suffix.lower() in (".glb", ".vrm")
            else GLTF2.load(str(p))
        )
    except Exception as e:  # noqa: BLE001 - any parse failure is a bad file
        raise ParameterError(f"--avatar {p}: not a readable glTF 2.0 / VRM file ({e})") from None
    if g is None or not g.nodes:
        raise ParameterError(f"--avatar {p}: nodes: the file has no nodes")
    return _build(g, p)


def _build(g, p: Path) -> AvatarModel:  # noqa: ANN001
    names = [n.name or f"node{i}" for i, n in enumerate(g.nodes)]
    parent = [-1] * len(names)
    for i, n in enumerate(g.nodes):
        for c in n.children or []:
            parent[c] = i
    local = np.stack([_trs(n) for n in g.nodes])
    ext = g.extensions or {}
    if "VRM" in ext and "VRMC_vrm" not in ext:  # VRM 0.x faces -z: turn it to face +z
        turn = np.diag([-1.0, 1.0, -1.0, 1.0])
        for i in range(len(names)):
            if parent[i] < 0:
                local[i] = turn @ local[i]
    glob = np.empty_like(local)
    for i in sorted(range(len(names)), key=lambda i: _depth(parent, i)):
        glob[i] = local[i] if parent[i] < 0 else glob[parent[i]] @ local[i]
    mesh = _meshes(g, _Reader(g, p), glob)
    human = _humanoid(g, names) or _names_humanoid(names, parent, glob)
    if "Hips" not in human:
        raise ParameterError(f"--avatar {p}: humanoid: no hips bone found (not a humanoid avatar)")
    return AvatarModel(str(p), names, parent, local, glob, humanoid=human, **mesh)


def _meshes(g, rd: _Reader, glob: np.ndarray) -> dict:  # noqa: ANN001
    """All triangle primitives of the default scene's nodes, as skinning data."""
    skin_node: list[int] = []
    skin_ibm: list[np.ndarray] = []
    parts: dict[str, list[np.ndarray]] = {
        k: [] for k in ("positions", "normals", "colors", "joints", "weights", "indices")
    }
    n_vert, double = 0, False
    for ni, node in enumerate(g.nodes):
        if node.mesh is None:
            continue
        if node.skin is not None:
            sk = g.skins[node.skin]
            base = len(skin_node)
            skin_node += list(sk.joints)
            if sk.inverseBindMatrices is not None:
                ibm = rd.accessor(sk.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
            else:
                ibm = np.tile(np.eye(4), (len(sk.joints), 1, 1))
            skin_ibm += list(ibm)
        else:
            base = len(skin_node)
            skin_node.append(ni)
            skin_ibm.append(np.eye(4))
        for prim in g.meshes[node.mesh].primitives:
            if (prim.mode if prim.mode is not None else 4) != 4 or prim.attributes.POSITION is None:
                continue
            mat = g.materials[prim.material] if prim.material is not None else None
            double = double or bool(mat is not None and mat.doubleSided)
            part = _primitive(g, rd, prim, base, node.skin is not None)
            parts["indices"].append(part.pop("indices") + n_vert)
            n_vert += part["positions"].shape[0]
            for k, v in part.items():
                parts[k].append(v)
    if not n_vert:
        raise ParameterError(f"--avatar {rd.path}: meshes: no triangle mesh to draw")
    out = {k: np.concatenate(v) for k, v in parts.items()}
    out["skin_node"], out["skin_ibm"] = skin_node, np.stack(skin_ibm)
    rest_skin = glob[skin_node] @ out["skin_ibm"]
    # a mirroring rest matrix flips the winding: draw both sides then
    out["double_sided"] = double or bool(np.any(np.linalg.det(rest_skin[:, :3, :3]) < 0))
    return out


def _primitive(g, rd: _Reader, prim, base: int, skinned: bool) -> dict:  # noqa: ANN001
    a = prim.attributes
    pos = rd.accessor(a.POSITION)
    n = pos.shape[0]
    idx = (
        rd.accessor(prim.indices).reshape(-1).astype(np.uint32)
        if prim.indices is not None
        else np.arange(n, dtype=np.uint32)
    )
    nrm = rd.accessor(a.NORMAL) if a.NORMAL is not None else _vertex_normals(pos, idx)
    if a.COLOR_0 is not None:
        col = rd.accessor(a.COLOR_0)
        col = np.c_[col, np.ones(n)] if col.shape[1] == 3 else col
    else:
        base_col = [0.8, 0.8, 0.8, 1.0]
        if (
            prim.material is not None
            and g.materials[prim.material].pbrMetallicRoughness is not None
        ):
            base_col = g.materials[prim.material].pbrMetallicRoughness.baseColorFactor or base_col
        col = np.tile(np.asarray(base_col, float), (n, 1))
    if skinned and a.JOINTS_0 is not None and a.WEIGHTS_0 is not None:
        jt = rd.accessor(a.JOINTS_0).astype(np.int64) + base
        wt = rd.accessor(a.WEIGHTS_0)
        wt = wt / np.maximum(wt.sum(axis=1, keepdims=True), 1e-9)
    else:
        jt = np.full((n, 4), base, np.int64)
        wt = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    return {
        "positions": pos,
        "normals": nrm,
        "colors": col,
        "joints": jt,
        "weights": wt,
        "indices": idx,
    }


def _vertex_normals(pos: np.ndarray, idx: np.ndarray) -> np.ndarray:
    tri = idx.reshape(-1, 3)
    fn = np.cross(pos[tri[:, 1]] - pos[tri[:, 0]], pos[tri[:, 2]] - pos[tri[:, 0]])
    vn = np.zeros_like(pos)
    for k in range(3):
        np.add.at(vn, tri[:, k], fn)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-12)
