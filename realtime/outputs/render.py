"""The moderngl avatar: a dancer of shaded capsules on a gridded floor, with a HUD.

One :class:`Renderer` draws into any moderngl framebuffer; two backends own the context:

- :class:`HeadlessBackend`: ``moderngl.create_context(standalone=True, backend="egl")``,
  an offscreen framebuffer, :meth:`HeadlessBackend.render` returns an (H, W, 3) uint8 image;
- :class:`WindowBackend`: a glfw window (resizable, vsync). Keys: **F** fullscreen,
  **Space** pause, **Q** / **Esc** quit. Mouse: left-drag orbits, wheel zooms, right-click
  re-centres the camera.

Scene conventions: the kinematics glossary (y up, right-handed, dancer faces +z) with
lengths converted to **metres** (:func:`metres_per_unit`). The body is built once per
skeleton (:class:`BodyModel`) from the HumanBodyBones map of :mod:`.humanoid`, so the
procedural skeleton, the 23-joint ballroom one and CMU BVH skeletons all read as a human:
tapered capsules (one instanced draw call) for limbs and torso, a head with hair and a
nose (so the facing reads), a floor with a grid and a soft blob shadow (ray-cast in one
full-screen pass), and a HUD (tempo, beat dots, bar progress, current / next figure) drawn
with a font atlas rendered once from DejaVu Sans (matplotlib's bundled font) with Pillow.

:class:`AvatarSink` puts the window into the live engine as a :class:`~.sinks.Sink`.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from learn2dance.realtime.engine.sinks import BarInfo, BeatInfo, PoseFrame, ShowInfo, Sink
from learn2dance.realtime.errors import L2DError, ParameterError
from learn2dance.realtime.motion.kinematics import Skeleton, forward_kinematics
from learn2dance.realtime.outputs.humanoid import humanoid_map, metres_per_unit, rest_positions
from learn2dance.shaders import read_shader


class RenderError(L2DError):
    """No OpenGL context could be created, or a shader failed to compile."""


# ----------------------------------------------------------------------------- the body

_SPINE = ("Spine", "Chest", "UpperChest")
_FINGERS = ("Thumb", "Index", "Middle", "Ring", "Little")

#: part -> (radius at the parent end, radius at the child end) in metres for a 1.75 m body
PART_RADII: dict[str, tuple[float, float]] = {
    "pelvis": (0.088, 0.062),
    "abdomen": (0.1, 0.096),
    "torso": (0.102, 0.11),
    "chest_top": (0.095, 0.052),
    "chest_side": (0.085, 0.058),
    "clavicle": (0.06, 0.054),
    "upper_arm": (0.05, 0.038),
    "forearm": (0.037, 0.027),
    "hand": (0.03, 0.022),
    "thigh": (0.066, 0.048),
    "shin": (0.05, 0.036),
    "foot": (0.036, 0.03),
    "toe": (0.03, 0.024),
    "neck": (0.046, 0.042),
    "generic": (0.03, 0.025),
}


@dataclass
class Style:
    """Colours (linear-ish RGB 0..1) of the dancer, the floor and the sky."""

    shirt: tuple[float, float, float] = (0.74, 0.09, 0.13)
    trousers: tuple[float, float, float] = (0.10, 0.11, 0.16)
    skin: tuple[float, float, float] = (0.93, 0.72, 0.60)
    shoes: tuple[float, float, float] = (0.05, 0.05, 0.06)
    hair: tuple[float, float, float] = (0.17, 0.10, 0.07)
    generic: tuple[float, float, float] = (0.62, 0.62, 0.68)
    floor: tuple[float, float, float] = (0.42, 0.38, 0.36)
    grid: tuple[float, float, float] = (0.62, 0.58, 0.54)
    background: tuple[float, float, float] = (0.11, 0.11, 0.15)
    accent: tuple[float, float, float] = (1.0, 0.72, 0.2)
    #: opaque HUD panels behind the text (costs ~1.3 ms / frame on llvmpipe at 720p);
    #: False draws the text with a drop shadow instead
    hud_panels: bool = False


_NO_SHADOW = ("nose", "hair", "knee", "elbow")

_PART_COLOR = {
    "pelvis": "trousers",
    "thigh": "trousers",
    "shin": "trousers",
    "abdomen": "trousers",
    "torso": "shirt",
    "chest_top": "shirt",
    "chest_side": "shirt",
    "clavicle": "shirt",
    "upper_arm": "shirt",
    "forearm": "skin",
    "knee": "trousers",
    "elbow": "skin",
    "hand": "skin",
    "neck": "skin",
    "head": "skin",
    "nose": "skin",
    "hair": "hair",
    "foot": "shoes",
    "toe": "shoes",
    "generic": "generic",
}


@dataclass
class BodyModel:
    """Capsules of a skeleton's body, as points attached to joints.

    Each point ``i`` is ``pos[point_joint[i]] + G[point_joint[i]] @ point_offset[i]``
    (skeleton units, joint frame). Capsule ``c`` joins points ``cap_a[c]`` and ``cap_b[c]``
    with radii ``cap_r[c]`` (metres) and colour ``cap_color[c]``; the first ``n_shadow``
    capsules cast the floor shadow.
    """

    point_joint: np.ndarray  # (P,) int
    point_offset: np.ndarray  # (P, 3)
    cap_a: np.ndarray  # (C,) int
    cap_b: np.ndarray  # (C,) int
    cap_r: np.ndarray  # (C, 2) metres
    cap_color: np.ndarray  # (C, 3)
    parts: list[str]
    n_shadow: int  # the first n_shadow capsules cast the floor shadow
    height_m: float
    scale: float  # metres per skeleton unit
    mapping: dict[int, str] = field(default_factory=dict)

    @classmethod
    def build(
        cls, skel: Skeleton, style: Style | None = None, mapping: dict[int, str] | None = None
    ) -> BodyModel:
        """Build the capsule body of ``skel`` (HumanBodyBones map from :mod:`.humanoid`)."""
        style = style or Style()
        m = humanoid_map(skel) if mapping is None else dict(mapping)
        s = metres_per_unit(skel)
        rest = rest_positions(skel)
        ends = [rest[j] + o for j, o in skel.end_sites.items()]
        allp = np.concatenate([rest] + ([np.array(ends)] if ends else []))
        h_m = float(np.ptp(allp[:, 1])) * s
        if not 0.3 <= h_m <= 4.0:
            h_m = 1.75
        k = h_m / 1.75  # body scale relative to the reference radii
        unit_per_m = 1.0 / s
        pj: list[int] = []
        po: list[np.ndarray] = []
        point_of: dict[tuple[int, tuple[float, float, float]], int] = {}

        def point(j: int, off: np.ndarray | None = None) -> int:
            o = np.zeros(3) if off is None else np.asarray(off, float)
            key = (j, tuple(np.round(o, 9)))
            if key not in point_of:
                point_of[key] = len(pj)
                pj.append(j)
                po.append(o)
            return point_of[key]

        caps: list[tuple[int, int, float, float, str]] = []

        def add(a: int, b: int, part: str, ra: float | None = None, rb: float | None = None):
            r0, r1 = PART_RADII.get(part, PART_RADII["generic"])
            caps.append(
                (a, b, (ra if ra is not None else r0) * k, (rb if rb is not None else r1) * k, part)
            )

        def up(j: int) -> str | None:
            while j >= 0:
                if j in m:
                    return m[j]
                j = skel.parents[j]
            return None

        def down(j: int) -> str | None:
            todo = [j]
            while todo:
                i = todo.pop(0)
                if i in m:
                    return m[i]
                todo.extend(skel.children(i))
            return None

        def side_less(b: str | None) -> str:
            if b is None:
                return ""
            for pre in ("Left", "Right"):
                if b.startswith(pre):
                    return b[len(pre) :]
            return b

        def is_finger(b: str | None) -> bool:
            return b is not None and any(side_less(b).startswith(f) for f in _FINGERS)

        min_len = 0.004 * h_m * unit_per_m
        hand_fingers: dict[int, list[np.ndarray]] = {}
        seg_into: dict[int, tuple[str, float]] = {}  # joint -> (part, radius) of its bone
        for j in range(1, skel.n_joints):
            p = skel.parents[j]
            if np.linalg.norm(skel.offsets[j]) < min_len:
                continue
            bp, bd = up(p), down(j)
            sp, sd = side_less(bp), side_less(bd)
            part: str | None
            if bp is None:
                part = "generic"
            elif bp == "Hips":
                part = (
                    "pelvis"
                    if sd == "UpperLeg"
                    else ("abdomen" if sd in _SPINE + ("Neck", "Head") else "generic")
                )
            elif bp in _SPINE:
                if sd in _SPINE:
                    part = "torso"
                elif sd in ("Neck", "Head"):
                    part = "chest_top"
                elif sd in ("Shoulder", "UpperArm"):
                    part = "chest_side"
                else:
                    part = "generic"
            elif sp == "Hand":
                if is_finger(bd) or bd is None:
                    hand_fingers.setdefault(p, []).append(skel.offsets[j])
                part = None if (is_finger(bd) or bd is None) else "hand"
            elif is_finger(bp) or sp in ("Eye", "Jaw", "Head"):
                part = None
            elif sp == "Neck" and sd in ("Shoulder", "UpperArm"):
                part = "chest_side"  # skeletons whose arms hang off the neck
            else:
                part = {
                    "Shoulder": "clavicle",
                    "UpperArm": "upper_arm",
                    "LowerArm": "forearm",
                    "UpperLeg": "thigh",
                    "LowerLeg": "shin",
                    "Foot": "foot",
                    "Toes": "toe",
                    "Neck": "neck",
                }.get(sp, "generic")
            if part is not None:
                prev = seg_into.get(p)
                if prev is not None and prev[0] == part:  # a part split in links (CMU
                    r1 = PART_RADII.get(part, PART_RADII["generic"])[1]  # lButtock): keep
                    add(point(p), point(j), part, r1, r1)  # tapering, no bulge at the link
                else:
                    add(point(p), point(j), part)
                seg_into[j] = (part, caps[-1][3])
        feet_done: set[int] = set()
        for j, off in skel.end_sites.items():
            b = side_less(up(j))
            if np.linalg.norm(off) < min_len:
                continue
            if b == "Hand" and j in m:
                hand_fingers.setdefault(j, []).append(np.asarray(off))
            elif b in ("Foot", "Toes"):
                add(point(j), point(j, off), "foot" if b == "Foot" else "toe")
                feet_done.add(j)
        for j, b in m.items():
            sb = side_less(b)
            if sb == "Hand":
                offs = hand_fingers.get(j)
                if offs:
                    tip = np.mean(offs, axis=0) * 1.35
                else:
                    d = skel.offsets[j]
                    d = d / max(np.linalg.norm(d), 1e-9)
                    tip = d * 0.095 * k * unit_per_m
                add(point(j), point(j, tip), "hand")
            elif sb == "Foot" and j not in feet_done and not skel.children(j):
                add(point(j), point(j, np.array([0.0, -0.06, 0.14]) * k * unit_per_m), "foot")
            elif sb in ("LowerArm", "LowerLeg", "Hand", "Foot"):
                pass
        # knees and elbows: a slightly larger sphere so the joint reads
        radius_at: dict[int, float] = {}
        for a, _b, ra, _rb, _part in caps:
            radius_at[pj[a]] = max(radius_at.get(pj[a], 0.0), ra)
        for j, b in m.items():
            if side_less(b) in ("LowerArm", "LowerLeg") and j in radius_at:
                r = radius_at[j] * 1.08 / k
                caps.append((point(j), point(j), r * k, r * k, "knee" if "Leg" in b else "elbow"))
        # head: capsule along the head's rest up axis, hair cap behind/above, nose in front
        head = next((j for j, b in m.items() if b == "Head"), None)
        if head is not None:
            off = skel.offsets[head]
            upv = (
                off / np.linalg.norm(off)
                if np.linalg.norm(off) > 0 and off[1] > 0.7 * np.linalg.norm(off)
                else np.array([0.0, 1.0, 0.0])
            )
            fwd = np.array([0.0, 0.0, 1.0])
            fwd = fwd - upv * float(fwd @ upv)
            fwd /= np.linalg.norm(fwd)
            u = k * unit_per_m
            # the head joint is either at the skull base (CMU: a short neck bone) or at
            # the head's centre (position-derived skeletons: a long neck bone, or
            # lateral head points as children): c = head centre above the joint, metres
            lateral = any(
                abs(skel.offsets[c][0]) > 2 * abs(skel.offsets[c][1]) for c in skel.children(head)
            )
            centred = lateral or np.linalg.norm(off) * s > 0.11 * h_m
            c = 0.01 if centred else 0.0925
            add(
                point(head, upv * (c - 0.0325) * u),
                point(head, upv * (c + 0.0325) * u),
                "head",
                0.09,
                0.088,
            )
            add(
                point(head, (upv * (c + 0.022) - fwd * 0.024) * u),
                point(head, (upv * (c + 0.047) - fwd * 0.03) * u),
                "hair",
                0.089,
                0.082,
            )
            nose = point(head, (upv * (c - 0.0075) + fwd * 0.088) * u)
            add(nose, nose, "nose", 0.017, 0.017)
        # shadow casters first (the shadow pass draws the first n_shadow capsules)
        caps.sort(key=lambda c: c[4] in _NO_SHADOW)
        colors = np.array([getattr(style, _PART_COLOR.get(c[4], "generic")) for c in caps], float)
        parts = [c[4] for c in caps]
        n_shadow = sum(p not in _NO_SHADOW for p in parts)
        # rest height of the drawn body (capsule extents), for the camera's framing
        gpos0, grot0 = forward_kinematics(skel, np.zeros((1, 3)), np.zeros((1, skel.n_joints, 3)))
        pts0 = (gpos0[0][pj] + np.einsum("pab,pb->pa", grot0[0][pj], np.array(po))) * s
        ya = pts0[[c[0] for c in caps], 1]
        yb = pts0[[c[1] for c in caps], 1]
        ra, rb = np.array([c[2] for c in caps]), np.array([c[3] for c in caps])
        drawn_h = float(
            max((ya + ra).max(), (yb + rb).max()) - min((ya - ra).min(), (yb - rb).min())
        )
        if 0.3 <= drawn_h <= 4.0:
            h_m = drawn_h
        return cls(
            point_joint=np.array(pj, int),
            point_offset=np.array(po, float).reshape(-1, 3),
            cap_a=np.array([c[0] for c in caps], int),
            cap_b=np.array([c[1] for c in caps], int),
            cap_r=np.array([[c[2], c[3]] for c in caps], float).reshape(-1, 2),
            cap_color=colors.reshape(-1, 3),
            parts=parts,
            n_shadow=n_shadow,
            height_m=h_m,
            scale=s,
            mapping=m,
        )

    def points(self, gpos: np.ndarray, grot: np.ndarray) -> np.ndarray:
        """World points (P, 3) in metres from one frame's joint positions (J, 3) and
        global rotations (J, 3, 3), both in skeleton units / the skeleton's frame."""
        pj = self.point_joint
        return (gpos[pj] + np.einsum("pab,pb->pa", grot[pj], self.point_offset)) * self.scale


# ----------------------------------------------------------------------------- camera


def perspective(fovy_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """OpenGL projection matrix (4, 4) acting on column vectors."""
    f = 1.0 / math.tan(math.radians(fovy_deg) / 2)
    m = np.zeros((4, 4))
    m[0, 0] = f / aspect
    m[1, 1] = f
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """View matrix (4, 4) of a camera at ``eye`` looking at ``target`` (``up`` default +y)."""
    up = np.array([0.0, 1.0, 0.0]) if up is None else up
    f = target - eye
    f = f / np.linalg.norm(f)
    s = np.cross(f, up)
    s = s / max(np.linalg.norm(s), 1e-9)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


@dataclass
class OrbitCamera:
    """A camera that follows the dancer and frames the whole body.

    ``yaw_deg`` 0 looks at the dancer's front (camera on +z); ``pitch_deg`` > 0 looks down;
    ``zoom`` multiplies the framing distance. The follow target glides to the floor point
    under the hips with time constant ``follow_s`` (seconds of audio time).
    """

    yaw_deg: float = 28.0
    pitch_deg: float = 10.0
    zoom: float = 1.0
    fovy_deg: float = 32.0
    follow: bool = True
    follow_s: float = 0.6
    target: np.ndarray | None = None
    extent: float | None = None  # smoothed height to frame (metres above the floor)
    _last_t: float | None = None

    def orbit(self, dyaw_deg: float, dpitch_deg: float) -> None:
        self.yaw_deg = (self.yaw_deg + dyaw_deg) % 360.0
        self.pitch_deg = float(np.clip(self.pitch_deg + dpitch_deg, -5.0, 80.0))

    def zoom_by(self, factor: float) -> None:
        self.zoom = float(np.clip(self.zoom * factor, 0.25, 6.0))

    def recenter(self) -> None:
        self.target = None

    def update(self, hips_xz: np.ndarray, t: float, extent: float | None = None) -> None:
        """Follow the floor point ``hips_xz`` (metres) and the body's current height
        above the floor ``extent`` (metres; raised arms, jumps) at audio time ``t``."""
        goal = np.asarray(hips_xz, float)
        if self.target is None or self._last_t is None or not self.follow:
            self.target = goal.copy() if (self.target is None or self.follow) else self.target
            self.extent = extent
        else:
            dt = float(np.clip(t - self._last_t, 0.0, 0.5))
            a = 1.0 - math.exp(-dt / max(self.follow_s, 1e-3))
            self.target = self.target + a * (goal - self.target)
            if extent is not None:
                self.extent = (
                    extent if self.extent is None else self.extent + a * (extent - self.extent)
                )
        self._last_t = t

    def matrices(
        self, aspect: float, height_m: float, floor_y: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(viewproj (4,4), inverse viewproj (4,4), eye (3,)) for this aspect ratio."""
        tgt_xz = self.target if self.target is not None else np.zeros(2)
        if self.extent is not None:
            height_m = max(height_m, self.extent)
        target = np.array([tgt_xz[0], floor_y + 0.47 * height_m, tgt_xz[1]])
        half = math.tan(math.radians(self.fovy_deg) / 2)
        dist = 0.5 * height_m * 1.5 / half
        dist = max(dist, 0.5 * height_m * 1.0 / (half * aspect))
        dist *= self.zoom
        yaw, pitch = math.radians(self.yaw_deg), math.radians(self.pitch_deg)
        eye = target + dist * np.array(
            [math.sin(yaw) * math.cos(pitch), math.sin(pitch), math.cos(yaw) * math.cos(pitch)]
        )
        vp = perspective(self.fovy_deg, aspect, 0.05, 200.0) @ look_at(eye, target)
        return vp, np.linalg.inv(vp), eye


# ----------------------------------------------------------------------------- HUD

_FONT_PX = 48
_FIRST, _LAST = 32, 126


class FontAtlas:
    """ASCII 32..126 rendered once with Pillow from DejaVu Sans into a (R8) texture atlas.

    ``advance[c]`` and ``box[c]`` (x0, y0, x1, y1 relative to the pen at the baseline)
    are in atlas pixels at the atlas size ``px``; ``uv[c]`` is (u0, v0, u1, v1).
    """

    def __init__(self, px: int = _FONT_PX) -> None:
        from matplotlib import font_manager
        from PIL import Image, ImageDraw, ImageFont

        path = font_manager.findfont(
            font_manager.FontProperties(family="DejaVu Sans", weight="bold")
        )
        font = ImageFont.truetype(path, px)
        cell = int(px * 1.5)
        cols = 16
        rows = math.ceil((_LAST - _FIRST + 1) / cols)
        img = Image.new("L", (cols * cell, rows * cell), 0)
        draw = ImageDraw.Draw(img)
        ascent, _descent = font.getmetrics()
        self.px = px
        self.ascent = ascent
        self.advance: dict[str, float] = {}
        self.box: dict[str, tuple[float, float, float, float]] = {}
        self.uv: dict[str, tuple[float, float, float, float]] = {}
        w, h = img.size
        for i, code in enumerate(range(_FIRST, _LAST + 1)):
            ch = chr(code)
            cx, cy = (i % cols) * cell, (i // cols) * cell
            ox, oy = cx + px // 4, cy + px // 6
            draw.text((ox, oy), ch, font=font, fill=255)
            x0, y0, x1, y1 = font.getbbox(ch)
            self.advance[ch] = font.getlength(ch)
            x0, y0, x1, y1 = x0 - 1, y0 - 1, x1 + 1, y1 + 1
            self.box[ch] = (x0, y0 - ascent, x1, y1 - ascent)
            self.uv[ch] = ((ox + x0) / w, (oy + y0) / h, (ox + x1) / w, (oy + y1) / h)
        self.image = np.asarray(img, dtype=np.uint8)

    def width(self, text: str, size_px: float) -> float:
        sc = size_px / self.px
        return sum(self.advance.get(c, self.advance["?"]) for c in text) * sc


@dataclass
class HudState:
    """What the HUD shows; updated by the sink hooks (all times are audio seconds)."""

    title: str = "learn2dance"
    tempo_bpm: float = 0.0
    meter: int = 4
    beat_position: int = 0  # 1 = downbeat, 0 = none yet
    beat_index: int = -1
    last_beat_t: float = -1e9
    bar_index: int = -1
    label: str = ""
    next_label: str = ""
    bar_phase: float = 0.0
    t: float = 0.0
    paused: bool = False
    visible: bool = True

    def on_beat(self, beat: BeatInfo) -> None:
        self.beat_index, self.beat_position = beat.index, beat.position
        self.last_beat_t = beat.t
        if beat.tempo_bpm > 0:
            self.tempo_bpm = beat.tempo_bpm

    def on_bar(self, bar: BarInfo) -> None:
        self.bar_index, self.label, self.next_label = bar.index, bar.label, bar.next_label
        if bar.tempo_bpm > 0:
            self.tempo_bpm = bar.tempo_bpm
        if bar.meter > 0:
            self.meter = bar.meter

    def on_frame(self, frame: PoseFrame) -> None:
        self.t = frame.t
        self.bar_phase = float(frame.bar_phase)
        if frame.bar >= 0:
            self.bar_index = frame.bar
        if frame.label:
            self.label = frame.label


class _HudBuilder:
    """Collects HUD quads (pixels, top-left origin) into one (N, 9) vertex array:
    x, y, u, v, r, g, b, a, mode. Glyph runs are cached per (text, size)."""

    _CORNERS = np.array([[0, 0], [1, 0], [1, 1], [0, 0], [1, 1], [0, 1]], "f4")

    def __init__(self, font: FontAtlas, cache: dict) -> None:
        self.font = font
        self.parts: list[np.ndarray] = []
        self.cache = cache

    def quad(self, x0, y0, x1, y1, color, mode, uv=(0.0, 0.0, 1.0, 1.0)) -> None:
        q = np.empty((6, 9), "f4")
        c = self._CORNERS
        q[:, 0] = x0 + c[:, 0] * (x1 - x0)
        q[:, 1] = y0 + c[:, 1] * (y1 - y0)
        q[:, 2] = uv[0] + c[:, 0] * (uv[2] - uv[0])
        q[:, 3] = uv[1] + c[:, 1] * (uv[3] - uv[1])
        q[:, 4:8] = tuple(color) + ((1.0,) if len(color) == 3 else ())
        q[:, 8] = mode
        self.parts.append(q)

    def _run(self, s: str, size: float) -> tuple[np.ndarray, float]:
        key = (s, round(size, 2))
        hit = self.cache.get(key)
        if hit is not None:
            return hit
        f = self.font
        sc = size / f.px
        rows = []
        x = 0.0
        c = self._CORNERS
        for ch in s:
            if ch not in f.uv:
                ch = "?"
            if ch != " ":
                x0, y0, x1, y1 = f.box[ch]
                u0, v0, u1, v1 = f.uv[ch]
                q = np.zeros((6, 9), "f4")
                q[:, 0] = x + (x0 + c[:, 0] * (x1 - x0)) * sc
                q[:, 1] = (y0 + c[:, 1] * (y1 - y0)) * sc
                q[:, 2] = u0 + c[:, 0] * (u1 - u0)
                q[:, 3] = v0 + c[:, 1] * (v1 - v0)
                rows.append(q)
            x += f.advance[ch] * sc
        arr = np.concatenate(rows) if rows else np.zeros((0, 9), "f4")
        if len(self.cache) > 512:
            self.cache.clear()
        self.cache[key] = (arr, x)
        return arr, x

    def text(self, x, y, s, size, color, shadow: float = 0.0) -> float:
        """Draw ``s`` with its baseline at y (with a dark drop shadow offset by ``shadow``
        px when > 0); returns the pen x after the text."""
        arr, w = self._run(s, size)
        if len(arr):
            if shadow > 0:
                d = arr.copy()
                d[:, 0] += x + shadow
                d[:, 1] += y + shadow
                d[:, 4:8] = (0.0, 0.0, 0.0, 0.75)
                self.parts.append(d)
            q = arr.copy()
            q[:, 0] += x
            q[:, 1] += y
            q[:, 4:8] = tuple(color) + ((1.0,) if len(color) == 3 else ())
            self.parts.append(q)
        return x + w

    def array(self) -> np.ndarray:
        return np.concatenate(self.parts) if self.parts else np.zeros((0, 9), "f4")


# ----------------------------------------------------------------------------- renderer


class Renderer:
    """Draws one skeleton's dancer + floor + HUD into a moderngl framebuffer.

    Parameters
    ----------
    ctx : a moderngl context (from a backend)
    skeleton : the joint hierarchy of the poses to come
    style : colours (:class:`Style`)
    floor_y : floor height in skeleton units; ``None`` puts the floor under the lowest
        body point of the first pose drawn
    hud : draw the HUD

    Use :meth:`set_pose` (or :meth:`on_frame`) then :meth:`draw`.
    """

    def __init__(
        self,
        ctx,
        skeleton: Skeleton,
        *,
        style: Style | None = None,
        floor_y: float | None = None,
        hud: bool = True,
        mapping: dict[int, str] | None = None,
    ) -> None:
        self.ctx = ctx
        self.skeleton = skeleton
        self.style = style or Style()
        self.body = BodyModel.build(skeleton, self.style, mapping)
        self.camera = OrbitCamera()
        self.hud = HudState()
        self.show_hud = hud
        self._floor_y_m = None if floor_y is None else float(floor_y) * self.body.scale
        try:
            self._limb_prog = ctx.program(
                vertex_shader=read_shader("limb.vert"), fragment_shader=read_shader("limb.frag")
            )
            self._floor_prog = ctx.program(
                vertex_shader=read_shader("floor.vert"), fragment_shader=read_shader("floor.frag")
            )
            self._hud_prog = ctx.program(
                vertex_shader=read_shader("hud.vert"), fragment_shader=read_shader("hud.frag")
            )
            self._shadow_prog = ctx.program(
                vertex_shader=read_shader("shadow.vert"), fragment_shader=read_shader("shadow.frag")
            )
            self._apply_prog = ctx.program(
                vertex_shader=read_shader("shadow_apply.vert"),
                fragment_shader=read_shader("shadow_apply.frag"),
            )
        except Exception as e:  # moderngl raises its own Error type
            raise RenderError(f"shader compile/link failed: {e}") from e
        n = len(self.body.cap_a)
        if n > _MAX_CAPS:
            raise RenderError(f"skeleton needs {n} capsules, the renderer supports {_MAX_CAPS}")
        box = _box_mesh()
        rep = np.concatenate([np.c_[box, np.full(len(box), c)] for c in range(n)])
        self._mesh_vbo = ctx.buffer(rep.astype("f4").tobytes())
        self._inst = np.zeros((n, 8), dtype="f4")  # a.xyz, ra, b.xyz, rb (metres)
        self._inst_vbo = ctx.buffer(reserve=max(self._inst.nbytes, 64), dynamic=True)
        colors = np.zeros((_MAX_CAPS, 3), "f4")
        colors[:n] = self.body.cap_color
        self._limb_prog["u_color"].write(colors.tobytes())
        self._limb_vao = ctx.vertex_array(
            self._limb_prog,
            [(self._mesh_vbo, "3f 1f", "in_corner", "in_cap")],
        )
        self._n_mesh = rep.shape[0]
        self._n_inst = n
        disc, lines = _floor_meshes()
        self._disc_vbo = ctx.buffer(disc.astype("f4").tobytes())
        self._grid_vbo = ctx.buffer(lines.astype("f4").tobytes())
        self._floor_vao = ctx.vertex_array(self._floor_prog, [(self._disc_vbo, "2f", "in_xz")])
        self._grid_vao = ctx.vertex_array(self._floor_prog, [(self._grid_vbo, "2f", "in_xz")])
        self._shadow_vao = ctx.vertex_array(
            self._shadow_prog, [(self._inst_vbo, "4f 4f/i", "in_a", "in_b")]
        )
        self._apply_vao = ctx.vertex_array(self._apply_prog, [])
        self._shadow_tex = ctx.texture((_SHADOW_PX, _SHADOW_PX), 1)
        self._shadow_tex.repeat_x = self._shadow_tex.repeat_y = False
        self._shadow_fbo = ctx.framebuffer(self._shadow_tex)
        self._root_xz = np.zeros(2)
        self.font = FontAtlas()
        self._font_tex = ctx.texture(self.font.image.shape[::-1], 1, self.font.image.tobytes())
        self._font_tex.build_mipmaps()
        import moderngl

        self._font_tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        self._hud_vbo = ctx.buffer(reserve=9 * 4 * 6 * 512, dynamic=True)
        self._hud_vao = ctx.vertex_array(
            self._hud_prog,
            [(self._hud_vbo, "2f 2f 4f 1f", "in_pos", "in_uv", "in_color", "in_mode")],
        )
        self._points: np.ndarray | None = None
        self._moderngl = moderngl
        self.frames_drawn = 0
        self._text_cache: dict = {}
        self.set_rest_pose()

    # --- state ----------------------------------------------------------------------
    def set_rest_pose(self) -> None:
        """Show the rest pose (does not place the floor or move the camera's clock)."""
        j = self.skeleton.n_joints
        self._apply(np.zeros(3), np.zeros((j, 3)), 0.0, place_floor=False)
        self.camera._last_t = None

    def set_pose(self, root_pos: np.ndarray, angles: np.ndarray, t: float = 0.0) -> None:
        """Pose to draw next: ``root_pos`` (3,) skeleton units, ``angles`` (J, 3) degrees,
        at audio time ``t`` s (drives the camera's follow smoothing). The first pose set
        places the floor under the body's lowest point unless ``floor_y`` was given."""
        self._apply(root_pos, angles, t, place_floor=True)

    def _apply(self, root_pos, angles, t: float, place_floor: bool) -> None:
        ang = np.asarray(angles, float).reshape(1, self.skeleton.n_joints, 3)
        rp = np.asarray(root_pos, float).reshape(1, 3)
        gpos, grot = forward_kinematics(self.skeleton, rp, ang)
        pts = self.body.points(gpos[0], grot[0])
        self._points = pts
        a, b = pts[self.body.cap_a], pts[self.body.cap_b]
        r = self.body.cap_r
        if place_floor and self._floor_y_m is None:
            self._floor_y_m = float(min((a[:, 1] - r[:, 0]).min(), (b[:, 1] - r[:, 1]).min()))
        self._inst[:, 0:3], self._inst[:, 3] = a, r[:, 0]
        self._inst[:, 4:7], self._inst[:, 7] = b, r[:, 1]
        root_m = gpos[0, 0] * self.body.scale
        self._root_xz = np.array([root_m[0], root_m[2]])
        top = float(max((a[:, 1] + r[:, 0]).max(), (b[:, 1] + r[:, 1]).max()))
        floor = self._floor_y_m if self._floor_y_m is not None else top - self.body.height_m
        self.camera.update(self._root_xz, t, extent=(top - floor) * 1.04)

    def on_frame(self, frame: PoseFrame) -> None:
        """Take a pose frame (pose + HUD time / bar phase)."""
        self.hud.on_frame(frame)
        self.set_pose(frame.root_pos, frame.angles, frame.t)

    @property
    def floor_y(self) -> float:
        """Floor height in metres."""
        if self._floor_y_m is None:
            a = self._inst[:, 1] - self._inst[:, 3]
            b = self._inst[:, 5] - self._inst[:, 7]
            return float(min(a.min(), b.min()))
        return self._floor_y_m

    def bounds_ndc(self, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) of the body's points in normalised device coordinates (for tests)."""
        vp, _, _ = self.camera.matrices(width / height, self.body.height_m, self.floor_y)
        p = np.c_[self._points, np.ones(len(self._points))] @ vp.T
        ndc = p[:, :2] / p[:, 3:4]
        return ndc.min(axis=0), ndc.max(axis=0)

    # --- drawing --------------------------------------------------------------------
    def draw(self, fbo, width: int, height: int) -> None:
        """Draw the scene into ``fbo`` (a moderngl Framebuffer) of size width x height px."""
        ctx, mgl = self.ctx, self._moderngl
        st = self.style
        floor_y = self.floor_y
        vp, inv, eye = self.camera.matrices(width / max(height, 1), self.body.height_m, floor_y)
        ctx.disable(mgl.DEPTH_TEST | mgl.BLEND | mgl.CULL_FACE)
        center = (float(self._root_xz[0]), float(self._root_xz[1]))
        self._inst_vbo.write(self._inst.tobytes())
        vp_bytes = vp.T.astype("f4").tobytes()
        # pass 2: soft blob shadows: capsule blobs into a small texture (blend MAX), then
        # one floor quad multiplies the floor by (1 - strength * coverage)
        # the floor rectangle the shadow can reach: capsule footprints grown by their blur
        ns = self.body.n_shadow
        a4, b4 = self._inst[:ns, 0:4], self._inst[:ns, 4:8]
        reach = (
            np.maximum(a4[:, 3], b4[:, 3]) * 1.8
            + 0.3 * np.maximum(np.maximum(a4[:, 1], b4[:, 1]) - floor_y, 0.0)
            + 0.03
        )
        lo = np.minimum(a4[:, [0, 2]], b4[:, [0, 2]]) - reach[:, None]
        hi = np.maximum(a4[:, [0, 2]], b4[:, [0, 2]]) + reach[:, None]
        if ns == 0:  # nothing casts a shadow: an empty rectangle far away
            lo, hi = np.array([1e4, 1e4]), np.array([1e4 + 1e-3, 1e4 + 1e-3])
        else:
            lo, hi = lo.min(axis=0), hi.max(axis=0)
        s_center = (float(lo[0] + hi[0]) / 2, float(lo[1] + hi[1]) / 2)
        half = (float(hi[0] - lo[0]) / 2 + 1e-3, float(hi[1] - lo[1]) / 2 + 1e-3)
        sp = self._shadow_prog
        sp["u_center"].value = s_center
        sp["u_half"].value = half
        sp["u_floor_y"].value = floor_y
        ctx.enable(mgl.BLEND)
        self._shadow_fbo.use()
        ctx.viewport = (0, 0, _SHADOW_PX, _SHADOW_PX)
        ctx.clear(0.0, 0.0, 0.0, 1.0)
        ctx.blend_func = mgl.ONE, mgl.ONE
        ctx.blend_equation = mgl.MAX
        self._shadow_vao.render(mgl.TRIANGLES, vertices=6, instances=self.body.n_shadow)
        ctx.blend_equation = mgl.FUNC_ADD
        ctx.disable(mgl.BLEND)
        fbo.use()
        ctx.viewport = (0, 0, width, height)
        ctx.clear(*st.background, 1.0, depth=1.0)
        # pass 1: floor disc and grid lines (shaded per vertex: pool, fog, fade)
        fp = self._floor_prog
        fp["u_viewproj"].write(vp_bytes)
        fp["u_floor_y"].value = floor_y
        fp["u_center"].value = center
        fp["u_eye"].value = tuple(eye)
        fp["u_fog_color"].value = st.background
        fp["u_origin"].value = center
        fp["u_base_color"].value = st.floor
        fp["u_alpha"].value = 1.0
        self._floor_vao.render(mgl.TRIANGLES)
        ctx.enable(mgl.BLEND)
        ctx.blend_func = mgl.SRC_ALPHA, mgl.ONE_MINUS_SRC_ALPHA
        step = _GRID_STEP_M
        fp["u_origin"].value = (round(center[0] / step) * step, round(center[1] / step) * step)
        fp["u_base_color"].value = st.grid
        fp["u_alpha"].value = 0.7
        self._grid_vao.render(mgl.LINES)
        ctx.enable(mgl.BLEND)
        ap = self._apply_prog
        ap["u_viewproj"].write(vp_bytes)
        ap["u_center"].value = s_center
        ap["u_half"].value = half
        ap["u_floor_y"].value = floor_y
        ap["u_strength"].value = 0.72
        self._shadow_tex.use(1)
        ap["u_shadow"].value = 1
        ctx.blend_func = mgl.DST_COLOR, mgl.ZERO
        self._apply_vao.render(mgl.TRIANGLES, vertices=6)
        ctx.disable(mgl.BLEND)
        ctx.enable(mgl.DEPTH_TEST | mgl.CULL_FACE)
        lp = self._limb_prog
        lp["u_viewproj"].write(vp_bytes)
        lp["u_eye"].value = tuple(eye)
        light = np.array([0.45, 0.85, 0.55])
        lp["u_light_dir"].value = tuple(light / np.linalg.norm(light))
        lp["u_floor_y"].value = floor_y
        ua = np.zeros((_MAX_CAPS, 4), "f4")
        ub = np.zeros((_MAX_CAPS, 4), "f4")
        ua[: self._n_inst], ub[: self._n_inst] = self._inst[:, 0:4], self._inst[:, 4:8]
        lp["u_a"].write(ua.tobytes())
        lp["u_b"].write(ub.tobytes())
        self._limb_vao.render(mgl.TRIANGLES, vertices=self._n_mesh)
        ctx.disable(mgl.CULL_FACE)
        if self.show_hud and self.hud.visible:
            self._draw_hud(width, height)
        self.frames_drawn += 1

    def _draw_hud(self, width: int, height: int) -> None:
        ctx, mgl = self.ctx, self._moderngl
        hud, st = self.hud, self.style
        ui = max(height / 720.0, 0.35)
        hb = _HudBuilder(self.font, self._text_cache)
        pad = 18 * ui
        panel = (0.06, 0.06, 0.085, 1.0)  # opaque: no blending over big areas (cheaper)
        white = (0.96, 0.96, 0.98, 1.0)
        dim = (0.75, 0.76, 0.82, 1.0)
        acc = st.accent + (1.0,)
        # top-left: tempo, beat dots, bar number
        meter = max(int(hud.meter), 1)
        dot = 22 * ui
        pw = max(250 * ui, pad * 2 + meter * dot * 1.6)
        now_s = _clip(hud.label or "-", 28)
        next_s = _clip(hud.next_label or "-", 40)
        need = max(self.font.width(now_s, 38 * ui), self.font.width(next_s, 24 * ui))
        bw = min(width - 2 * pad, max(440 * ui, need + pad * 2 + 80 * ui))
        x0, y1 = pad, height - pad
        y0 = y1 - 104 * ui
        if st.hud_panels:  # opaque panels first (drawn without blending)
            hb.quad(pad, pad, pad + pw, pad + 128 * ui, panel, 1)
            hb.quad(x0, y0, x0 + bw, y1, panel, 1)
        n_panels = len(hb.parts) * 6
        sh = 0.0 if st.hud_panels else max(1.5 * ui, 1.0)  # drop shadow without panels
        tempo = f"{hud.tempo_bpm:5.1f}" if hud.tempo_bpm > 0 else "  ---"
        x = hb.text(pad * 2, pad + 52 * ui, tempo, 44 * ui, white, sh)
        hb.text(x + 8 * ui, pad + 52 * ui, "BPM", 20 * ui, dim, sh)
        flash = (
            math.exp(-max(hud.t - hud.last_beat_t, 0.0) / 0.18) if hud.t >= hud.last_beat_t else 0.0
        )
        for i in range(meter):
            cx = pad * 2 + i * dot * 1.6 + dot / 2
            cy = pad + 82 * ui
            on = hud.beat_position == i + 1
            base = (0.35, 0.36, 0.42)
            col = acc[:3] if i == 0 else (0.55, 0.85, 1.0)
            c = tuple(
                b + (cc - b) * (0.35 + 0.65 * flash if on else 0.0)
                for b, cc in zip(base, col, strict=True)
            )
            r = dot / 2 * (1.0 + (0.35 * flash if on else 0.0))
            if sh:
                rr = r + sh
                hb.quad(cx - rr, cy - rr, cx + rr, cy + rr, (0.0, 0.0, 0.0, 0.6), 2)
            hb.quad(cx - r, cy - r, cx + r, cy + r, c + (1.0,), 2)
        bar = f"bar {hud.bar_index + 1}" if hud.bar_index >= 0 else "bar -"
        hb.text(pad * 2, pad + 118 * ui, bar, 20 * ui, dim, sh)
        hb.text(pad * 2 + 110 * ui, pad + 118 * ui, f"{hud.t:7.2f} s", 20 * ui, dim, sh)
        # bottom: current and next figure, bar progress
        hb.text(x0 + pad, y0 + 30 * ui, "NOW", 18 * ui, acc, sh)
        hb.text(x0 + pad + 70 * ui, y0 + 44 * ui, now_s, 38 * ui, white, sh)
        hb.text(x0 + pad, y0 + 78 * ui, "NEXT", 18 * ui, dim, sh)
        hb.text(x0 + pad + 70 * ui, y0 + 80 * ui, next_s, 24 * ui, (0.88, 0.88, 0.92, 1.0), sh)
        px0, px1 = x0 + pad, x0 + bw - pad
        py = y1 - 12 * ui
        hb.quad(px0, py, px1, py + 5 * ui, (0.12, 0.12, 0.15, 0.85), 1)
        ph = float(np.clip(hud.bar_phase, 0.0, 1.0))
        hb.quad(px0, py, px0 + (px1 - px0) * ph, py + 5 * ui, acc, 1)
        # top-right: title and pause state
        title = hud.title + ("   PAUSED" if hud.paused else "")
        tw = self.font.width(title, 20 * ui)
        hb.text(width - pad - tw, pad + 24 * ui, title, 20 * ui, dim, sh)
        arr = hb.array()
        nbytes = arr.nbytes
        if nbytes > self._hud_vbo.size:
            self._hud_vbo.orphan(nbytes * 2)
        self._hud_vbo.write(arr.tobytes())
        ctx.disable(mgl.DEPTH_TEST | mgl.BLEND)
        self._hud_prog["u_screen"].value = (float(width), float(height))
        self._font_tex.use(0)
        self._hud_prog["u_font"].value = 0
        if n_panels:
            self._hud_prog["u_solid"].value = 1
            self._hud_vao.render(mgl.TRIANGLES, vertices=n_panels)
            self._hud_prog["u_solid"].value = 0
        ctx.enable(mgl.BLEND)
        ctx.blend_func = mgl.SRC_ALPHA, mgl.ONE_MINUS_SRC_ALPHA
        self._hud_vao.render(mgl.TRIANGLES, vertices=arr.shape[0] - n_panels, first=n_panels)
        ctx.disable(mgl.BLEND)

    def release(self) -> None:
        for obj in (
            self._apply_vao,
            self._apply_prog,
            self._shadow_fbo,
            self._shadow_tex,
            self._disc_vbo,
            self._grid_vbo,
            self._grid_vao,
            self._shadow_vao,
            self._shadow_prog,
            self._limb_vao,
            self._floor_vao,
            self._hud_vao,
            self._mesh_vbo,
            self._inst_vbo,
            self._hud_vbo,
            self._font_tex,
            self._limb_prog,
            self._floor_prog,
            self._hud_prog,
        ):
            obj.release()


def _clip(s: str, n: int) -> str:
    return s if len(s) <= n else s[: n - 1] + "~"


_GRID_STEP_M = 0.5  # grid line spacing, metres
_SHADOW_PX = 128  # side of the shadow coverage texture, pixels
_MAX_CAPS = 64  # must match MAX_CAPS in limb.vert


def _floor_meshes(
    radius_m: float = 26.0, half_grid_m: float = 6.0
) -> tuple[np.ndarray, np.ndarray]:
    """Floor geometry around the origin, metres: a radial disc as triangles (V, 2) (denser
    near the centre) and grid lines as line-segment vertex pairs (L, 2), subdivided so
    the per-vertex fog and pool vary smoothly along them."""
    n_ring, n_sec = 9, 28
    radii = radius_m * (np.arange(n_ring + 1) / n_ring) ** 2
    ang = 2 * np.pi * np.arange(n_sec + 1) / n_sec
    tris = []
    for i in range(n_ring):
        r0, r1 = radii[i], radii[i + 1]
        for k in range(n_sec):
            a0, a1 = ang[k], ang[k + 1]
            p00 = (r0 * np.cos(a0), r0 * np.sin(a0))
            p01 = (r0 * np.cos(a1), r0 * np.sin(a1))
            p10 = (r1 * np.cos(a0), r1 * np.sin(a0))
            p11 = (r1 * np.cos(a1), r1 * np.sin(a1))
            tris.extend([p00, p10, p11, p00, p11, p01])
    ks = np.arange(-half_grid_m, half_grid_m + 1e-9, _GRID_STEP_M)
    t = np.linspace(-half_grid_m, half_grid_m, 7)
    segs = []
    for k in ks:
        for a, b in zip(t[:-1], t[1:], strict=True):
            segs.extend([(k, a), (k, b), (a, k), (b, k)])
    lines = np.array(segs, float)
    # order as pairs: (k,a)-(k,b) and (a,k)-(b,k)
    lines = lines.reshape(-1, 4, 2)[:, [0, 1, 2, 3]].reshape(-1, 2)
    return np.array(tris, float), lines


def _box_mesh() -> np.ndarray:
    """The 12 outward-facing (counter-clockwise) triangles of the cube [-1, 1]^3: (36, 3)."""
    faces = [
        ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
        ((-1, 0, 0), (0, 0, 1), (0, 1, 0)),
        ((0, 1, 0), (0, 0, 1), (1, 0, 0)),
        ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
        ((0, 0, 1), (1, 0, 0), (0, 1, 0)),
        ((0, 0, -1), (0, 1, 0), (1, 0, 0)),
    ]
    tris = []
    for n, u, v in faces:
        n, u, v = np.array(n), np.array(u), np.array(v)
        c = [n - u - v, n + u - v, n + u + v, n - u + v]
        tris.extend([c[0], c[1], c[2], c[0], c[2], c[3]])
    return np.array(tris, float)


# ----------------------------------------------------------------------------- backends


def _egl_release_thread() -> None:
    """Unbind any EGL context from this thread (``eglReleaseThread``). A thread that
    used the headless EGL backend must do this before GLX (glfw's window context) can
    make a context current, or X fails with BadAccess in X_GLXMakeCurrent."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("EGL") or "libEGL.so.1"
    try:
        lib = ctypes.CDLL(name)
        lib.eglReleaseThread()
    except (OSError, AttributeError):  # no EGL on this machine: nothing to release
        pass


class HeadlessBackend:
    """An offscreen EGL context (Mesa llvmpipe on CPU) and framebuffer.

    Parameters
    ----------
    size : (width, height) in pixels
    samples : MSAA samples (0 = off; 4 costs ~2x on llvmpipe)
    """

    def __init__(self, size: tuple[int, int] = (1280, 720), *, samples: int = 0) -> None:
        import moderngl

        w, h = (int(size[0]), int(size[1]))
        if w < 16 or h < 16:
            raise ParameterError(f"render size must be at least 16x16 px, got {w}x{h}")
        try:
            self.ctx = moderngl.create_context(standalone=True, backend="egl")
        except Exception as e:
            raise RenderError(
                f"cannot create a headless EGL context ({e}); is Mesa EGL installed?"
            ) from e
        limit = int(self.ctx.info.get("GL_MAX_RENDERBUFFER_SIZE") or 0)
        if limit and max(w, h) > limit:
            self.ctx.release()
            _egl_release_thread()
            raise ParameterError(
                f"render size {w}x{h} is larger than this OpenGL driver's limit "
                f"({limit} px per side)"
            )
        self.size = (w, h)
        self.samples = int(samples)
        self._color = self.ctx.renderbuffer((w, h), 4, samples=self.samples)
        self._depth = self.ctx.depth_renderbuffer((w, h), samples=self.samples)
        self.fbo = self.ctx.framebuffer(self._color, self._depth)
        if self.samples:
            self._rcolor = self.ctx.renderbuffer((w, h), 4)
            self._resolve = self.ctx.framebuffer(self._rcolor)
        else:
            self._resolve = self.fbo
        self._buf = bytearray(w * h * 3)

    def renderer(self, skeleton: Skeleton, **kw) -> Renderer:
        """A :class:`Renderer` on this backend's context."""
        return Renderer(self.ctx, skeleton, **kw)

    def render(self, renderer: Renderer) -> np.ndarray:
        """Draw and read back one frame: (H, W, 3) uint8, row 0 at the top."""
        w, h = self.size
        renderer.draw(self.fbo, w, h)
        if self.samples:
            self.ctx.copy_framebuffer(self._resolve, self.fbo)
        self._resolve.read_into(self._buf, components=3, alignment=1)
        return np.frombuffer(self._buf, np.uint8).reshape(h, w, 3)[::-1]

    def close(self) -> None:
        self.fbo.release()
        self.ctx.release()
        _egl_release_thread()


class WindowBackend:
    """A glfw window with an OpenGL 3.3 core context (vsync by default).

    Keys: F toggles fullscreen, Space pauses, H hides the HUD, Q or Esc quits. Mouse:
    left-drag orbits, wheel zooms, right-click re-centres. ``should_close`` and ``paused``
    are the flags. ``samples``: MSAA samples of the window (4; use 0 on a CPU renderer).
    """

    def __init__(
        self,
        size: tuple[int, int] = (1280, 720),
        *,
        title: str = "learn2dance",
        vsync: bool = True,
        fullscreen: bool = False,
        visible: bool = True,
        samples: int = 4,
    ) -> None:
        import glfw
        import moderngl

        self._glfw = glfw
        if not glfw.init():
            raise RenderError(
                "glfw.init() failed (no display? set DISPLAY or use the headless backend)"
            )
        glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
        glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
        glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
        glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
        glfw.window_hint(glfw.RESIZABLE, True)
        glfw.window_hint(glfw.VISIBLE, bool(visible))
        glfw.window_hint(glfw.SAMPLES, int(samples))
        self._windowed_size = (int(size[0]), int(size[1]))
        self.window = glfw.create_window(
            self._windowed_size[0], self._windowed_size[1], title, None, None
        )
        if not self.window:
            glfw.terminate()
            raise RenderError("glfw could not create a window with an OpenGL 3.3 context")
        _egl_release_thread()
        glfw.make_context_current(self.window)
        glfw.swap_interval(1 if vsync else 0)
        self.ctx = moderngl.create_context()
        self.should_close = False
        self.paused = False
        self.fullscreen = False
        self._drag: tuple[float, float] | None = None
        self._windowed_pos = glfw.get_window_pos(self.window)
        self.renderer_ref: Renderer | None = None
        glfw.set_key_callback(self.window, self._on_key)
        glfw.set_mouse_button_callback(self.window, self._on_button)
        glfw.set_cursor_pos_callback(self.window, self._on_cursor)
        glfw.set_scroll_callback(self.window, self._on_scroll)
        if fullscreen:
            self.toggle_fullscreen()

    def renderer(self, skeleton: Skeleton, **kw) -> Renderer:
        r = Renderer(self.ctx, skeleton, **kw)
        self.renderer_ref = r
        return r

    @property
    def size(self) -> tuple[int, int]:
        return self._glfw.get_framebuffer_size(self.window)

    # input ---------------------------------------------------------------------------
    def _on_key(self, win, key, scancode, action, mods) -> None:
        glfw = self._glfw
        if action != glfw.PRESS:
            return
        if key in (glfw.KEY_Q, glfw.KEY_ESCAPE):
            self.should_close = True
        elif key == glfw.KEY_SPACE:
            self.paused = not self.paused
        elif key == glfw.KEY_F:
            self.toggle_fullscreen()
        elif key == glfw.KEY_H and self.renderer_ref is not None:
            self.renderer_ref.hud.visible = not self.renderer_ref.hud.visible

    def _on_button(self, win, button, action, mods) -> None:
        glfw = self._glfw
        if button == glfw.MOUSE_BUTTON_LEFT:
            self._drag = glfw.get_cursor_pos(win) if action == glfw.PRESS else None
        elif button == glfw.MOUSE_BUTTON_RIGHT and action == glfw.PRESS and self.renderer_ref:
            self.renderer_ref.camera.recenter()

    def _on_cursor(self, win, x, y) -> None:
        if self._drag is not None and self.renderer_ref is not None:
            dx, dy = x - self._drag[0], y - self._drag[1]
            self.renderer_ref.camera.orbit(-dx * 0.3, dy * 0.3)
            self._drag = (x, y)

    def _on_scroll(self, win, dx, dy) -> None:
        if self.renderer_ref is not None:
            self.renderer_ref.camera.zoom_by(0.9**dy)

    def toggle_fullscreen(self) -> None:
        glfw = self._glfw
        if not self.fullscreen:
            mon = glfw.get_primary_monitor()
            mode = glfw.get_video_mode(mon) if mon else None
            if mode is None:
                return
            self._windowed_pos = glfw.get_window_pos(self.window)
            self._windowed_size = glfw.get_window_size(self.window)
            glfw.set_window_monitor(
                self.window, mon, 0, 0, mode.size.width, mode.size.height, mode.refresh_rate
            )
        else:
            x, y = self._windowed_pos
            glfw.set_window_monitor(self.window, None, x, y, *self._windowed_size, 0)
        self.fullscreen = not self.fullscreen

    # frames --------------------------------------------------------------------------
    def poll(self) -> None:
        self._glfw.poll_events()
        if self._glfw.window_should_close(self.window):
            self.should_close = True

    def present(self, renderer: Renderer) -> None:
        """Draw into the window and swap (blocks until vblank when vsync is on)."""
        w, h = self.size
        if w > 0 and h > 0:
            renderer.hud.paused = self.paused
            renderer.draw(self.ctx.screen, w, h)
        self._glfw.swap_buffers(self.window)

    def read(self) -> np.ndarray:
        """The back buffer just drawn: (H, W, 3) uint8, row 0 at the top."""
        w, h = self.size
        data = self.ctx.screen.read(viewport=(0, 0, w, h), components=3, alignment=1)
        return np.frombuffer(data, np.uint8).reshape(h, w, 3)[::-1]

    def close(self) -> None:
        try:
            self.ctx.release()
        finally:
            self._glfw.destroy_window(self.window)
            self._glfw.terminate()


# ----------------------------------------------------------------------------- sink


def _fit(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Crop / pad (black) an (H, W, 3) image to ``size`` = (W, H), anchored top-left (a
    window resized while recording keeps the recording's size)."""
    w, h = size
    out = np.zeros((h, w, 3), np.uint8)
    hh, ww = min(h, img.shape[0]), min(w, img.shape[1])
    out[:hh, :ww] = img[:hh, :ww]
    return out


class AvatarSink(Sink):
    """The avatar window as a live-engine sink.

    The window lives in its own render thread (it owns the GL context): ``on_frame`` only
    stores the newest frame, so the engine never waits for vsync or the GPU. The thread
    polls input about every 5 ms but **draws only when something changed** (a new pose,
    a beat/bar event, the camera, the window size, pause or HUD toggles; and at least
    every ``idle_redraw_s``), and at most ``max_fps`` times a second, so it does not spin
    when vsync does not block (Xvfb, software GL) and leaves the CPU to the engine. With
    ``record`` it writes each shown frame to a video through :class:`~.video.VideoWriter`
    (``l2d live --record``).

    Parameters
    ----------
    size : window size in pixels
    fullscreen, vsync : window options
    record : optional .mp4 path, written at ``record_fps`` frames per second of audio
        time (default 30; x264 "ultrafast", encoded in its own thread)
    record_audio : audio file muxed into the recording at close (file replay: the input;
        video time 0 = audio time 0)
    samples : MSAA samples of the window (4; 0 is faster on a CPU renderer)
    threaded : False draws inside ``on_frame`` instead (for tests / single-thread use)
    max_fps : redraw cap in frames per second (default: the show's pose rate, at most 120)
    idle_redraw_s : redraw at least this often when nothing changed (seconds, default 0.5)
    """

    name = "avatar"

    def __init__(
        self,
        size: tuple[int, int] = (1280, 720),
        *,
        fullscreen: bool = False,
        vsync: bool = True,
        record: str | None = None,
        record_fps: float | None = None,
        record_audio: str | None = None,
        samples: int = 4,
        threaded: bool = True,
        visible: bool = True,
        max_fps: float | None = None,
        idle_redraw_s: float = 0.5,
    ) -> None:
        if max_fps is not None and not max_fps > 0:
            raise ParameterError(f"AvatarSink max_fps must be > 0, got {max_fps}")
        self.max_fps, self.idle_redraw_s = max_fps, float(idle_redraw_s)
        self._dirty = True
        self._view_key: tuple | None = None
        self.size, self.fullscreen, self.vsync = size, fullscreen, vsync
        self.record, self.record_fps, self.record_audio = record, record_fps, record_audio
        self.threaded, self.visible, self.samples = threaded, visible, samples
        self._latest: PoseFrame | None = None
        self._events: list = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self.frames_in = 0
        self.frames_shown = 0
        self.frames_recorded = 0
        self.quit_requested = False
        self._backend: WindowBackend | None = None
        self._renderer: Renderer | None = None
        self._writer = None
        self._rec_k = 0
        self._info: ShowInfo | None = None

    def start(self, info: ShowInfo) -> None:
        self._info = info
        if self.threaded:
            self._thread = threading.Thread(target=self._run, name="l2d-avatar", daemon=True)
            self._thread.start()
            self._ready.wait(timeout=20.0)
            if self._error is not None:
                raise RenderError(f"avatar window failed: {self._error}") from self._error
        else:
            self._open()

    def _open(self) -> None:
        info = self._info
        self._backend = WindowBackend(
            self.size,
            title=info.title,
            vsync=self.vsync,
            fullscreen=self.fullscreen,
            visible=self.visible,
            samples=self.samples,
        )
        self._renderer = self._backend.renderer(info.skeleton)
        self._renderer.hud.title = info.title
        self._renderer.hud.meter = info.meter
        if self.record:
            from learn2dance.realtime.outputs.video import AsyncWriter, VideoWriter

            w, h = self._backend.size
            w, h = w - w % 2, h - h % 2
            self._writer = AsyncWriter(
                VideoWriter(
                    self.record,
                    (w, h),
                    fps=self.record_fps or 30.0,
                    audio=self.record_audio,
                    preset="ultrafast",
                )
            )

    def _drain(self) -> None:
        with self._lock:
            events, self._events = self._events, []
            frame = self._latest
            self._latest = None
        r = self._renderer
        for ev in events:
            if isinstance(ev, BeatInfo):
                r.hud.on_beat(ev)
            elif isinstance(ev, BarInfo):
                r.hud.on_bar(ev)
        if frame is not None and not self._backend.paused:
            r.on_frame(frame)

    def _view_state(self) -> tuple:
        """What, besides new poses and events, changes the picture."""
        b, r = self._backend, self._renderer
        c = r.camera
        tgt = None if c.target is None else tuple(np.round(np.asarray(c.target), 6))
        return (
            c.yaw_deg,
            c.pitch_deg,
            c.zoom,
            tgt is None,
            tuple(b.size),
            b.paused,
            r.hud.visible,
            b.fullscreen,
        )

    def _show(self) -> None:
        b = self._backend
        b.poll()
        self._drain()
        self._present()

    def _present(self) -> None:
        b = self._backend
        b.present(self._renderer)
        self.frames_shown += 1
        if self._writer is not None and not b.paused and self._renderer.frames_drawn > 0:
            # video frame k shows audio time k / fps: write every frame due by the newest
            # pose's time (repeating this image when the display runs slower than fps)
            due = int(np.floor(self._renderer.hud.t * self._writer.fps + 1e-6)) + 1
            if due > self._rec_k:
                img = b.read()
                if img.shape[:2] != (self._writer.size[1], self._writer.size[0]):
                    img = _fit(img, self._writer.size)
                else:
                    img = img.copy()  # the encoder thread keeps it
                while self._rec_k < due:
                    self._writer.write(img)
                    self._rec_k += 1
                    self.frames_recorded += 1
        if b.should_close:
            self.quit_requested = True

    def _run(self) -> None:
        try:
            self._open()
        except BaseException as e:  # reported to start()
            self._error = e
            self._ready.set()
            return
        self._ready.set()
        fps = self.max_fps or min(120.0, float(self._info.fps or 60.0))
        period = 1.0 / fps
        last = -1e9
        try:
            while not self._stop.is_set():
                b = self._backend
                b.poll()
                if b.should_close:
                    self.quit_requested = True
                key = self._view_state()
                with self._lock:
                    fresh = self._latest is not None or bool(self._events)
                changed = fresh or key != self._view_key or self._dirty
                now = time.monotonic()
                if (changed and now - last >= period) or now - last >= self.idle_redraw_s:
                    self._drain()
                    self._present()
                    self._view_key = self._view_state()
                    self._dirty = False
                    last = now
                else:
                    wait = period - (now - last) if changed else 0.005
                    time.sleep(min(max(wait, 0.0005), 0.005))
        except BaseException as e:
            self._error = e
        finally:
            try:
                self._shutdown()
            except BaseException as e:  # e.g. the recording's encoder: reported by close()
                self._error = self._error or e

    def _shutdown(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        if self._renderer is not None:
            self._renderer.release()
            self._renderer = None
        if self._backend is not None:
            self._backend.close()
            self._backend = None

    def on_beat(self, beat: BeatInfo) -> None:
        with self._lock:
            self._events.append(beat)
            del self._events[:-64]

    def on_bar(self, bar: BarInfo) -> None:
        with self._lock:
            self._events.append(bar)
            del self._events[:-64]

    def on_frame(self, frame: PoseFrame) -> None:
        self.frames_in += 1
        with self._lock:
            self._latest = frame
        if not self.threaded and self._backend is not None:
            self._show()

    def close(self) -> None:
        if self.threaded and self._thread is not None:
            self._stop.set()
            self._thread.join(timeout=10.0)
            self._thread = None
            if self.record and self._error is not None:
                raise RenderError(f"recording {self.record} failed: {self._error}") from self._error
        elif not self.threaded:
            self._shutdown()

    def stats(self) -> dict:
        return {
            "avatar_frames_in": self.frames_in,
            "avatar_frames_shown": self.frames_shown,
            "avatar_max_fps": self.max_fps or min(120.0, float(getattr(self._info, "fps", 60.0))),
            "avatar_frames_recorded": self.frames_recorded,
            "avatar_quit_requested": self.quit_requested,
            "avatar_error": None if self._error is None else str(self._error),
        }
