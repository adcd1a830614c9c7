"""Write a skinned mesh as glTF 2.0 binary (``.glb``) with pygltflib: the default
character (:mod:`.default_character`) and test avatars."""

from __future__ import annotations

import numpy as np


def write_skinned_glb(
    bones: list[tuple[str, str | None, tuple[float, float, float]]], mesh: dict[str, np.ndarray]
) -> bytes:
    """glTF binary of a skeleton (name, parent name, world rest position; identity rest
    rotations) and one skinned triangle mesh (positions, normals, colors (V, 4), joints
    (V, 4) bone indices, weights (V, 4), indices) in the bones' world rest frame."""
    import pygltflib as g

    names = [b[0] for b in bones]
    world = {b: np.asarray(p, float) for b, _, p in bones}
    blob = bytearray()
    views: list[g.BufferView] = []
    accessors: list[g.Accessor] = []

    def add(
        arr: np.ndarray, ctype: int, atype: str, target: int | None, minmax: bool = False
    ) -> int:
        while len(blob) % 4:
            blob.append(0)
        data = np.ascontiguousarray(arr).tobytes()
        views.append(
            g.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(data), target=target)
        )
        blob.extend(data)
        acc = g.Accessor(bufferView=len(views) - 1, componentType=ctype, count=len(arr), type=atype)
        if minmax:
            acc.min = [float(x) for x in arr.min(axis=0)]
            acc.max = [float(x) for x in arr.max(axis=0)]
        accessors.append(acc)
        return len(accessors) - 1

    attrs = g.Attributes(
        POSITION=add(mesh["positions"].astype("f4"), g.FLOAT, g.VEC3, g.ARRAY_BUFFER, True),
        NORMAL=add(mesh["normals"].astype("f4"), g.FLOAT, g.VEC3, g.ARRAY_BUFFER),
        COLOR_0=add(mesh["colors"].astype("f4"), g.FLOAT, g.VEC4, g.ARRAY_BUFFER),
        JOINTS_0=add(mesh["joints"].astype("u2"), g.UNSIGNED_SHORT, g.VEC4, g.ARRAY_BUFFER),
        WEIGHTS_0=add(mesh["weights"].astype("f4"), g.FLOAT, g.VEC4, g.ARRAY_BUFFER),
    )
    ind = add(mesh["indices"].astype("u4"), g.UNSIGNED_INT, g.SCALAR, g.ELEMENT_ARRAY_BUFFER)
    ibm = np.tile(np.eye(4), (len(bones), 1, 1))
    ibm[:, :3, 3] = -np.array([world[b] for b in names])
    ibm_acc = add(ibm.transpose(0, 2, 1).reshape(-1, 16).astype("f4"), g.FLOAT, g.MAT4, None)
    nodes = []
    for b, parent, _ in bones:
        t = world[b] - (world[parent] if parent else 0.0)
        kids = [i for i, (_, p, _) in enumerate(bones) if p == b]
        nodes.append(g.Node(name=b, translation=[float(x) for x in t], children=kids))
    nodes.append(g.Node(name="Body", mesh=0, skin=0))
    doc = g.GLTF2(
        asset=g.Asset(version="2.0", generator="learn2dance default character"),
        scene=0,
        scenes=[g.Scene(nodes=[0, len(nodes) - 1])],
        nodes=nodes,
        meshes=[
            g.Mesh(name="Body", primitives=[g.Primitive(attributes=attrs, indices=ind, mode=4)])
        ],
        skins=[g.Skin(joints=list(range(len(bones))), inverseBindMatrices=ibm_acc, skeleton=0)],
        accessors=accessors,
        bufferViews=views,
        buffers=[g.Buffer(byteLength=len(blob))],
    )
    doc.set_binary_blob(bytes(blob))
    return b"".join(doc.save_to_bytes())
