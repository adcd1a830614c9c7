"""The VMC pose solve in quaternions, vectorised over the bones (:class:`VmcSolver`).

:meth:`.vmc.VmcRetarget.solve_reference` is the definition: forward kinematics, then per
bone ``b`` (joint ``j``, humanoid parent joint ``p``, rest corrections ``C``)
``R_b = (G_p C_p)^-1 G_j C_j`` and ``p_b = (G_p C_p)^-1 (x_j - x_p)``, mirrored into
Unity's frame. When ``p`` is a skeleton ancestor of ``j`` (every mapping
:func:`~.humanoid.humanoid_map` makes), ``G_p^-1 G_j`` is the product of the local
rotations on the chain ``p -> c_1 -> ... -> c_m = j``, so no global transform is needed:

- rotation: ``q_b = U (conj(c_p) (q_c1 ... q_cm) c_j)`` with ``U`` the change to Unity's
  (x, y, z, w) (:data:`~.vmc.UNITY_QUAT`); the constant part is one 4x4 matrix per bone
  ``K_b = U L(conj c_p) R(c_j)``, so all bones are one batched matrix-vector product of
  ``K`` and the chain products (for most bones the chain is the joint itself);
- position: ``p_b = S C_p^T (o_c1 + R(q_c1) (o_c2 + R(q_c2) (... o_cm)))`` in metres:
  a constant for a one-joint chain, computed only for the longer chains (CMU's
  ``lButtock -> lThigh``, the ballroom arms under the neck);
- the Hips bone (no parent): ``K = U R(c_0)``, position ``(0, hip height, 0)``; the root
  is the floor point under the hips.

The tests check it against the reference on random poses of every skeleton family.
"""

from __future__ import annotations

import numpy as np

from learn2dance.realtime.motion.kinematics import Skeleton, matrix_to_quat
from learn2dance.realtime.outputs.local_quats import (
    qmul_matrix_left,
    qmul_matrix_right,
    shared_local_quaternions,
)

_MIRROR = np.array([-1.0, 1.0, 1.0])

#: (w, x, y, z) -> Unity's (x, y, z, w) of the mirrored rotation, ``(-x, y, z, -w)``
UNITY_QUAT = np.array(
    [[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0], [-1.0, 0.0, 0.0, 0.0]]
)


def skeleton_chain(skel: Skeleton, p: int, j: int) -> list[int] | None:
    """Joints below ``p`` down to ``j`` (``[c_1, ..., j]``), or None if ``p`` is not an
    ancestor of ``j``; ``p = -1``: the path from the root."""
    chain, i = [], j
    while i != p:
        if i < 0:
            return None
        chain.append(i)
        i = skel.parents[i]
    return chain[::-1]


def _rotation_tensor() -> np.ndarray:
    """``W`` (4, 4, 3, 3) with ``R(q) = sum_kl q_k q_l W_kl`` for unit quaternions (w, x,
    y, z): the polarisation of the homogeneous quadratic rotation formula."""

    def r2(q: np.ndarray) -> np.ndarray:  # the rotation of q times |q|^2
        w, x, y, z = q
        return np.array(
            [
                [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
            ]
        )

    eye = np.eye(4)
    return np.array(
        [[(r2(eye[k] + eye[m]) - r2(eye[k] - eye[m])) / 4 for m in range(4)] for k in range(4)]
    )


_ROT = _rotation_tensor()
#: ``(a b)_i = sum_kj a_k _QMUL[k, i, j] b_j``
_QMUL = np.array([qmul_matrix_left(np.eye(4)[k]) for k in range(4)])


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors (N, 3) rotated by unit quaternions (N, 4) (w, x, y, z)."""
    return np.einsum("nk,nl,klij,nj->ni", q, q, _ROT, v)


def qprod(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternion products ``a b`` of (N, 4) arrays, in one call."""
    return np.einsum("nk,kij,nj->ni", a, _QMUL, b)


class VmcSolver:
    """Fast :meth:`~.vmc.VmcRetarget.solve` for mappings whose humanoid parents are
    skeleton ancestors. ``ok`` is False when the mapping has another shape (the caller
    then uses the reference).

    skel; joints : the sent joints in Unity order; parent : their humanoid parent joints
    (-1 for Hips); correction : (B, 3, 3) rest corrections; scale : metres per unit."""

    def __init__(
        self,
        skel: Skeleton,
        joints: list[int],
        parent: list[int],
        correction: np.ndarray,
        scale: float,
    ) -> None:
        self.skeleton, self.scale = skel, float(scale)
        self.local = shared_local_quaternions(skel)
        chains = [skeleton_chain(skel, p, j) for p, j in zip(parent, joints, strict=True)]
        self.ok = joints[:1] == [0] and all(
            c is not None and (p >= 0 or j == 0)
            for c, p, j in zip(chains, parent, joints, strict=True)
        )
        if not self.ok:
            return
        row = {j: k for k, j in enumerate(joints)}
        cq = matrix_to_quat(correction)  # (B, 4)
        conj = np.array([1.0, -1.0, -1.0, -1.0])
        cp = np.array([cq[row[p]] if p >= 0 else [1.0, 0, 0, 0] for p in parent])
        self.k = UNITY_QUAT @ qmul_matrix_left(cp * conj) @ qmul_matrix_right(cq)  # (B, 4, 4)
        self.last = np.array(joints, np.intp)
        # one-joint chains: lq_b = K_b M_j t_j, all bones one matrix (B * 4, J * 8)
        b = len(joints)
        self.a = np.zeros((4 * b, 8 * skel.n_joints))
        for k, (j, c) in enumerate(zip(joints, chains, strict=True)):
            if len(c) == 1:
                self.a[4 * k : 4 * k + 4, 8 * j : 8 * j + 8] = self.k[k] @ self.local.m[j]
        # positions of the one-joint chains: S C_p^T o_j (metres); Hips: set per frame
        cp_t = np.array([correction[row[p]].T if p >= 0 else np.eye(3) for p in parent])
        self.pos = np.einsum("bij,bj->bi", cp_t, skel.offsets[self.last]) * self.scale * _MIRROR
        self.pos[0] = 0.0
        long_rows = [k for k, c in enumerate(chains) if k > 0 and len(c) > 1]
        self.long_rows = np.array(long_rows, np.intp)
        m = max((len(chains[k]) for k in long_rows), default=0)
        pad = skel.n_joints  # the identity quaternion / zero offset appended per frame
        self.long_idx = np.array(
            [chains[k] + [pad] * (m - len(chains[k])) for k in long_rows], np.intp
        ).reshape(len(long_rows), m)
        self.long_a = cp_t[self.long_rows] * (self.scale * _MIRROR)[None, :, None]
        self.root_offset = skel.offsets[0].copy()
        self._qx = np.zeros((skel.n_joints + 1, 4))
        self._qx[-1, 0] = 1.0  # the identity quaternion that pads the chains
        self.offsets_x = np.vstack([skel.offsets, np.zeros((1, 3))])

    def solve(self, root_pos: np.ndarray, angles: np.ndarray):
        """As :meth:`~.vmc.VmcRetarget.solve`: (root p, root q, local p (B, 3), local q
        (B, 4) Unity xyzw, w >= 0)."""
        root = np.zeros(3)
        bones = np.zeros((self.pos.shape[0], 7))
        bones[:, :3] = self.pos
        self.write(root_pos, angles, root, bones)
        return root, np.array([0.0, 0.0, 0.0, 1.0]), bones[:, :3], bones[:, 3:]

    def write(
        self,
        root_pos: np.ndarray,
        angles: np.ndarray,
        root: np.ndarray,
        bones: np.ndarray,
        key: tuple | None = None,
    ) -> None:
        """The solve written in place: ``root`` (3,) the root position, ``bones`` (B, 7)
        local position and rotation (x, y, z, w) per bone. The positions of one-joint
        chains are constants that ``bones[:, :3]`` must already hold (:attr:`pos`); ``key``
        identifies the frame (:class:`~.local_quats.LocalQuaternions`)."""
        lq = (self.a @ self.local.terms(angles, key)).reshape(-1, 4)
        if self.long_rows.size:
            q = self.local(angles, key)
            self._qx[:-1] = q
            qs = self._qx[self.long_idx]  # (n, m, 4)
            prod = qs[:, 0]
            for i in range(1, qs.shape[1]):
                prod = qprod(prod, qs[:, i])
            v = self.offsets_x[self.long_idx[:, -1]]  # the last joint's rotation moves nothing
            for i in range(qs.shape[1] - 2, -1, -1):
                v = self.offsets_x[self.long_idx[:, i]] + rotate(qs[:, i], v)
            lq[self.long_rows] = (self.k[self.long_rows] @ prod[:, :, None])[:, :, 0]
            bones[self.long_rows, :3] = (self.long_a @ v[:, :, None])[:, :, 0]
        lq *= np.copysign(1.0, lq[:, 3:])  # canonical: w >= 0
        bones[:, 3:] = lq
        r = root_pos[0] + self.root_offset[0], root_pos[1] + self.root_offset[1]
        bones[0, 1] = r[1] * self.scale
        root[0] = -r[0] * self.scale
        root[2] = (root_pos[2] + self.root_offset[2]) * self.scale
