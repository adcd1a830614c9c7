"""Our poses onto an avatar's humanoid bones (:class:`AvatarRig`): the skinning matrices.

The retargeting is VMC's (:class:`~.vmc.VmcRetarget`, the same HumanBodyBones map and rest
corrections): per frame each mapped bone's world rotation relative to the T-pose is
``Q_b = G_j C_j`` (our FK global rotation times our rest correction). The avatar's rest
need not be a T-pose either (A-pose glTF files): its correction ``D_b`` is the smallest
rotation from the bone's T-pose direction to its rest direction (rest position of the bone
to that of the next bone of its chain), so the avatar bone's posed world rotation is
``Q_b D_b^T R_b`` with ``R_b`` its rest world rotation (for a T-pose rest ``D_b = I``:
the bone turns by exactly our bone's turn). Bones the avatar has and we do not map
(UpperChest, fingers, accessories) keep their rest local transform under their posed
parent. The hips travel with ours (their height scaled by the ratio of the rest hip
heights), and the avatar is then moved vertically so that its lowest sole (foot and toe bones, less their
rest height) is as high as ours: a foot on our floor is a foot on the avatar's floor.
"""

from __future__ import annotations

import numpy as np

from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.kinematics import Skeleton, forward_kinematics, rotation_between
from learn2dance.realtime.outputs.avatar_model import AvatarModel
from learn2dance.realtime.outputs.humanoid import TPOSE_DIRECTION, metres_per_unit, rest_positions
from learn2dance.realtime.outputs.vmc import CHAIN_NEXT, VmcRetarget


def _next_bone(human: dict[str, int], bone: str) -> int | None:
    side = "Left" if bone.startswith("Left") else ("Right" if bone.startswith("Right") else "")
    for nxt in CHAIN_NEXT.get(bone[len(side) :], ()):
        if side + nxt in human:
            return human[side + nxt]
    return None


def avatar_rest_corrections(model: AvatarModel) -> dict[str, np.ndarray]:
    """``D_b`` (3, 3) per humanoid bone of the avatar (identity where no direction is known)."""
    out = {}
    for bone, node in model.humanoid.items():
        d = np.eye(3)
        nxt = _next_bone(model.humanoid, bone)
        tdir = TPOSE_DIRECTION.get(bone)
        if nxt is not None and tdir is not None:
            v = model.rest_global[nxt][:3, 3] - model.rest_global[node][:3, 3]
            if np.linalg.norm(v) > 1e-9:
                d = rotation_between(np.asarray(tdir, float), v)
        out[bone] = d
    return out


class AvatarRig:
    """Skinning matrices of ``model`` for poses of ``skel`` (see the module doc)."""

    def __init__(self, model: AvatarModel, skel: Skeleton) -> None:
        self.model = model
        self.skel = skel
        self.retarget = VmcRetarget(skel)
        self.scale = metres_per_unit(skel)
        ours = dict(zip(self.retarget.names, range(len(self.retarget.names)), strict=True))
        self.bone_of_node = {n: b for b, n in model.humanoid.items() if b in ours}
        if model.humanoid.get("Hips") not in self.bone_of_node:
            raise ParameterError(f"--avatar {model.source}: humanoid: hips not mapped")
        self._k = {b: ours[b] for b in self.bone_of_node.values()}
        corr = avatar_rest_corrections(model)
        self._tpose_rot = {
            n: corr[b].T @ model.rest_global[n][:3, :3] for n, b in self.bone_of_node.items()
        }
        rest = rest_positions(skel)
        our_hips = (rest[0, 1] - rest[:, 1].min()) * self.scale
        hips = model.humanoid["Hips"]
        rest_skin = model.rest_global[model.skin_node] @ model.skin_ibm
        bones_y = model.rest_global[list(model.humanoid.values()), 1, 3]
        # the floor under the rest pose: the lowest vertex or humanoid bone (a file may
        # have no mesh on the feet)
        self.avatar_floor = float(min(skin_positions(model, rest_skin)[:, 1].min(), bones_y.min()))
        av_hips = model.rest_global[hips][1, 3] - self.avatar_floor
        self.hip_ratio = float(av_hips / our_hips) if our_hips > 1e-6 and av_hips > 1e-6 else 1.0
        self._order = model.order
        self.globals = model.rest_global.copy()
        # soles: each foot / toe bone's height above the floor at rest, ours and the avatar's
        feet = [b for b in ("LeftFoot", "RightFoot", "LeftToes", "RightToes") if b in self._k]
        self._our_feet = [self.retarget.joints[self._k[b]] for b in feet]
        self._our_sole = np.array(
            [(rest[j, 1] - rest[:, 1].min()) * self.scale for j in self._our_feet]
        )
        self._av_feet = [model.humanoid[b] for b in feet]
        self._av_sole = np.array(
            [model.rest_global[n][1, 3] - self.avatar_floor for n in self._av_feet]
        )

    def pose(
        self,
        root_pos: np.ndarray,
        angles: np.ndarray,
        fk: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """The avatar's node global matrices (N, 4, 4) for one pose of ours (metres).
        ``fk``: the pose's :func:`forward_kinematics` (positions (1, J, 3), rotations
        (1, J, 3, 3)) when the caller has it already (the renderer does)."""
        sk, m = self.skel, self.model
        gpos, grot = fk or forward_kinematics(
            sk,
            np.asarray(root_pos, float).reshape(1, 3),
            np.asarray(angles, float).reshape(1, sk.n_joints, 3),
        )
        q = grot[0][self.retarget.joints] @ self.retarget.correction
        hips_m = gpos[0, 0] * self.scale
        g = self.globals
        for n in self._order:
            par = m.node_parent[n]
            g[n] = m.rest_local[n] if par < 0 else g[par] @ m.rest_local[n]
            b = self.bone_of_node.get(n)
            if b is None:
                continue
            g[n, :3, :3] = q[self._k[b]] @ self._tpose_rot[n]
            if b == "Hips":
                g[n, :3, 3] = hips_m  # travel as ours; the height is set below
                g[n, 1, 3] = hips_m[1] * self.hip_ratio + self.avatar_floor
        if self._av_feet:  # the avatar's lowest sole where ours is: contacts stay contacts
            ours = float((gpos[0, self._our_feet, 1] * self.scale - self._our_sole).min())
            theirs = float((g[self._av_feet, 1, 3] - self._av_sole).min())
            g[:, 1, 3] += ours - (theirs - self.avatar_floor)
        return g

    def skin_matrices(
        self,
        root_pos: np.ndarray,
        angles: np.ndarray,
        fk: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """Skinning matrices (S, 4, 4) ``G_node(s) @ IBM_s`` for one pose (``fk``: see
        :meth:`pose`)."""
        g = self.pose(root_pos, angles, fk)
        return g[self.model.skin_node] @ self.model.skin_ibm


def skin_positions(model: AvatarModel, mats: np.ndarray) -> np.ndarray:
    """Vertex positions (V, 3) skinned on the CPU (as the vertex shader does; for tests)."""
    v = np.c_[model.positions, np.ones(len(model.positions))]
    out = np.zeros((len(v), 4))
    for k in range(4):
        out += model.weights[:, k : k + 1] * np.einsum("vab,vb->va", mats[model.joints[:, k]], v)
    return out[:, :3]
