"""Local joint quaternions of one pose frame, fast: the shared first step of the OSC and
VMC encoders (see :mod:`.osc`, :mod:`.vmc`).

A joint's Euler angles ``(a0, a1, a2)`` in order ``"ABC"`` (kinematics glossary:
``R = R_A(a0) R_B(a1) R_C(a2)``) give the quaternion product ``q = q_A q_B q_C`` with
``q_K(a) = cos(a/2) + sin(a/2) e_K``. Expanded, ``q`` is a fixed linear map of the 8
products ``t = (c0 | s0) (c1 | s1) (c2 | s2)`` of the half-angle cosines and sines:
``q = M_j t`` with a constant ``(4, 8)`` matrix ``M_j`` per joint (signs and places of the
products of basis quaternions). :class:`LocalQuaternions` precomputes ``M`` for a
skeleton, so one frame costs a handful of numpy calls whatever the joint count (no
rotation matrices, no per-joint Python loop).

:func:`qmul_matrix_left` / :func:`qmul_matrix_right` give the 4x4 matrices of
``q -> a q`` and ``q -> q b``, with which the VMC solve folds its constant rest
corrections and the change to Unity's frame into one matrix per bone.

Quaternions are (w, x, y, z), as everywhere in learn2dance; the result is canonical
(``w >= 0``) and unit.
"""

from __future__ import annotations

import numpy as np

from learn2dance.realtime.motion.kinematics import Skeleton

_AXES = {"X": 1, "Y": 2, "Z": 3}


def _basis_product(i: int, j: int) -> tuple[int, float]:
    """The product of basis quaternions ``e_i e_j`` (0 = 1, 1..3 = i, j, k) as
    (index, sign)."""
    if i == 0:
        return j, 1.0
    if j == 0:
        return i, 1.0
    if i == j:
        return 0, -1.0
    k = 6 - i - j  # the third imaginary unit
    return k, 1.0 if (j - i) % 3 == 1 else -1.0  # ij = k, jk = i, ki = j; reversed: -


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternion products ``a b`` of (..., 4) arrays (w, x, y, z)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def qmul_matrix_left(a: np.ndarray) -> np.ndarray:
    """The (..., 4, 4) matrices ``L(a)`` with ``L(a) q = a q``."""
    eye = np.eye(4)
    return np.stack([qmul(a, eye[k]) for k in range(4)], axis=-1)


def qmul_matrix_right(b: np.ndarray) -> np.ndarray:
    """The (..., 4, 4) matrices ``R(b)`` with ``R(b) q = q b``."""
    eye = np.eye(4)
    return np.stack([qmul(eye[k], b) for k in range(4)], axis=-1)


def euler_product_matrices(orders: list[str]) -> np.ndarray:
    """``M`` (J, 4, 8): ``q_j = M_j t_j`` with ``t_j`` the 8 half-angle products in the
    order ``(c0 c1 c2, c0 c1 s2, c0 s1 c2, c0 s1 s2, s0 c1 c2, ..., s0 s1 s2)``."""
    m = np.zeros((len(orders), 4, 8))
    for j, order in enumerate(orders):
        ax = [_AXES[c] for c in order]
        for n in range(8):
            bits = ((n >> 2) & 1, (n >> 1) & 1, n & 1)  # 1 = the sine term of factor k
            idx, sign = 0, 1.0
            for k in range(3):
                idx, s = _basis_product(idx, ax[k] if bits[k] else 0)
                sign *= s
            m[j, idx, n] = sign
    return m


class LocalQuaternions:
    """Euler angles (J, 3) degrees -> local quaternions (J, 4) (w, x, y, z), w >= 0.

    Equal to ``matrix_to_quat(local_matrices(skel, angles))`` (tested). :meth:`terms`
    gives the (J * 8,) half-angle products ``t``; then ``q = M t`` with the constant
    block-diagonal ``M`` (J * 4, J * 8) (:attr:`m_flat`), so any fixed linear map of the
    quaternions (the VMC solve's) is one matrix-vector product with ``t``.

    ``key``: callers that convert the same frame more than once (the OSC and the VMC
    sink of one show share an instance, :func:`shared_local_quaternions`) pass the
    frame's (index, time); the same key and the same angles array object return the
    results kept from the first call. Without a key every call computes."""

    def __init__(self, skel: Skeleton) -> None:
        self.n_joints = n = skel.n_joints
        self.m = euler_product_matrices(list(skel.orders))
        self.m_flat = np.zeros((4 * n, 8 * n))
        for j in range(n):
            self.m_flat[4 * j : 4 * j + 4, 8 * j : 8 * j + 8] = self.m[j]
        self._key: tuple | None = None
        self._t = np.zeros(8 * n)
        self._q: np.ndarray | None = None

    def terms(self, angles_deg: np.ndarray, key: tuple | None = None) -> np.ndarray:
        """The half-angle products ``t`` (J * 8,) of the angles (J, 3) degrees."""
        if key is not None and self._key is not None and self._key == (key, id(angles_deg)):
            return self._t
        a = np.asarray(angles_deg, float).reshape(self.n_joints, 3)
        cs = np.cos(a[:, :, None] * (np.pi / 360.0) - _COS_SIN)  # (J, 3, 2): cos, sin
        p = cs[:, 0, :, None] * cs[:, 1, None, :]
        t = (p.reshape(self.n_joints, 4, 1) * cs[:, 2, None, :]).reshape(-1)
        # the array is kept with the key, so its id cannot be reused while cached
        self._key = None if key is None else (key, id(angles_deg))
        self._keep = angles_deg
        self._t, self._q = t, None
        return t

    def __call__(self, angles_deg: np.ndarray, key: tuple | None = None) -> np.ndarray:
        t = self.terms(angles_deg, key)
        q = self._q
        if q is None:
            q = (self.m_flat @ t).reshape(self.n_joints, 4)
            q *= np.copysign(1.0, q[:, :1])  # canonical: w >= 0
            self._q = q
        return q


#: cos(h - 0) = cos h, cos(h - pi/2) = sin h
_COS_SIN = np.array([0.0, np.pi / 2])


_SHARED: dict[int, tuple[Skeleton, LocalQuaternions]] = {}


def shared_local_quaternions(skel: Skeleton) -> LocalQuaternions:
    """The :class:`LocalQuaternions` of ``skel`` shared by every sink of a show (a few
    skeletons are kept, the oldest forgotten)."""
    hit = _SHARED.get(id(skel))
    if hit is not None and hit[0] is skel:
        return hit[1]
    if len(_SHARED) >= 8:
        _SHARED.clear()
    lq = LocalQuaternions(skel)
    _SHARED[id(skel)] = (skel, lq)
    return lq
