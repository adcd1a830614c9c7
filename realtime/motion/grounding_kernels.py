"""The arithmetic of :mod:`.grounding`, compiled (numba ``njit``, cached on disk): forward
kinematics of the leg chain, root height and flight, contacts, the foot lock's spring
and release blend, two-bone IK and the Euler branch, one call per frame
(:func:`ground_step`). Scalar loops over a few joints: the per-call overhead of numpy on
3 x 3 matrices (microseconds each) was most of the grounder's cost.

Nothing here allocates: the state, the settings and the skeleton are flat arrays made
once by :class:`~.grounding.Grounder`, the intermediate matrices live in a work array.

**State** (float64, :data:`N_STATE`): the grounder's fields at ``S_*``, then per leg
:data:`LEG_STRIDE` values at ``L_*`` (``nan`` = none, where the Python state was None).
**Settings** (float64): ``C_*``. **Legs** (int64, (2, 3)): hip, knee, ankle; **points**
(int64, (2, P), -1 padded): each leg's foot points.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

GRAVITY_MPS2 = 9.81
#: a critically damped spring of rate omega is within 2 % (1.7 %) of its target after
#: 6 / omega (from rest)
SETTLE = 6.0

# grounder state
S_PREV_ROOT_Y, S_PREV_LOW, S_AIR_Y, S_AIR_V, S_AIR_T, S_OFF, S_AIRBORNE = range(7)
S_LEGS = 8
# per-leg state (offsets from S_LEGS + leg * LEG_STRIDE); L_AIR_ON-like flags: nan = none
L_LOCK, L_FADE, L_FADE_W, L_PREV, L_CORR, L_CORR_V, L_ANCHOR, L_REL_T, L_CONTACT = (
    0,
    3,
    6,
    7,
    10,
    13,
    16,
    19,
    20,
)
LEG_STRIDE = 21
# root follow (after the legs): the offset as built up (x, z), each foot's weight, each
# ankle's previous position relative to the root (x, z; nan = none), the previous root
# (x, z; nan = none), the offset as followed by the spring and its rate
S_F_SHIFT = S_LEGS + 2 * LEG_STRIDE
S_F_WEIGHT = S_F_SHIFT + 2
S_F_REL = S_F_WEIGHT + 2
S_F_ROOT = S_F_REL + 4
S_F_OUT = S_F_ROOT + 2
S_F_OUT_V = S_F_OUT + 2
N_STATE = S_F_OUT_V + 2
# settings
(
    C_CONTACT_M,
    C_CONTACT_MPS,
    C_TAKEOFF_MPS,
    C_MAX_FLIGHT_S,
    C_MAX_DRIFT_M,
    C_ONSET_S,
    C_RELEASE_S,
    C_LOCK_FEET,
    C_SETTLE_S,
    C_FPS,
    C_UNIT_M,
    C_ROOT_FOLLOW,
    C_FOLLOW_LEAK_S,
    C_FOLLOW_S,
) = range(14)
N_SETTINGS = 14
#: work matrices (3, 3) of :func:`ground_step`
N_WORK = 12


def new_state() -> np.ndarray:
    """A fresh grounder state: nothing locked, no previous frame, on the floor."""
    s = np.zeros(N_STATE)
    for k in (S_PREV_ROOT_Y, S_PREV_LOW, S_AIR_Y, S_OFF):
        s[k] = np.nan
    for leg in range(2):
        b = S_LEGS + leg * LEG_STRIDE
        s[b + L_LOCK] = s[b + L_PREV] = s[b + L_ANCHOR] = np.nan
    s[S_F_REL : S_F_ROOT + 2] = np.nan
    return s


# ---------------------------------------------------------------- 3-vectors, 3 x 3
@njit(cache=True)
def _norm(x: float, y: float, z: float) -> float:
    return math.sqrt(x * x + y * y + z * z)


@njit(cache=True)
def _unit(x: float, y: float, z: float) -> tuple[float, float, float]:
    n = _norm(x, y, z)
    if n > 1e-12:
        return x / n, y / n, z / n
    return x, y, z


@njit(cache=True)
def _angle(u: tuple, v: tuple) -> float:
    a0, a1, a2 = _unit(u[0], u[1], u[2])
    b0, b1, b2 = _unit(v[0], v[1], v[2])
    return math.acos(max(-1.0, min(1.0, a0 * b0 + a1 * b1 + a2 * b2)))


@njit(cache=True)
def _matmul(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out = a @ b (out must not be a or b)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@njit(cache=True)
def _matmul_tn(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out = a.T @ b."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[0, i] * b[0, j] + a[1, i] * b[1, j] + a[2, i] * b[2, j]


@njit(cache=True)
def axis_angle_matrix(axis: tuple, angle: float, out: np.ndarray) -> None:
    """``out`` (3, 3) = the rotation by ``angle`` (radians) about the unit ``axis``."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    t = 1 - c
    out[0, 0], out[0, 1], out[0, 2] = t * x * x + c, t * x * y - s * z, t * x * z + s * y
    out[1, 0], out[1, 1], out[1, 2] = t * x * y + s * z, t * y * y + c, t * y * z - s * x
    out[2, 0], out[2, 1], out[2, 2] = t * x * z - s * y, t * y * z + s * x, t * z * z + c


@njit(cache=True)
def _axis_rotation(axis: int, deg: float, out: np.ndarray) -> None:
    """``out`` = :func:`~.kinematics.axis_rotation` (axis 0, 1, 2 = X, Y, Z; degrees)."""
    a = deg * (math.pi / 180.0)
    c, s = math.cos(a), math.sin(a)
    out[:, :] = 0.0
    j, k = (axis + 1) % 3, (axis + 2) % 3
    out[axis, axis] = 1.0
    out[j, j] = c
    out[k, k] = c
    out[j, k] = -s
    out[k, j] = s


@njit(cache=True)
def _euler_matrix(ang: np.ndarray, axes: np.ndarray, work: np.ndarray, out: np.ndarray) -> None:
    """``out`` = :func:`~.kinematics.euler_to_matrix` of one joint (``work``: 3 matrices)."""
    _axis_rotation(axes[0], ang[0], work[0])
    _axis_rotation(axes[1], ang[1], work[1])
    _matmul(work[0], work[1], work[2])
    _axis_rotation(axes[2], ang[2], work[0])
    _matmul(work[2], work[0], out)


# ---------------------------------------------------------------- FK, IK, Euler
@njit(cache=True)
def leg_fk(
    root: np.ndarray,
    angles: np.ndarray,
    parents: np.ndarray,
    offsets: np.ndarray,
    axes: np.ndarray,
    chain: np.ndarray,
    pos: np.ndarray,
    grot: np.ndarray,
    work: np.ndarray,
) -> None:
    """Positions ``pos`` (J, 3) and global rotations ``grot`` (J, 3, 3) of the ``chain``
    joints (parents first) as :func:`~.kinematics.forward_kinematics` gives them; the
    other rows are left as they are."""
    for i in chain:
        p = parents[i]
        if p < 0:
            _euler_matrix(angles[i], axes[i], work, grot[i])
            for c in range(3):
                pos[i, c] = root[c] + offsets[i, c]
        else:
            _euler_matrix(angles[i], axes[i], work, work[3])
            _matmul(grot[p], work[3], grot[i])
            g, o = grot[p], offsets[i]
            for c in range(3):
                pos[i, c] = pos[p, c] + (g[c, 0] * o[0] + g[c, 1] * o[1] + g[c, 2] * o[2])


@njit(cache=True)
def two_bone_ik(
    a: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    t: np.ndarray,
    bend: tuple,
    ra: np.ndarray,
    rb: np.ndarray,
    work: np.ndarray,
) -> None:
    """World rotations ``ra`` (about ``a``) and ``rb`` (about ``b``) that move the chain
    a-b-c so that c reaches ``t`` (as near as the bone lengths allow), keeping the bend
    plane; ``bend`` (an axis) is used when the chain is straight. ``work``: 2 matrices."""
    ab = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
    cb = (c[0] - b[0], c[1] - b[1], c[2] - b[2])
    ca = (c[0] - a[0], c[1] - a[1], c[2] - a[2])
    ta = (t[0] - a[0], t[1] - a[1], t[2] - a[2])
    lab, lcb = _norm(ab[0], ab[1], ab[2]), _norm(cb[0], cb[1], cb[2])
    lat = min(max(_norm(ta[0], ta[1], ta[2]), 1e-6), (lab + lcb) * 0.9999)
    ac_ab_0 = _angle(ca, ab)
    ba_bc_0 = _angle((a[0] - b[0], a[1] - b[1], a[2] - b[2]), cb)
    ac_at_0 = _angle(ca, ta)
    cos1 = (lcb * lcb - lab * lab - lat * lat) / (-2 * lab * lat)
    cos2 = (lat * lat - lab * lab - lcb * lcb) / (-2 * lab * lcb)
    ac_ab_1 = math.acos(max(-1.0, min(1.0, cos1)))
    ba_bc_1 = math.acos(max(-1.0, min(1.0, cos2)))
    x0 = (
        ca[1] * ab[2] - ca[2] * ab[1],
        ca[2] * ab[0] - ca[0] * ab[2],
        ca[0] * ab[1] - ca[1] * ab[0],
    )
    if _norm(x0[0], x0[1], x0[2]) > 1e-9:
        axis0 = _unit(x0[0], x0[1], x0[2])
    else:
        axis0 = _unit(bend[0], bend[1], bend[2])
    axis_angle_matrix(axis0, ac_ab_1 - ac_ab_0, work[0])
    axis_angle_matrix(axis0, ba_bc_1 - ba_bc_0, rb)
    x1 = (
        ca[1] * ta[2] - ca[2] * ta[1],
        ca[2] * ta[0] - ca[0] * ta[2],
        ca[0] * ta[1] - ca[1] * ta[0],
    )
    if _norm(x1[0], x1[1], x1[2]) > 1e-12:
        axis_angle_matrix(_unit(x1[0], x1[1], x1[2]), ac_at_0, work[1])
        _matmul(work[1], work[0], ra)
    else:
        ra[:, :] = work[0]


@njit(cache=True)
def _euler_one(m: np.ndarray, i: int, j: int, k: int) -> tuple[float, float, float]:
    """:func:`~.kinematics.matrix_to_euler` of one matrix (degrees)."""
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    b = math.asin(max(-1.0, min(1.0, sign * m[i, k])))
    if math.cos(b) < 1e-8:
        a, c = math.atan2(sign * m[k, j], m[j, j]), 0.0
    else:
        a, c = math.atan2(-sign * m[j, k], m[k, k]), math.atan2(-sign * m[i, j], m[i, i])
    return math.degrees(a), math.degrees(b), math.degrees(c)


@njit(cache=True)
def nearest_euler(r: np.ndarray, axes: np.ndarray, prev: np.ndarray, out: np.ndarray) -> None:
    """``out`` (3,) = the Euler angles of rotation ``r`` in the order ``axes`` (0, 1, 2 =
    X, Y, Z), on the branch (of the two Tait-Bryan solutions, each +-360) nearest the
    angles ``prev`` (``out`` may be ``prev``)."""
    e0, e1, e2 = _euler_one(r, axes[0], axes[1], axes[2])
    q0, q1, q2 = prev[0], prev[1], prev[2]
    b0, b1, b2, cost = e0, e1, e2, math.inf
    for cand in range(2):
        x0, x1, x2 = (e0, e1, e2) if cand == 0 else (e0 + 180.0, 180.0 - e1, e2 + 180.0)
        c0 = x0 + 360.0 * round((q0 - x0) / 360.0)
        c1 = x1 + 360.0 * round((q1 - x1) / 360.0)
        c2 = x2 + 360.0 * round((q2 - x2) / 360.0)
        d = abs(c0 - q0) + abs(c1 - q1) + abs(c2 - q2)
        if d < cost:
            b0, b1, b2, cost = c0, c1, c2, d
    out[0], out[1], out[2] = b0, b1, b2


@njit(cache=True)
def smootherstep(x: float) -> float:
    """``6x^5 - 15x^4 + 10x^3`` on [0, 1] (clipped): 0 -> 1 with zero first and second
    derivatives at both ends."""
    x = min(1.0, max(0.0, x))
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


@njit(cache=True)
def spring_step(s: np.ndarray, x: int, v: int, target: tuple, omega: float, dt: float) -> None:
    """One exact step of length ``dt`` of the critically damped spring
    ``x'' = -2 omega x' - omega^2 (x - target)`` (target held over the step), on the
    3-vectors ``s[x:x+3]`` (position) and ``s[v:v+3]`` (velocity), in place."""
    k = math.exp(-omega * dt)
    for c in range(3):
        e = s[x + c] - target[c]
        b = s[v + c] + omega * e
        s[x + c] = target[c] + (e + b * dt) * k
        s[v + c] = (b - omega * (e + b * dt)) * k


# ---------------------------------------------------------------- one frame
@njit(cache=True)
def _vertical(s: np.ndarray, cfg: np.ndarray, root_y: float, low: float) -> float:
    """The vertical correction (units) of this frame: grounded, or ballistic in flight."""
    fps, u = cfg[C_FPS], cfg[C_UNIT_M]
    dt = 1.0 / fps
    vy = 0.0 if math.isnan(s[S_PREV_ROOT_Y]) else (root_y - s[S_PREV_ROOT_Y]) * fps * u
    dlow = 0.0 if math.isnan(s[S_PREV_LOW]) else (low - s[S_PREV_LOW]) * fps * u
    s[S_PREV_ROOT_Y], s[S_PREV_LOW] = root_y, low
    take = cfg[C_TAKEOFF_MPS]
    if math.isnan(s[S_AIR_Y]) and vy > take and dlow > 0.5 * take:
        s[S_AIR_Y], s[S_AIR_V], s[S_AIR_T] = root_y - low + vy * dt / u, vy, 0.0
    if not math.isnan(s[S_AIR_Y]):
        y, v = s[S_AIR_Y], s[S_AIR_V]
        s[S_AIR_T] += dt
        landing = (y - (root_y - low)) <= 0 and v < 0
        if landing or s[S_AIR_T] > cfg[C_MAX_FLIGHT_S]:
            s[S_AIR_Y] = np.nan
        else:
            s[S_AIR_Y], s[S_AIR_V] = y + v * dt / u, v - GRAVITY_MPS2 * dt
            s[S_AIRBORNE], s[S_OFF] = 1.0, np.nan
            return y - root_y
    s[S_AIRBORNE] = 0.0
    target, off, settle = -low, s[S_OFF], cfg[C_SETTLE_S]
    if math.isnan(off) or settle <= 0 or target >= off:
        s[S_OFF] = target
    else:
        s[S_OFF] = off + (1.0 - math.exp(-dt / settle)) * (target - off)
    return s[S_OFF]


@njit(cache=True)
def _drifted(s: np.ndarray, b: int, ankle: np.ndarray, u: float, max_drift: float) -> bool:
    lk = b + L_LOCK
    d = _norm(s[lk] - ankle[0], s[lk + 1] - ankle[1], s[lk + 2] - ankle[2])
    return d * u > max_drift


@njit(cache=True)
def _snap_target(
    s: np.ndarray,
    b: int,
    cfg: np.ndarray,
    ankle: np.ndarray,
    h: float,
    contact: bool,
    t: np.ndarray,
) -> bool:
    """``onset_s = 0``: the lock takes the foot at once; a release fades linearly. Puts the
    IK target in ``t``; False: none."""
    u, lk, fd = cfg[C_UNIT_M], b + L_LOCK, b + L_FADE
    if contact and math.isnan(s[lk]):
        s[lk : lk + 3] = ankle
    if not math.isnan(s[lk]) and (not contact or _drifted(s, b, ankle, u, cfg[C_MAX_DRIFT_M])):
        for c in range(3):
            s[fd + c] = s[lk + c] - ankle[c]
        s[b + L_FADE_W], s[lk] = 1.0, np.nan
    if not math.isnan(s[lk]):
        # locked on the floor plane: x, z held, the foot's lowest point on y = 0
        t[0], t[1], t[2] = s[lk], ankle[1] - h / u, s[lk + 2]
        return True
    if s[b + L_FADE_W] > 0:
        w = max(0.0, s[b + L_FADE_W] - 1.0 / max(1.0, cfg[C_RELEASE_S] * cfg[C_FPS]))
        s[b + L_FADE_W] = w
        for c in range(3):
            t[c] = ankle[c] + w * s[fd + c]
        return True
    return False


@njit(cache=True)
def _spring_target(
    s: np.ndarray,
    b: int,
    cfg: np.ndarray,
    ankle: np.ndarray,
    h: float,
    contact: bool,
    t: np.ndarray,
) -> bool:
    """Locked: the correction follows the lock as a critically damped spring, the lock put
    where the foot's output comes to rest with zero acceleration at onset. Released: the
    foot is blended from where it was let go (anchor) back to the pose with a
    smootherstep over ``release_s``. Puts the IK target in ``t``; False: none."""
    u, dt = cfg[C_UNIT_M], 1.0 / cfg[C_FPS]
    lk, co, cv, an = b + L_LOCK, b + L_CORR, b + L_CORR_V, b + L_ANCHOR
    w_on = SETTLE / cfg[C_ONSET_S]
    if contact and math.isnan(s[lk]):
        for c in range(3):
            s[lk + c] = ankle[c] + s[co + c] - 2.0 * s[cv + c] / w_on
        s[lk + 1], s[an] = ankle[1], np.nan
    if not math.isnan(s[lk]) and (not contact or _drifted(s, b, ankle, u, cfg[C_MAX_DRIFT_M])):
        for c in range(3):
            s[an + c] = ankle[c] + s[co + c]
        s[lk], s[b + L_REL_T] = np.nan, 0.0
    if not math.isnan(s[lk]):
        goal = (s[lk] - ankle[0], -h / u, s[lk + 2] - ankle[2])
        spring_step(s, co, cv, goal, w_on, dt)
        for c in range(3):
            t[c] = ankle[c] + s[co + c]
        return True
    if math.isnan(s[an]):
        return False
    s[b + L_REL_T] += dt
    w = 1.0 - smootherstep(s[b + L_REL_T] / max(cfg[C_RELEASE_S], dt))
    for c in range(3):
        prev = s[co + c]
        s[co + c] = w * (s[an + c] - ankle[c])
        s[cv + c] = (s[co + c] - prev) / dt
    if w <= 0.0:
        s[an] = np.nan
        s[co : co + 3] = 0.0
        s[cv : cv + 3] = 0.0
        return False
    for c in range(3):
        t[c] = ankle[c] + s[co + c]
    return True


@njit(cache=True)
def _solve(
    leg: np.ndarray,
    parents: np.ndarray,
    axes: np.ndarray,
    pos: np.ndarray,
    grot: np.ndarray,
    angles: np.ndarray,
    t: np.ndarray,
    work: np.ndarray,
) -> None:
    """Two-bone IK of hip and knee to put the ankle on ``t``; the ankle keeps its global
    rotation. Writes the three joints' angles."""
    hip, knee, ankle = leg[0], leg[1], leg[2]
    g_hip = grot[hip]
    ra, rb, hip_new, knee_new, tmp = work[4], work[5], work[6], work[7], work[8]
    bend = (g_hip[0, 0], g_hip[1, 0], g_hip[2, 0])
    two_bone_ik(pos[hip], pos[knee], pos[ankle], t, bend, ra, rb, work[9:11])
    _matmul(ra, g_hip, hip_new)
    _matmul(ra, rb, tmp)
    _matmul(tmp, grot[knee], knee_new)
    parent = parents[hip]
    if parent >= 0:
        _matmul_tn(grot[parent], hip_new, tmp)
    else:
        tmp[:, :] = hip_new
    nearest_euler(tmp, axes[hip], angles[hip], angles[hip])
    _matmul_tn(hip_new, knee_new, tmp)
    nearest_euler(tmp, axes[knee], angles[knee], angles[knee])
    _matmul_tn(knee_new, grot[ankle], tmp)
    nearest_euler(tmp, axes[ankle], angles[ankle], angles[ankle])


@njit(cache=True)
def _lowest(pos: np.ndarray, points: np.ndarray) -> float:
    low = math.inf
    for p in points:
        if p >= 0:
            low = min(low, pos[p, 1])
    return low


@njit(cache=True)
def _foot(
    s: np.ndarray,
    i: int,
    cfg: np.ndarray,
    sk: tuple,
    pos: np.ndarray,
    grot: np.ndarray,
    angles: np.ndarray,
    work: np.ndarray,
) -> None:
    """Contact detection and the foot lock of leg ``i`` (angles changed in place)."""
    parents, axes, legs, points = sk[0], sk[1], sk[2], sk[3]
    b, u, fps = S_LEGS + i * LEG_STRIDE, cfg[C_UNIT_M], cfg[C_FPS]
    ankle = work[11, 0]
    ankle[:] = pos[legs[i, 2]]
    h = _lowest(pos, points[i]) * u
    pv = b + L_PREV
    sp = 0.0 if math.isnan(s[pv]) else math.hypot(ankle[0] - s[pv], ankle[2] - s[pv + 2])
    s[pv : pv + 3] = ankle
    contact = s[S_AIRBORNE] == 0.0 and h < cfg[C_CONTACT_M] and sp * fps * u < cfg[C_CONTACT_MPS]
    t = work[11, 1]
    if cfg[C_ONSET_S] <= 0:
        has = _snap_target(s, b, cfg, ankle, h, contact, t)
    else:
        has = _spring_target(s, b, cfg, ankle, h, contact, t)
    s[b + L_CONTACT] = 0.0 if math.isnan(s[b + L_LOCK]) else 1.0
    if not has or _norm(t[0] - ankle[0], t[1] - ankle[1], t[2] - ankle[2]) < 1e-6:
        return
    _solve(legs[i], parents, axes, pos, grot, angles, t, work)


@njit(cache=True)
def _follow_push(s: np.ndarray, cfg: np.ndarray, root: np.ndarray, pos: np.ndarray, legs):
    """The locked feet's push on the root this frame: (px, pz, wsum), each foot's weight
    updated (rises to 1 over ``onset_s`` after its lock, falls over ``release_s``)."""
    dt = 1.0 / cfg[C_FPS]
    px = pz = wsum = 0.0
    for i in range(2):
        locked = not math.isnan(s[S_LEGS + i * LEG_STRIDE + L_LOCK])
        rate = dt / max(cfg[C_ONSET_S] if locked else cfg[C_RELEASE_S], dt)
        wi = min(1.0, max(0.0, s[S_F_WEIGHT + i] + (rate if locked else -rate)))
        s[S_F_WEIGHT + i] = wi
        w = smootherstep(wi)
        a, q = legs[i, 2], S_F_REL + 2 * i
        rx, rz = pos[a, 0] - root[0], pos[a, 2] - root[2]
        if w > 0 and not math.isnan(s[q]):
            px -= w * (rx - s[q])
            pz -= w * (rz - s[q + 1])
            wsum += w
        s[q], s[q + 1] = rx, rz
    return px, pz, wsum


@njit(cache=True)
def root_follow(
    s: np.ndarray, cfg: np.ndarray, root: np.ndarray, pos: np.ndarray, legs, chain
) -> None:
    """Horizontal root travel from the planted feet (``GroundingSettings.root_follow``):
    while a foot is locked, the root's horizontal step is ``w (-d r) + (1 - w) d root``
    (``r`` the locked ankle relative to the root in the pose, ``d root`` the pose's own
    step, ``w = root_follow x`` the locked feet's weight; two feet average their pushes).
    The offset from the pose's root decays with ``follow_leak_s`` and is followed by a
    critically damped spring that settles in ``follow_s``; it is added to ``root`` and the
    chain's positions (x, z) in place."""
    dt = 1.0 / cfg[C_FPS]
    px, pz, wsum = _follow_push(s, cfg, root, pos, legs)
    if not math.isnan(s[S_F_ROOT]) and wsum > 0:
        f = cfg[C_ROOT_FOLLOW] * min(1.0, wsum)
        s[S_F_SHIFT] += f * (px / wsum - (root[0] - s[S_F_ROOT]))
        s[S_F_SHIFT + 1] += f * (pz / wsum - (root[2] - s[S_F_ROOT + 1]))
    if cfg[C_FOLLOW_LEAK_S] > 0:
        decay = math.exp(-dt / cfg[C_FOLLOW_LEAK_S])
        s[S_F_SHIFT] *= decay
        s[S_F_SHIFT + 1] *= decay
    s[S_F_ROOT], s[S_F_ROOT + 1] = root[0], root[2]
    if cfg[C_FOLLOW_S] <= 0:
        ox, oz = s[S_F_SHIFT], s[S_F_SHIFT + 1]
    else:
        w = SETTLE / cfg[C_FOLLOW_S]
        decay = math.exp(-w * dt)
        for i in range(2):
            e = s[S_F_OUT + i] - s[S_F_SHIFT + i]
            b = s[S_F_OUT_V + i] + w * e
            s[S_F_OUT + i] = s[S_F_SHIFT + i] + (e + b * dt) * decay
            s[S_F_OUT_V + i] = (b - w * (e + b * dt)) * decay
        ox, oz = s[S_F_OUT], s[S_F_OUT + 1]
    root[0] += ox
    root[2] += oz
    for j in chain:
        pos[j, 0] += ox
        pos[j, 2] += oz


@njit(cache=True)
def ground_step(
    root: np.ndarray,
    angles: np.ndarray,
    s: np.ndarray,
    cfg: np.ndarray,
    sk: tuple,
    pos: np.ndarray,
    grot: np.ndarray,
    work: np.ndarray,
) -> None:
    """Ground one frame in place: ``root`` (3,) and ``angles`` (J, 3) (see
    :meth:`~.grounding.Grounder.step`); ``s`` the state, ``cfg`` the settings, ``sk`` the
    skeleton arrays (parents, axes, legs, points, offsets, chain), ``pos`` / ``grot`` /
    ``work`` scratch ((J, 3), (J, 3, 3), (N_WORK, 3, 3))."""
    parents, axes, points, offsets, chain = sk[0], sk[1], sk[3], sk[4], sk[5]
    leg_fk(root, angles, parents, offsets, axes, chain, pos, grot, work)
    low = min(_lowest(pos, points[0]), _lowest(pos, points[1]))
    dy = _vertical(s, cfg, root[1], low)
    root[1] += dy
    for j in chain:
        pos[j, 1] += dy
    if cfg[C_LOCK_FEET] != 0.0 and cfg[C_ROOT_FOLLOW] > 0.0:
        root_follow(s, cfg, root, pos, sk[2], chain)
    if cfg[C_LOCK_FEET] != 0.0:
        for i in range(2):
            _foot(s, i, cfg, sk, pos, grot, angles, work)
