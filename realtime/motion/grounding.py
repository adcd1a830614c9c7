"""Grounding and foot contacts: the dancer stands on the floor (y = 0) and planted feet stay
put, one frame at a time (causal: the live engine and ``l2d synth`` run the same code).

Per frame (:meth:`Grounder.step`):

1. **Root height.** Forward kinematics of the pose; the root is moved vertically so that
   the lowest foot point (each side's foot subtree: ankle, heel, toes) is on the floor.
2. **Jumps are kept.** When the raw root rises faster than ``takeoff_mps`` while the
   lowest foot rises too, the dancer takes off: the root then follows a ballistic
   trajectory (the take-off vertical speed, gravity) with the raw pose around it, until
   the lowest foot comes back to the floor (or after ``max_flight_s``).
3. **Contacts.** A foot is in contact when its lowest point is within ``contact_m`` of
   the floor and its ankle moves horizontally slower than ``contact_mps``.
4. **Foot locking.** At contact onset the foot's horizontal position is locked; while the
   contact lasts, two-bone IK (hip, knee) puts the ankle there, at the height that puts
   the foot's lowest point on the floor, the foot keeping its global orientation, so the
   planted foot neither skates nor hovers. The lock is released when the contact
   ends or the pose drifts more than ``max_drift_m`` away. The correction (IK target minus
   the pose's ankle) is never switched on or off at once. At onset it follows the lock
   as a critically damped spring (within 2 % after ``onset_s``), the lock placed where
   the moving foot comes to rest with zero acceleration at onset: the foot decelerates
   within ``onset_s`` instead of stopping in one frame. At the release the foot is
   blended from where it was let go back to the pose with a smootherstep over
   ``release_s``: it leaves the floor with zero velocity and acceleration. Position,
   velocity and acceleration of the foot stay continuous (``onset_s = 0``: the old
   switch: locked at once, the correction faded out linearly over ``release_s``).

Legs are found from the rest pose (no names needed): the foot points are the joints
within ``foot_fraction`` of the rest height above the lowest joint; per side (the
dancer's left is +x, kinematics glossary) the foot subtree's top joint is the ankle, its
parent the knee, the knee's parent the hip.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion import grounding_kernels as k
from learn2dance.realtime.motion.kinematics import Skeleton, forward_kinematics
from learn2dance.realtime.motion.pose_stream import StreamPose

_UNITS = {"m": 1.0, "metre": 1.0, "meter": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}


@dataclass
class GroundingSettings:
    """Thresholds of :class:`Grounder` (metres, seconds)."""

    contact_m: float = 0.03
    contact_mps: float = 0.5
    takeoff_mps: float = 0.6
    max_flight_s: float = 1.0
    max_drift_m: float = 0.25
    #: the foot lock's correction settles within 2 % of the lock in ``onset_s`` after
    #: contact onset (critically damped) and is blended back to zero over ``release_s``
    #: after the release (smootherstep); ``onset_s = 0``: locked at once and faded out
    #: linearly over ``release_s``
    onset_s: float = 0.15
    release_s: float = 0.2
    lock_feet: bool = True
    foot_fraction: float = 0.12
    #: time constant (s) with which the root follows the floor *down* (a foot that rises
    #: lets the body sink smoothly; a foot below the floor lifts it at once); 0 = exact
    settle_s: float = 0.05
    #: root's horizontal motion, while a foot is locked, that comes from the locked feet
    #: (the body moves so that the planted foot stays put) instead of the pose's own root;
    #: 0 = off (the import's default: the real data's root travel is measured)
    root_follow: float = 0.0
    #: time constant (s) with which the root's offset from the pose's root, built up by
    #: ``root_follow``, decays (the dancer stays near where the pose puts it); 0 = no decay
    follow_leak_s: float = 4.0
    #: the offset is followed by a critically damped spring that settles (2 %) in
    #: ``follow_s``: the body's acceleration stays bounded where the push changes (a foot
    #: locks or lets go, the legs' deviation jitters); 0 = the push as it is
    follow_s: float = 0.0


def generated_settings() -> GroundingSettings:
    """The grounding of generated motion (``l2d synth``, ``l2d live``, ``l2d eval
    --motion``): the defaults with the root's travel taken from the planted feet
    (:func:`.grounding_kernels.root_follow`), as the figure models generate root travel
    and legs independently (the import keeps it off: the real data's root travel is
    measured); feet locked up to a faster speed and a little higher above the floor,
    sooner after they arrive and let go more slowly, and the body following the floor
    down more slowly (the generated legs' sampled deviation moves the lowest foot up and
    down, and the body bobbed with it). Chosen on the Waltz dev split
    (docs/motion-quality.md)."""
    return GroundingSettings(
        root_follow=GENERATED_ROOT_FOLLOW,
        follow_leak_s=GENERATED_LEAK_S,
        follow_s=GENERATED_FOLLOW_S,
        contact_mps=GENERATED_CONTACT_MPS,
        release_s=GENERATED_RELEASE_S,
        settle_s=GENERATED_SETTLE_S,
        onset_s=GENERATED_ONSET_S,
        contact_m=GENERATED_CONTACT_M,
    )


#: :func:`generated_settings`' ``root_follow``, ``follow_leak_s`` and ``follow_s``
GENERATED_ROOT_FOLLOW = 0.6
GENERATED_LEAK_S = 0.7
GENERATED_FOLLOW_S = 0.8
#: :func:`generated_settings`' ``contact_mps``, ``release_s`` and ``settle_s``
GENERATED_CONTACT_MPS = 0.65
GENERATED_RELEASE_S = 0.3
GENERATED_SETTLE_S = 0.25
#: :func:`generated_settings`' ``onset_s`` and ``contact_m``: a generated foot that slows
#: down near the floor is planted within 50 ms (the import's 0.15 s let the planted
#: foot slide on while the lock took hold) from up to 4 cm above it
GENERATED_ONSET_S = 0.05
GENERATED_CONTACT_M = 0.04


@dataclass
class Leg:
    """One leg: hip, knee, ankle joint indices and the foot points (ankle subtree)."""

    hip: int
    knee: int
    ankle: int
    points: list[int]


def _metres_per_unit(skel: Skeleton, rest: np.ndarray) -> float:
    u = skel.units.lower().strip()
    if u in _UNITS:
        return _UNITS[u]
    h = float(np.ptp(rest[:, 1]))
    for scale in (1.0, 0.01, 0.001, 0.0254):
        if 0.4 <= h * scale <= 3.0:
            return scale
    return 1.7 / h if h > 0 else 1.0


def find_legs(skel: Skeleton, foot_fraction: float = 0.12) -> list[Leg]:
    """The two legs (left, right) of ``skel`` from its rest pose (see the module doc)."""
    rest = forward_kinematics(skel, np.zeros((1, 3)), np.zeros((1, skel.n_joints, 3)))[0][0]
    y = rest[:, 1]
    low = y.min() + foot_fraction * np.ptp(y)
    legs = []
    for sign in (1.0, -1.0):
        pts = [j for j in range(skel.n_joints) if y[j] <= low and sign * rest[j, 0] > 0]
        tops = [j for j in pts if skel.parents[j] not in pts]
        if not pts or len(tops) != 1:
            raise ParameterError(
                f"skeleton: cannot find the {'left' if sign > 0 else 'right'} foot from the rest "
                f"pose (foot points {[skel.names[j] for j in pts]})"
            )
        ankle = tops[0]
        knee = skel.parents[ankle]
        hip = skel.parents[knee] if knee > 0 else -1
        if knee <= 0 or hip < 0:
            raise ParameterError(
                f"skeleton: foot {skel.names[ankle]!r} has no knee and hip above it"
            )
        legs.append(Leg(hip, knee, ankle, pts))
    return legs


def can_ground(skel: Skeleton, foot_fraction: float = 0.12) -> bool:
    """Whether :func:`find_legs` finds two legs (a skeleton without legs is not grounded)."""
    try:
        find_legs(skel, foot_fraction)
    except ParameterError:
        return False
    return True


def _axes(order: str) -> np.ndarray:
    return np.array([_AX[c] for c in order], dtype=np.int64)


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix (3, 3) by ``angle`` (radians) about the unit ``axis``."""
    out = np.empty((3, 3))
    k.axis_angle_matrix(tuple(float(x) for x in axis), float(angle), out)
    return out


def two_bone_ik(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, t: np.ndarray, bend_axis: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (about ``a``, about ``b``) that move the chain a-b-c so that c reaches
    ``t`` (as near as the bone lengths allow), keeping the bend plane; ``bend_axis`` is used
    when the chain is straight. The upper bone's new global rotation is ``ra @ G_a``, the
    lower one's ``ra @ rb @ G_b``. (The grounder's kernel, :func:`.grounding_kernels.two_bone_ik`.)"""
    ra, rb, work = np.empty((3, 3)), np.empty((3, 3)), np.empty((2, 3, 3))
    vec = [np.asarray(x, dtype=float).reshape(3) for x in (a, b, c, t)]
    bend = tuple(float(x) for x in np.asarray(bend_axis, dtype=float).reshape(3))
    k.two_bone_ik(*vec, bend, ra, rb, work)
    return ra, rb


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


_AX = {"X": 0, "Y": 1, "Z": 2}


def nearest_euler(r: np.ndarray, order: str, prev: np.ndarray) -> np.ndarray:
    """Euler angles (3,) of rotation ``r`` in ``order``, on the branch (of the two
    Tait-Bryan solutions, each +-360) nearest the angles ``prev`` (the grounder's kernel,
    :func:`.grounding_kernels.nearest_euler`)."""
    out = np.empty(3)
    k.nearest_euler(np.asarray(r, dtype=float), _axes(order), np.asarray(prev, float), out)
    return out


smootherstep = k.smootherstep


class Grounder:
    """Causal grounding of one pose per frame at ``fps`` (see the module doc).

    The arithmetic is one compiled call per frame (:func:`.grounding_kernels.ground_step`)
    on flat arrays made here; the construction compiles it (or loads it from numba's
    cache) and runs it once, so no frame ever waits for the compiler."""

    def __init__(self, skel: Skeleton, fps: float, settings: GroundingSettings | None = None):
        if not fps > 0:
            raise ParameterError(f"grounding: fps must be > 0, got {fps}")
        self.skel = skel
        self.fps = float(fps)
        self.cfg = settings or GroundingSettings()
        self.legs = find_legs(skel, self.cfg.foot_fraction)
        chain = leg_chain(skel, self.legs)
        if any(skel.parents[j] >= j for j in chain):
            raise ParameterError("grounding: the skeleton lists a joint before its parent")
        rest = forward_kinematics(skel, np.zeros((1, 3)), np.zeros((1, skel.n_joints, 3)))[0][0]
        self.unit_m = _metres_per_unit(skel, rest)
        self._cfgv = self._settings_vector()
        n_pts = max(len(leg.points) for leg in self.legs)
        points = np.full((2, n_pts), -1, dtype=np.int64)
        for i, leg in enumerate(self.legs):
            points[i, : len(leg.points)] = leg.points
        self._sk = (
            np.asarray(skel.parents, dtype=np.int64),
            np.array([_axes(o) for o in skel.orders], dtype=np.int64).reshape(-1, 3),
            np.array([[g.hip, g.knee, g.ankle] for g in self.legs], dtype=np.int64),
            points,
            np.ascontiguousarray(skel.offsets, dtype=float),
            np.asarray(chain, dtype=np.int64),
        )
        self._pos = np.zeros((skel.n_joints, 3))
        self._grot = np.zeros((skel.n_joints, 3, 3))
        self._work = np.zeros((k.N_WORK, 3, 3))
        self.reset()
        self.step(np.array([0.0, 1.0, 0.0]), np.zeros((skel.n_joints, 3)))  # compile, warm
        self.reset()

    def _settings_vector(self) -> np.ndarray:
        c = self.cfg
        v = np.zeros(k.N_SETTINGS)
        v[k.C_CONTACT_M], v[k.C_CONTACT_MPS] = c.contact_m, c.contact_mps
        v[k.C_TAKEOFF_MPS], v[k.C_MAX_FLIGHT_S] = c.takeoff_mps, c.max_flight_s
        v[k.C_MAX_DRIFT_M], v[k.C_ONSET_S], v[k.C_RELEASE_S] = c.max_drift_m, c.onset_s, c.release_s
        v[k.C_LOCK_FEET], v[k.C_SETTLE_S] = float(bool(c.lock_feet)), c.settle_s
        v[k.C_FPS], v[k.C_UNIT_M] = self.fps, self.unit_m
        v[k.C_ROOT_FOLLOW], v[k.C_FOLLOW_LEAK_S] = c.root_follow, c.follow_leak_s
        v[k.C_FOLLOW_S] = c.follow_s
        return v

    def reset(self) -> None:
        """Forget all state (contacts, locks, flight)."""
        self._state = k.new_state()

    @property
    def contacts(self) -> list[bool]:
        """Per leg (left, right): whether its foot is locked on the floor now."""
        s = self._state
        return [bool(s[k.S_LEGS + i * k.LEG_STRIDE + k.L_CONTACT]) for i in range(2)]

    @property
    def airborne(self) -> bool:
        """Whether the dancer is in a jump (the root on its ballistic path)."""
        return bool(self._state[k.S_AIRBORNE])

    def step(self, root: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The grounded pose (root (3,), angles (J, 3)) of one frame (new arrays)."""
        root = np.array(root, dtype=float).reshape(3)
        angles = np.array(angles, dtype=float)
        if angles.shape != self._pos.shape:
            raise ParameterError(
                f"grounding: angles must be ({self._pos.shape[0]}, 3), got {angles.shape}"
            )
        k.ground_step(
            root, angles, self._state, self._cfgv, self._sk, self._pos, self._grot, self._work
        )
        return root, angles


def ground_motion(
    skel: Skeleton,
    root_pos: np.ndarray,
    angles: np.ndarray,
    fps: float,
    settings: GroundingSettings | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """A whole motion (root (F, 3), angles (F, J, 3)) grounded frame by frame."""
    g = Grounder(skel, fps, settings)
    root = np.array(root_pos, float)
    ang = np.array(angles, float)
    for f in range(root.shape[0]):
        root[f], ang[f] = g.step(root[f], ang[f])
    return root, ang


class GroundedStream:
    """A pose generator (e.g. :class:`~.pose_stream.FigureStream`) whose poses are grounded
    by a :class:`Grounder`: one ``pose()`` call per output frame at ``fps``, as the live
    engine calls it. Every other call goes to the wrapped generator; ``reset()`` resets both.
    """

    def __init__(
        self,
        generator: object,
        skel: Skeleton,
        fps: float,
        settings: GroundingSettings | None = None,
    ) -> None:
        self.generator = generator
        self.grounder = Grounder(skel, fps, settings)

    def __getattr__(self, name: str) -> object:
        return getattr(self.__dict__["generator"], name)

    def __setattr__(self, name: str, value: object) -> None:
        # settings such as ``accent`` and ``meter`` (OSC controls) belong to the generator
        if name in ("generator", "grounder"):
            object.__setattr__(self, name, value)
        else:
            setattr(self.generator, name, value)

    def reset(self) -> None:
        self.generator.reset()  # type: ignore[attr-defined]
        self.grounder.reset()

    def pose(self, phase: float) -> object:
        """The wrapped generator's pose at ``phase``, grounded (a copy: same type, new
        ``root_pos`` and ``angles``)."""
        p = self.generator.pose(phase)  # type: ignore[attr-defined]
        root, ang = self.grounder.step(p.root_pos, p.angles)
        if type(p) is StreamPose:  # the pose stream's own type: built directly (cheaper)
            return StreamPose(root, ang, p.phase, p.label)
        return dataclasses.replace(p, root_pos=root, angles=ang)
