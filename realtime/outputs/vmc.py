"""VMC protocol out (Virtual Motion Capture: VSeeFace, Warudo, EVMC4U, VMC4UE, VRM4U, ...).

Messages (performer -> marionette, OSC over UDP, default port **39539**), one bundle per
pose frame::

    /VMC/Ext/OK        i        1 (avatar loaded)
    /VMC/Ext/T         f        time (s): our audio time
    /VMC/Ext/Root/Pos  s fff ffff   "root", p.xyz, q.xyzw
    /VMC/Ext/Bone/Pos  s fff ffff   HumanBodyBones name, local p.xyz, local q.xyzw

Coordinate conversion (ours -> Unity)
-------------------------------------
Ours: right-handed, y up, the dancer faces +z, so the dancer's left is +x (kinematics
glossary). Unity: left-handed, y up, z forward, x right; a humanoid avatar faces +z, so
its left is -x. Both face +z with y up, so the map is the mirror ``S = diag(-1, 1, 1)``:

- positions: ``(x, y, z) -> (-x, y, z)`` (and metres, :func:`~.humanoid.metres_per_unit`);
- rotations: ``R_unity = S R S``. For a unit quaternion ``(w, x, y, z)`` of ``R``, the
  quaternion of ``S R S`` is ``(w, x, -y, -z)`` (the axis is mirrored to ``(x, -y, -z)``
  after a reflection flips the sense of rotation), which is the same rotation as
  ``(-w, -x, y, z)``; in Unity's (x, y, z, w) order we send ``(-x, y, z, -w)``.
  :func:`to_unity_quat` implements it and the tests check ``S (R v) = R_unity (S v)``.

Retargeting (what the local rotations mean)
-------------------------------------------
VRM / Unity humanoids have identity local rotations in their T-pose, with every bone
frame aligned with the world axes. Our joints also have identity rotations at rest, but
our rest pose need not be a T-pose (a skeleton may rest in an A-pose). For each mapped
joint ``j`` (bone ``b``) we therefore compute once the rest correction ``C_j``: the
smallest rotation taking the bone's T-pose direction (:data:`~.humanoid.TPOSE_DIRECTION`)
to our rest direction from ``j`` to its mapped child. Per frame, with FK global rotations
``G_j``: the bone's global rotation relative to the T-pose is ``Q_b = G_j C_j``, and its
local rotation is ``Q_parent^-1 Q_b`` where the parent is the nearest ancestor **in
Unity's humanoid hierarchy** that we send (:func:`~.humanoid.humanoid_parent`: that is
the transform a receiver applies it under; unmapped joints such as CMU's ``lButtock``
are absorbed, and receivers keep the bones we do not send at identity). Local positions are the parent-frame offsets in metres.

The root is split so a receiver without bone-position sync still travels: ``Root/Pos``
is the floor point under the hips ``(x, 0, z)`` with identity rotation, and the ``Hips``
bone carries the height ``(0, y, 0)`` and the whole body rotation.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from learn2dance.realtime.engine.sinks import BeatInfo, PoseFrame, ShowInfo, Sink
from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.kinematics import (
    Skeleton,
    forward_kinematics,
    matrix_to_quat,
    rotation_between,
)
from learn2dance.realtime.outputs.datagrams import (
    MAX_DATAGRAM_BYTES,
    PackedBundles,
    SlottedMessage,
)
from learn2dance.realtime.outputs.humanoid import (
    HUMAN_BONE_PARENT,
    TPOSE_DIRECTION,
    humanoid_depth,
    humanoid_map,
    humanoid_parent,
    mapped_parent,
    metres_per_unit,
    rest_positions,
)
from learn2dance.realtime.outputs.osc import (
    FrameRate,
    UdpSender,
    osc_bundle,
    osc_message,
    osc_string,
)
from learn2dance.realtime.outputs.vmc_solve import VmcSolver

#: the port VMC marionettes listen on by default
VMC_PORT = 39539

_MIRROR = np.array([-1.0, 1.0, 1.0])

#: the bone a bone points to in the T-pose (side prefix implied), in order of preference
CHAIN_NEXT: dict[str, tuple[str, ...]] = {
    "Hips": ("Spine",),
    "Spine": ("Chest", "UpperChest", "Neck"),
    "Chest": ("UpperChest", "Neck"),
    "UpperChest": ("Neck",),
    "Neck": ("Head",),
    "Shoulder": ("UpperArm",),
    "UpperArm": ("LowerArm",),
    "LowerArm": ("Hand",),
    "Hand": ("MiddleProximal", "IndexProximal", "RingProximal", "LittleProximal"),
    "UpperLeg": ("LowerLeg",),
    "LowerLeg": ("Foot",),
    "Foot": ("Toes",),
}
for _f in ("Thumb", "Index", "Middle", "Ring", "Little"):
    CHAIN_NEXT[_f + "Proximal"] = (_f + "Intermediate",)
    CHAIN_NEXT[_f + "Intermediate"] = (_f + "Distal",)


def to_unity_position(p: np.ndarray) -> np.ndarray:
    """Our positions (..., 3) -> Unity's: negate x."""
    return np.asarray(p, float) * _MIRROR


def to_unity_quat(q_wxyz: np.ndarray) -> np.ndarray:
    """Our quaternions (..., 4) as (w, x, y, z) -> Unity (..., 4) as (x, y, z, w).

    The quaternion of ``S R S`` with ``S = diag(-1, 1, 1)`` is ``(w, x, -y, -z)`` ==
    ``(-w, -x, y, z)``; sent in Unity's order that is ``(-x, y, z, -w)``, then negated
    as a whole if needed so that ``w >= 0`` (q and -q are the same rotation).
    """
    q = np.asarray(q_wxyz, float)
    out = np.stack([-q[..., 1], q[..., 2], q[..., 3], -q[..., 0]], axis=-1)
    return out * np.where(out[..., 3:] < 0, -1.0, 1.0)  # canonical: w >= 0


# ----------------------------------------------------------------------------- builders


def ok_message(loaded: int = 1) -> bytes:
    """``/VMC/Ext/OK i``: avatar loaded (1)."""
    return osc_message("/VMC/Ext/OK", "i", [loaded])


def time_message(t: float) -> bytes:
    """``/VMC/Ext/T f``: the performer's time in seconds."""
    return osc_message("/VMC/Ext/T", "f", [t])


_ROOT_HEAD = osc_string("/VMC/Ext/Root/Pos") + osc_string(",sfffffff") + osc_string("root")
_BONE_HEAD = osc_string("/VMC/Ext/Bone/Pos") + osc_string(",sfffffff")


def root_message(p: np.ndarray, q_xyzw: np.ndarray) -> bytes:
    """``/VMC/Ext/Root/Pos s fff ffff``: "root", position (Unity, metres), rotation xyzw."""
    v = np.concatenate([np.asarray(p, float).reshape(3), np.asarray(q_xyzw, float).reshape(4)])
    return _ROOT_HEAD + v.astype(">f4").tobytes()


def bone_message(name: str, p: np.ndarray, q_xyzw: np.ndarray) -> bytes:
    """``/VMC/Ext/Bone/Pos s fff ffff``: HumanBodyBones name, local position, local xyzw."""
    if name not in HUMAN_BONE_PARENT:
        raise ParameterError(f"VMC bone name must be a Unity HumanBodyBones name, got {name!r}")
    v = np.concatenate([np.asarray(p, float).reshape(3), np.asarray(q_xyzw, float).reshape(4)])
    return _BONE_HEAD + osc_string(name) + v.astype(">f4").tobytes()


# ----------------------------------------------------------------------------- retargeting


class VmcRetarget:
    """Our skeleton's poses -> VMC root + HumanBodyBones local transforms (Unity frame).

    Parameters
    ----------
    skel : the skeleton of the poses
    mapping : {joint index: HumanBodyBones name}; default :func:`~.humanoid.humanoid_map`
    """

    def __init__(self, skel: Skeleton, mapping: dict[int, str] | None = None) -> None:
        self.skeleton = skel
        self.mapping = humanoid_map(skel) if mapping is None else dict(mapping)
        if 0 not in self.mapping or self.mapping[0] != "Hips":
            raise ParameterError("VMC: the root joint must map to Hips")
        self.scale = metres_per_unit(skel)
        # Unity parents before children
        self.joints = sorted(self.mapping, key=lambda j: (humanoid_depth(self.mapping[j]), j))
        self.names = [self.mapping[j] for j in self.joints]
        self.parent = [humanoid_parent(self.mapping, j) for j in self.joints]
        rest = rest_positions(skel)
        corr = np.tile(np.eye(3), (len(self.joints), 1, 1))
        for k, j in enumerate(self.joints):
            tdir = TPOSE_DIRECTION.get(self.names[k])
            child = self._main_child(j)
            if tdir is None or child is None:
                continue
            d = child - rest[j]
            if np.linalg.norm(d) < 1e-9:
                continue
            corr[k] = rotation_between(np.asarray(tdir, float), d)
        self.correction = corr
        self.solver = VmcSolver(skel, self.joints, self.parent, corr, self.scale)

    def _main_child(self, j: int) -> np.ndarray | None:
        """Rest position of the point the bone at ``j`` points to: the next bone of its
        chain (:data:`CHAIN_NEXT`) if mapped below ``j``, else (limbs and head only) its
        end site or only child; None leaves the bone uncorrected."""
        skel, rest = self.skeleton, rest_positions(self.skeleton)
        b = self.mapping[j]
        side = "Left" if b.startswith("Left") else ("Right" if b.startswith("Right") else "")
        base = b[len(side) :]
        for nxt in CHAIN_NEXT.get(base, ()):
            for i in range(j + 1, skel.n_joints):
                if self.mapping.get(i) == side + nxt and mapped_parent(skel, self.mapping, i) == j:
                    return rest[i]
        if base in ("Hips", "Spine", "Chest", "UpperChest"):
            return None
        if j in skel.end_sites:
            return rest[j] + skel.end_sites[j]
        kids = [c for c in skel.children(j) if c not in self.mapping]
        if len(kids) == 1 and not skel.children(kids[0]) and kids[0] not in skel.end_sites:
            return rest[kids[0]]
        if len(skel.children(j)) == 1 and base not in ("Head", "Hand"):
            return rest[skel.children(j)[0]]
        return None

    def solve(self, root_pos: np.ndarray, angles: np.ndarray):
        """One pose -> (root p (3,), root q xyzw (4,), names, local p (B, 3), local q (B, 4)).

        All in Unity's frame and metres. ``root_pos`` (3,) skeleton units, ``angles`` (J, 3).
        The vectorised :class:`~.vmc_solve.VmcSolver` where the mapping allows it (every
        mapping :func:`~.humanoid.humanoid_map` makes), else :meth:`solve_reference`.
        """
        if not self.solver.ok:
            return self.solve_reference(root_pos, angles)
        rp, rq, lp, lq = self.solver.solve(root_pos, angles)
        return rp, rq, self.names, lp, lq

    def solve_reference(self, root_pos: np.ndarray, angles: np.ndarray):
        """:meth:`solve` by forward kinematics and rotation matrices (the definition)."""
        skel = self.skeleton
        gpos, grot = forward_kinematics(
            skel,
            np.asarray(root_pos, float).reshape(1, 3),
            np.asarray(angles, float).reshape(1, skel.n_joints, 3),
        )
        gpos, grot = gpos[0] * self.scale, grot[0]
        idx = self.joints
        q_glob = grot[idx] @ self.correction  # (B, 3, 3)
        index_of = {j: k for k, j in enumerate(idx)}
        local_r = np.empty_like(q_glob)
        local_p = np.empty((len(idx), 3))
        hips = gpos[0]
        for k, j in enumerate(idx):
            p = self.parent[k]
            if p < 0:
                local_r[k] = q_glob[k]
                local_p[k] = (0.0, hips[1], 0.0)
            else:
                pr = q_glob[index_of[p]]
                local_r[k] = pr.T @ q_glob[k]
                local_p[k] = pr.T @ (gpos[j] - gpos[p])
        root_p = to_unity_position(np.array([hips[0], 0.0, hips[2]]))
        root_q = np.array([0.0, 0.0, 0.0, 1.0])
        return (
            root_p,
            root_q,
            self.names,
            to_unity_position(local_p),
            to_unity_quat(matrix_to_quat(local_r)),
        )

    def bundle(self, frame: PoseFrame) -> bytes:
        """The VMC messages of one pose frame as one bundle of any size (OK, T, Root/Pos,
        then one Bone/Pos per bone), built message by message: the reference of
        :class:`VmcEncoder`."""
        rp, rq, names, lp, lq = self.solve(frame.root_pos, frame.angles)
        msgs = [ok_message(1), time_message(frame.t), root_message(rp, rq)]
        msgs += [bone_message(n, p, q) for n, p, q in zip(names, lp, lq, strict=True)]
        return osc_bundle(msgs)


# ----------------------------------------------------------------------------- encoder


def blend_messages(name: str) -> tuple[SlottedMessage, SlottedMessage]:
    """``/VMC/Ext/Blend/Val s f`` (blend shape ``name``, value filled per frame) and
    ``/VMC/Ext/Blend/Apply`` (the receiver applies the values it got)."""
    val = osc_string("/VMC/Ext/Blend/Val") + osc_string(",sf") + osc_string(name)
    return SlottedMessage(val, "f"), SlottedMessage(
        osc_string("/VMC/Ext/Blend/Apply") + osc_string(",")
    )


class VmcEncoder:
    """The VMC datagrams of a pose frame at network size (:mod:`.datagrams`): OK, T,
    Root/Pos, the optional blend shape value, then the bones, in as many bundles of at
    most ``limit`` bytes as it takes; every bundle after the first starts with the
    frame's ``/VMC/Ext/T``. The messages are those of :meth:`VmcRetarget.bundle`
    (tested), encoded by filling the numbers into a fixed layout.

    retarget : the solve; blend : a blend shape name to send (``blend_value`` per frame)
    or None; limit : the largest datagram (bytes)."""

    def __init__(
        self, retarget: VmcRetarget, *, blend: str | None = None, limit: int = MAX_DATAGRAM_BYTES
    ) -> None:
        self.retarget = retarget
        self.blend = blend
        msgs = [
            SlottedMessage(ok_message(1)),
            SlottedMessage(osc_string("/VMC/Ext/T") + osc_string(",f"), "f"),
            SlottedMessage(_ROOT_HEAD, "f" * 7),
        ]
        if blend is not None:
            msgs += blend_messages(blend)
        for n in retarget.names:
            msgs.append(SlottedMessage(_BONE_HEAD + osc_string(n), "f" * 7))
        self.packed = PackedBundles(msgs, repeat=[1], limit=limit)
        self._head = 8 + (blend is not None)  # values before the bones
        self._values = v = np.zeros(self.packed.n_values)
        v[7] = 1.0  # the root's rotation: identity (x, y, z, w)
        self._root = v[1:4]
        self._bones = v[self._head :].reshape(-1, 7)
        if retarget.solver.ok:
            self._bones[:, :3] = retarget.solver.pos

    def datagrams(
        self,
        t: float,
        root_pos: np.ndarray,
        angles: np.ndarray,
        blend_value: float = 0.0,
        key: tuple | None = None,
    ) -> list[bytes]:
        """The datagrams of the pose (root_pos (3,) units, angles (J, 3)) at audio time t;
        ``key`` identifies the frame (:class:`~.local_quats.LocalQuaternions`)."""
        v = self._values
        v[0] = t
        if self.blend is not None:
            v[8] = blend_value
        if self.retarget.solver.ok:
            self.retarget.solver.write(root_pos, angles, self._root, self._bones, key)
        else:
            rp, rq, _, lp, lq = self.retarget.solve_reference(root_pos, angles)
            v[1:4], v[4:8] = rp, rq
            self._bones[:, :3], self._bones[:, 3:] = lp, lq
        return self.packed.fill(v)


# ----------------------------------------------------------------------------- sink


class VmcSink(Sink):
    """Streams poses as VMC (module docstring) over UDP, never blocking; every datagram
    at most ``max_datagram`` bytes (:class:`VmcEncoder`).

    Parameters
    ----------
    destinations : "host", "host:port" strings or (host, port) (default port 39539);
        several marionettes at once
    rate_hz : bundles per second of audio time (None: every pose frame)
    mapping : optional explicit {joint index: HumanBodyBones name}
    beat_blend : a blend shape name (e.g. ``"Beat"``, or a VRM expression such as ``"A"``)
        pulsed to 1 on every beat, falling linearly to 0 over ``beat_blend_s``; None: off
    sock : injected socket (tests)
    """

    name = "vmc"

    def __init__(
        self,
        destinations: Sequence[str | tuple[str, int]] = (f"127.0.0.1:{VMC_PORT}",),
        *,
        rate_hz: float | None = None,
        mapping: dict[int, str] | None = None,
        beat_blend: str | None = None,
        beat_blend_s: float = 0.2,
        max_datagram: int = MAX_DATAGRAM_BYTES,
        sock=None,
    ) -> None:
        if not beat_blend_s > 0:
            raise ParameterError(f"VMC beat blend: the pulse must last > 0 s, got {beat_blend_s}")
        self.sender = UdpSender(destinations, default_port=VMC_PORT, sock=sock)
        self.rate = FrameRate(rate_hz)
        self._mapping = mapping
        self.beat_blend = beat_blend
        self.beat_blend_s = float(beat_blend_s)
        self.max_datagram = int(max_datagram)
        self.retarget: VmcRetarget | None = None
        self.encoder: VmcEncoder | None = None
        self._beat_t = -1e9
        self.frames_sent = 0
        self.frames_skipped = 0

    def start(self, info: ShowInfo) -> None:
        self.retarget = VmcRetarget(info.skeleton, self._mapping)
        self.encoder = VmcEncoder(self.retarget, blend=self.beat_blend, limit=self.max_datagram)

    def on_beat(self, beat: BeatInfo) -> None:
        self._beat_t = beat.t

    def blend_value(self, t: float) -> float:
        """The beat pulse at audio time t: 1 on the beat, 0 after ``beat_blend_s``."""
        return min(1.0, max(0.0, 1.0 - (t - self._beat_t) / self.beat_blend_s))

    def on_frame(self, frame: PoseFrame) -> None:
        if self.encoder is None:
            raise ParameterError("VmcSink.on_frame before start()")
        if not self.rate.due(frame.t):
            self.frames_skipped += 1
            return
        blend = self.blend_value(frame.t) if self.beat_blend is not None else 0.0
        key = (frame.index, frame.t)
        self.sender.send_many(
            self.encoder.datagrams(frame.t, frame.root_pos, frame.angles, blend, key)
        )
        self.frames_sent += 1

    def close(self) -> None:
        self.sender.close()

    def stats(self) -> dict:
        s = self.sender
        return {
            "vmc_frames_sent": self.frames_sent,
            "vmc_frames_skipped": self.frames_skipped,
            "vmc_packets": s.packets,
            "vmc_bytes": s.bytes,
            "vmc_max_datagram_bytes": s.max_bytes,
            "vmc_dropped": s.dropped,
            "vmc_errors": s.errors,
            "vmc_bones": 0 if self.retarget is None else len(self.retarget.names),
            "vmc_rate_hz": None if self.rate.period == 0 else 1.0 / self.rate.period,
            "messages": s.packets,  # datagrams sent (bundles), summed by the engine
        }
