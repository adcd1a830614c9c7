"""The grounder as plain numpy and Python scalars: the implementation of
``learn2dance.realtime.motion.grounding`` before its arithmetic was compiled
(``grounding_kernels``), kept as the reference the compiled grounder is checked against
(tests/realtime/motion/test_grounding.py). Not used by the package.

What it computes, step by step, is described in ``grounding``'s module docstring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.grounding import (
    GroundingSettings,
    Leg,
    _metres_per_unit,
    find_legs,
)
from learn2dance.realtime.motion.kinematics import (
    Skeleton,
    euler_to_matrix,
    forward_kinematics,
)

GRAVITY_MPS2 = 9.81


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix (3, 3) by ``angle`` (radians) about the unit ``axis``."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    t = 1 - c
    return np.array(
        [
            [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
            [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
            [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
        ]
    )


_Vec = list[float]


def _norm(v) -> float:
    return math.sqrt(float(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]))


def _sub(u, v) -> _Vec:
    return [u[0] - v[0], u[1] - v[1], u[2] - v[2]]


def _cross(u, v) -> _Vec:
    return [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]


def _unit(v) -> _Vec:
    n = _norm(v)
    return [v[0] / n, v[1] / n, v[2] / n] if n > 1e-12 else list(v)


def _angle(u, v) -> float:
    a, b = _unit(u), _unit(v)
    return math.acos(max(-1.0, min(1.0, a[0] * b[0] + a[1] * b[1] + a[2] * b[2])))


def two_bone_ik(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, t: np.ndarray, bend_axis: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (about ``a``, about ``b``) that move the chain a-b-c so that c reaches
    ``t`` (as near as the bone lengths allow), keeping the bend plane; ``bend_axis`` is used
    when the chain is straight. The upper bone's new global rotation is ``ra @ G_a``, the
    lower one's ``ra @ rb @ G_b``. Scalar arithmetic (twice per frame on the live path)."""
    a, b, c, t = (x.tolist() for x in (a, b, c, t))
    ab, cb, ca, ta = _sub(b, a), _sub(c, b), _sub(c, a), _sub(t, a)
    lab, lcb = _norm(ab), _norm(cb)
    lat = min(max(_norm(ta), 1e-6), (lab + lcb) * 0.9999)
    ac_ab_0 = _angle(ca, ab)
    ba_bc_0 = _angle(_sub(a, b), cb)
    ac_at_0 = _angle(ca, ta)
    cos1 = (lcb * lcb - lab * lab - lat * lat) / (-2 * lab * lat)
    cos2 = (lat * lat - lab * lab - lcb * lcb) / (-2 * lab * lcb)
    ac_ab_1 = math.acos(max(-1.0, min(1.0, cos1)))
    ba_bc_1 = math.acos(max(-1.0, min(1.0, cos2)))
    axis0 = _cross(ca, ab)
    axis0 = _unit(axis0) if _norm(axis0) > 1e-9 else _unit(bend_axis.tolist())
    r0 = axis_angle_matrix(axis0, ac_ab_1 - ac_ab_0)
    rb = axis_angle_matrix(axis0, ba_bc_1 - ba_bc_0)
    axis1 = _cross(ca, ta)
    r2 = axis_angle_matrix(_unit(axis1), ac_at_0) if _norm(axis1) > 1e-12 else np.eye(3)
    return r2 @ r0, rb


def leg_chain(skel: Skeleton, legs: list[Leg]) -> list[int]:
    """The joints grounding needs, in skeleton order: each leg's joints and foot points
    and all their ancestors (the root, the pelvis, the hip's parent)."""
    need: set[int] = set()
    for leg in legs:
        for j in (leg.hip, leg.knee, leg.ankle, *leg.points):
            while j >= 0 and j not in need:
                need.add(j)
                j = skel.parents[j]
    return sorted(need)


class LegFK:
    """Forward kinematics of one pose over the joints of :func:`leg_chain` only: their
    positions and global rotations equal :func:`forward_kinematics`'s (the same
    operations); the other joints' rows are left at zero. A few joints per frame
    instead of the whole skeleton is most of the grounder's cost saved."""

    def __init__(self, skel: Skeleton, joints: list[int]):
        if any(skel.parents[j] >= j for j in joints):
            raise ParameterError("grounding: the skeleton lists a joint before its parent")
        self.skel = skel
        self.joints = joints
        idx = np.asarray(joints)
        self.groups = [
            (order, idx[[skel.orders[j] == order for j in joints]])
            for order in sorted({skel.orders[j] for j in joints})
        ]
        self.pos = np.zeros((skel.n_joints, 3))
        self.grot = np.zeros((skel.n_joints, 3, 3))
        self.loc = np.zeros((skel.n_joints, 3, 3))

    def __call__(self, root: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (J, 3) and global rotations (J, 3, 3) (fresh arrays)."""
        loc, off, parents = self.loc, self.skel.offsets, self.skel.parents
        for order, idx in self.groups:
            loc[idx] = euler_to_matrix(angles[idx], order)
        grot, gpos = self.grot.copy(), self.pos.copy()
        for i in self.joints:
            p = parents[i]
            if p < 0:
                grot[i] = loc[i]
                gpos[i] = root + off[i]
            else:
                grot[i] = grot[p] @ loc[i]
                gpos[i] = gpos[p] + grot[p] @ off[i]
        return gpos, grot


_AX = {"X": 0, "Y": 1, "Z": 2}


def _euler_one(r: np.ndarray, order: str) -> list[float]:
    """:func:`~.kinematics.matrix_to_euler` of one matrix, in scalar arithmetic
    (degrees, as a list)."""
    m = r.tolist()
    i, j, k = (_AX[c] for c in order)
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    b = math.asin(max(-1.0, min(1.0, sign * m[i][k])))
    if math.cos(b) < 1e-8:
        a, c = math.atan2(sign * m[k][j], m[j][j]), 0.0
    else:
        a, c = math.atan2(-sign * m[j][k], m[k][k]), math.atan2(-sign * m[i][j], m[i][i])
    return [math.degrees(a), math.degrees(b), math.degrees(c)]


def nearest_euler(r: np.ndarray, order: str, prev: np.ndarray) -> np.ndarray:
    """Euler angles (3,) of rotation ``r`` in ``order``, on the branch (of the two
    Tait-Bryan solutions, each +-360) nearest the angles ``prev``. Scalar arithmetic:
    it runs three times per leg and frame on the live path."""
    e = _euler_one(r, order)
    q = [float(x) for x in prev]
    best, cost = e, math.inf
    for cand in (e, [e[0] + 180.0, 180.0 - e[1], e[2] + 180.0]):
        c = [x + 360.0 * round((p - x) / 360.0) for x, p in zip(cand, q, strict=True)]
        d = abs(c[0] - q[0]) + abs(c[1] - q[1]) + abs(c[2] - q[2])
        if d < cost:
            best, cost = c, d
    return np.array(best)


@dataclass
class _LegState:
    lock: np.ndarray | None = None  # locked ankle position (units)
    fade: np.ndarray = field(default_factory=lambda: np.zeros(3))  # released correction
    fade_w: float = 0.0
    prev_ankle: np.ndarray | None = None
    contact: bool = False
    corr: np.ndarray = field(default_factory=lambda: np.zeros(3))  # IK target - ankle
    corr_v: np.ndarray = field(default_factory=lambda: np.zeros(3))  # its rate (units/s)
    anchor: np.ndarray | None = None  # released: where the foot was let go (units)
    rel_t: float = 0.0  # s since the release


def smootherstep(x: float) -> float:
    """``6x^5 - 15x^4 + 10x^3`` on [0, 1] (clipped): 0 -> 1 with zero first and second
    derivatives at both ends."""
    x = min(1.0, max(0.0, x))
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


#: a critically damped spring of rate omega is within 2 % (1.7 %) of its target after
#: 6 / omega (from rest)
_SETTLE = 6.0


def spring_step(
    x: np.ndarray, v: np.ndarray, target: np.ndarray, omega: float, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """One exact step of length ``dt`` of the critically damped spring
    ``x'' = -2 omega x' - omega^2 (x - target)`` (target held over the step):
    the new ``(x, v)``."""
    e = x - target
    b = v + omega * e
    k = math.exp(-omega * dt)
    return target + (e + b * dt) * k, (b - omega * (e + b * dt)) * k


class RootFollow:
    """Horizontal root travel from the planted feet (``GroundingSettings.root_follow``).

    The figure models generate the root's travel and the legs independently, so a locked
    foot fights the root: the IK bends the leg to reach the lock and the foot skates when
    the lock lets go. Here, while a foot is locked, the root's horizontal step of the frame
    is ``w (-d r) + (1 - w) d root``: ``r`` the locked ankle's horizontal position relative
    to the root in the pose (the leg pushing the body), ``d root`` the pose's own root step,
    ``w = root_follow x`` the locked feet's weight (each foot's weight rises to 1 over
    ``onset_s`` after its lock and falls back over ``release_s``, smootherstep; two locked
    feet average their pushes). The offset from the pose's root decays with
    ``follow_leak_s`` and is followed by a critically damped spring (``follow_s``). Causal, one call per frame; returns the offset (x, z) to add."""

    def __init__(self, cfg: GroundingSettings, fps: float) -> None:
        self.cfg, self.dt = cfg, 1.0 / fps
        self.shift = [0.0, 0.0]
        self.weight = [0.0, 0.0]
        self.prev_rel: list[tuple[float, float] | None] = [None, None]
        self.prev_root: tuple[float, float] | None = None
        self.out, self.out_v = [0.0, 0.0], [0.0, 0.0]  # the offset as followed (follow_s)

    def step(self, root: np.ndarray, ankles: np.ndarray, locked: list[bool]) -> np.ndarray:
        """The offset (x, z) for this frame's pose root ``root`` (3,) and ankles (2, 3)
        (positions of the pose, not yet shifted), given which feet are locked. Scalar
        arithmetic (once per frame on the live path)."""
        cfg, dt = self.cfg, self.dt
        rx, rz = float(root[0]), float(root[2])
        px = pz = wsum = 0.0
        for i in range(2):
            rate = dt / max(cfg.onset_s if locked[i] else cfg.release_s, dt)
            self.weight[i] = min(1.0, max(0.0, self.weight[i] + (rate if locked[i] else -rate)))
            w = smootherstep(self.weight[i])
            rel = (float(ankles[i][0]) - rx, float(ankles[i][2]) - rz)
            prev = self.prev_rel[i]
            if w > 0 and prev is not None:
                px -= w * (rel[0] - prev[0])
                pz -= w * (rel[1] - prev[1])
                wsum += w
            self.prev_rel[i] = rel
        sh = self.shift
        if self.prev_root is not None and wsum > 0:
            f = cfg.root_follow * min(1.0, wsum)
            sh[0] += f * (px / wsum - (rx - self.prev_root[0]))
            sh[1] += f * (pz / wsum - (rz - self.prev_root[1]))
        if cfg.follow_leak_s > 0:
            k = math.exp(-dt / cfg.follow_leak_s)
            sh[0], sh[1] = sh[0] * k, sh[1] * k
        self.prev_root = (rx, rz)
        if cfg.follow_s <= 0:
            return np.array(sh)
        # spring_step per axis, in scalars
        w = _SETTLE / cfg.follow_s
        k = math.exp(-w * dt)
        out, vel = self.out, self.out_v
        for i in range(2):
            e = out[i] - sh[i]
            b = vel[i] + w * e
            out[i] = sh[i] + (e + b * dt) * k
            vel[i] = (b - w * (e + b * dt)) * k
        return np.array(out)


class Grounder:
    """Causal grounding of one pose per frame at ``fps`` (see the module doc)."""

    def __init__(self, skel: Skeleton, fps: float, settings: GroundingSettings | None = None):
        if not fps > 0:
            raise ParameterError(f"grounding: fps must be > 0, got {fps}")
        self.skel = skel
        self.fps = float(fps)
        self.cfg = settings or GroundingSettings()
        self.legs = find_legs(skel, self.cfg.foot_fraction)
        self._fk = LegFK(skel, leg_chain(skel, self.legs))
        rest = forward_kinematics(skel, np.zeros((1, 3)), np.zeros((1, skel.n_joints, 3)))[0][0]
        self.unit_m = _metres_per_unit(skel, rest)
        self.contacts = [False, False]
        self.reset()

    def reset(self) -> None:
        """Forget all state (contacts, locks, flight)."""
        self._legs = [_LegState(), _LegState()]
        self._follow = RootFollow(self.cfg, self.fps) if self.cfg.root_follow > 0 else None
        self._prev_root_y: float | None = None
        self._prev_low: float | None = None
        self._air: tuple[float, float] | None = None  # (root height, vertical speed) in flight
        self._air_t = 0.0
        self._off: float | None = None  # the vertical correction of the last frame
        self.airborne = False
        self.contacts = [False, False]

    def step(self, root: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The grounded pose (root (3,), angles (J, 3)) of one frame."""
        root = np.array(root, float).reshape(3)
        angles = np.array(angles, float)
        pos, grot = self._fk(root, angles)
        low = float(min(pos[leg.points, 1].min() for leg in self.legs))
        dy = self._vertical(root[1], low)
        root[1] += dy
        pos[:, 1] += dy
        if self._follow is not None and self.cfg.lock_feet:
            locked = [st.lock is not None for st in self._legs]
            shift = self._follow.step(root, pos[[leg.ankle for leg in self.legs]], locked)
            root[[0, 2]] += shift
            pos[:, [0, 2]] += shift
        if self.cfg.lock_feet:
            for i, leg in enumerate(self.legs):
                self._foot(i, leg, pos, grot, angles)
        return root, angles

    def _vertical(self, root_y: float, low: float) -> float:
        """The vertical correction (units) of this frame: grounded, or ballistic in flight."""
        dt, u = 1.0 / self.fps, self.unit_m
        vy = 0.0 if self._prev_root_y is None else (root_y - self._prev_root_y) * self.fps * u
        dlow = 0.0 if self._prev_low is None else (low - self._prev_low) * self.fps * u
        self._prev_root_y, self._prev_low = root_y, low
        if self._air is None and vy > self.cfg.takeoff_mps and dlow > 0.5 * self.cfg.takeoff_mps:
            self._air, self._air_t = (root_y - low + vy * dt / u, vy), 0.0
        if self._air is not None:
            y, v = self._air
            self._air_t += dt
            landing = (y - (root_y - low)) <= 0 and v < 0
            if landing or self._air_t > self.cfg.max_flight_s:
                self._air = None
            else:
                self._air = (y + v * dt / u, v - GRAVITY_MPS2 * dt)
                self.airborne = True
                self._off = None
                return y - root_y
        self.airborne = False
        target = -low
        if self._off is None or self.cfg.settle_s <= 0 or target >= self._off:
            self._off = target
        else:
            self._off += (1.0 - math.exp(-dt / self.cfg.settle_s)) * (target - self._off)
        return self._off

    def _foot(
        self, i: int, leg: Leg, pos: np.ndarray, grot: np.ndarray, angles: np.ndarray
    ) -> None:
        """Contact detection and the foot lock of one leg (angles changed in place)."""
        st, cfg, u = self._legs[i], self.cfg, self.unit_m
        ankle = pos[leg.ankle].copy()
        h = float(pos[leg.points, 1].min()) * u
        sp = 0.0 if st.prev_ankle is None else math.hypot(*(ankle - st.prev_ankle)[[0, 2]])
        st.prev_ankle = ankle
        contact = (not self.airborne) and h < cfg.contact_m and sp * self.fps * u < cfg.contact_mps
        if cfg.onset_s <= 0:
            target = self._snap_target(st, ankle, h, contact)
        else:
            target = self._spring_target(st, ankle, h, contact)
        self.contacts[i] = st.lock is not None
        if target is None or _norm(target - ankle) < 1e-6:
            return
        self._solve(leg, pos, grot, angles, target)

    def _snap_target(
        self, st: _LegState, ankle: np.ndarray, h: float, contact: bool
    ) -> np.ndarray | None:
        """``onset_s = 0``: the lock takes the foot at once; a release fades linearly."""
        cfg, u = self.cfg, self.unit_m
        if contact and st.lock is None:
            st.lock = ankle.copy()
        if st.lock is not None and (not contact or _norm(st.lock - ankle) * u > cfg.max_drift_m):
            st.fade, st.fade_w = st.lock - ankle, 1.0
            st.lock = None
        if st.lock is not None:
            # locked on the floor plane: x, z held, the foot's lowest point on y = 0
            return np.array([st.lock[0], ankle[1] - h / u, st.lock[2]])
        if st.fade_w > 0:
            st.fade_w = max(0.0, st.fade_w - 1.0 / max(1.0, cfg.release_s * self.fps))
            return ankle + st.fade_w * st.fade
        return None

    def _spring_target(
        self, st: _LegState, ankle: np.ndarray, h: float, contact: bool
    ) -> np.ndarray | None:
        """Locked: the correction follows the lock as a critically damped spring, the lock
        put where the foot's output comes to rest with zero acceleration at onset (the
        current output minus ``2 corr_v / omega``, x and z). Released: the foot is
        blended from where it was let go (``anchor``) back to the pose with a
        smootherstep over ``release_s`` (position, velocity and acceleration continuous)."""
        cfg, u, dt = self.cfg, self.unit_m, 1.0 / self.fps
        w_on = _SETTLE / cfg.onset_s
        if contact and st.lock is None:
            st.lock = ankle + st.corr - 2.0 * st.corr_v / w_on
            st.lock[1] = ankle[1]
            st.anchor = None
        if st.lock is not None and (not contact or _norm(st.lock - ankle) * u > cfg.max_drift_m):
            st.lock, st.anchor, st.rel_t = None, ankle + st.corr, 0.0
        prev = st.corr.copy()
        if st.lock is not None:
            goal = np.array([st.lock[0] - ankle[0], -h / u, st.lock[2] - ankle[2]])
            st.corr, st.corr_v = spring_step(st.corr, st.corr_v, goal, w_on, dt)
            return ankle + st.corr
        if st.anchor is None:
            return None
        st.rel_t += dt
        w = 1.0 - smootherstep(st.rel_t / max(cfg.release_s, dt))
        st.corr = w * (st.anchor - ankle)
        st.corr_v = (st.corr - prev) / dt
        if w <= 0.0:
            st.anchor, st.corr[:], st.corr_v[:] = None, 0.0, 0.0
            return None
        return ankle + st.corr

    def _solve(
        self, leg: Leg, pos: np.ndarray, grot: np.ndarray, angles: np.ndarray, target: np.ndarray
    ) -> None:
        """Two-bone IK of hip and knee to put the ankle on ``target``; the ankle keeps its
        global rotation. Writes the three joints' angles."""
        sk = self.skel
        g_hip, g_knee, g_ankle = grot[leg.hip], grot[leg.knee], grot[leg.ankle]
        ra, rb = two_bone_ik(pos[leg.hip], pos[leg.knee], pos[leg.ankle], target, g_hip[:, 0])
        g_hip_new = ra @ g_hip
        g_knee_new = ra @ rb @ g_knee
        parent = sk.parents[leg.hip]
        g_par = grot[parent] if parent >= 0 else np.eye(3)
        for j, local in (
            (leg.hip, g_par.T @ g_hip_new),
            (leg.knee, g_hip_new.T @ g_knee_new),
            (leg.ankle, g_knee_new.T @ g_ankle),
        ):
            angles[j] = nearest_euler(local, sk.orders[j], angles[j])
