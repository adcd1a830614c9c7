"""The built-in procedural dance corpus (``l2d corpus demo``).

Everything is synthesized here in numpy, deterministically from one seed:

- **Music.** Pieces in 3/4 and 4/4 at 70-140 BPM (a few with a gradual tempo change).
  Every bar plays one of :data:`PATTERNS` (a chord, a melody and a bass note; the chord
  and melody sit in C4..D6, inside the C4..B8 region the paper's CSCC features read), over a drum
  groove whose kick on beat 1 is the loudest hit (accented downbeat). Pieces are built
  from 4- or 8-bar phrases in forms such as AABA, so bars (and phrases) repeat.
  Each performance varies velocities, timing (a few ms), timbre, tuning and noise.
- **Dance.** A 21-joint humanoid (:func:`demo_skeleton`) and :data:`FIGURES`: 12 dance
  figures, each a smooth one-bar (two for ``F04`` and ``F11``) joint-angle trajectory
  built from beat-synchronous curves (steps, knee bounces, arm swings, root yaw turns,
  sways), varied in amplitude and timing per performance. Motion is 30 fps, time-warped
  onto the bar times (figure boundaries = bar starts), blended over 0.15 s at every
  figure boundary, and lifted so the lowest foot point touches the floor (y = 0).
- **Ground truth.** A designed many-to-many mapping between patterns and figures
  (:data:`PATTERN_FIGURES`) and a figure grammar (:data:`FORBIDDEN`); every piece's
  labels obey both. Both are recorded in ``corpus.json["ground_truth"]`` and each
  piece's ``piece.json["source"]`` (see ``docs/corpus-format.md``).

Same seed -> byte-identical files (16-bit WAV without timestamps, ``.npz`` written with
fixed zip timestamps, JSON).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from learn2dance.offline.corpus.format import Motion, write_corpus_json, write_piece
from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.kinematics import Skeleton, forward_kinematics

GENERATOR = "learn2dance demo"
SKELETON_NAME = "demo"
FPS = 30.0
#: blend half-width (s) at figure boundaries
BLEND_S = 0.15

# ----------------------------------------------------------------------------- skeleton

#: (name, parent, offset cm). Rest pose: standing, arms hanging, facing +z, y up,
#: the dancer's left is +x. Root height at rest = 94 cm (toes on y = 0).
_JOINTS: list[tuple[str, str | None, tuple[float, float, float]]] = [
    ("Hips", None, (0.0, 0.0, 0.0)),
    ("Spine", "Hips", (0.0, 10.0, 0.0)),
    ("Chest", "Spine", (0.0, 16.0, 0.0)),
    ("Neck", "Chest", (0.0, 22.0, 0.0)),
    ("Head", "Neck", (0.0, 9.0, 1.0)),
    ("LeftShoulder", "Chest", (3.0, 19.0, 0.0)),
    ("LeftArm", "LeftShoulder", (14.0, 0.0, 0.0)),
    ("LeftForeArm", "LeftArm", (0.0, -28.0, 0.0)),
    ("LeftHand", "LeftForeArm", (0.0, -25.0, 0.0)),
    ("RightShoulder", "Chest", (-3.0, 19.0, 0.0)),
    ("RightArm", "RightShoulder", (-14.0, 0.0, 0.0)),
    ("RightForeArm", "RightArm", (0.0, -28.0, 0.0)),
    ("RightHand", "RightForeArm", (0.0, -25.0, 0.0)),
    ("LeftUpLeg", "Hips", (9.0, -5.0, 0.0)),
    ("LeftLeg", "LeftUpLeg", (0.0, -42.0, 0.0)),
    ("LeftFoot", "LeftLeg", (0.0, -41.0, 0.0)),
    ("LeftToe", "LeftFoot", (0.0, -6.0, 13.0)),
    ("RightUpLeg", "Hips", (-9.0, -5.0, 0.0)),
    ("RightLeg", "RightUpLeg", (0.0, -42.0, 0.0)),
    ("RightFoot", "RightLeg", (0.0, -41.0, 0.0)),
    ("RightToe", "RightFoot", (0.0, -6.0, 13.0)),
]
_END_SITES = {
    "Head": (0.0, 17.0, 2.0),
    "LeftHand": (0.0, -9.0, 0.0),
    "RightHand": (0.0, -9.0, 0.0),
    "LeftToe": (0.0, 0.0, 5.0),
    "RightToe": (0.0, 0.0, 5.0),
}
#: heel point in the foot (ankle) frame, cm: used for floor contact
_HEEL = np.array([0.0, -6.0, -4.0])


def demo_skeleton() -> Skeleton:
    """The 21-joint humanoid of the demo corpus (offsets in cm, all orders ``"ZXY"``).

    Rest pose: standing upright, arms hanging, facing +z (left = +x). With the module's
    angle conventions (``angles[..., j] = (z, x, y)`` degrees): arms and legs hang along
    -y, so a negative x angle swings a limb forward, a positive z angle raises a left
    limb sideways (negative for a right limb), and a positive knee x bends the knee.
    """
    names = [j[0] for j in _JOINTS]
    parents = [-1 if p is None else names.index(p) for _, p, _ in _JOINTS]
    offsets = np.array([o for _, _, o in _JOINTS], float)
    ends = {names.index(n): np.array(o, float) for n, o in _END_SITES.items()}
    return Skeleton(names, parents, offsets, ["ZXY"] * len(names), "cm", ends)


_SK = demo_skeleton()
_J = {n: i for i, n in enumerate(_SK.names)}
Z, X, Y = 0, 1, 2  # channel index of each axis in the "ZXY" order

# ----------------------------------------------------------------------------- music

#: The melodic/harmonic patterns (MIDI note numbers, C4 = 60; chords around C major plus
#: Eb, E7 and F# for contrast). ``chord``: sustained notes (C4..B4); ``melody``: (onset
#: beat, length beats, note) in C5..D6; ``bass``: one low note per bar (below C4, so
#: outside the CSCC range).
PATTERNS: dict[str, dict[str, Any]] = {
    # ---- 3/4
    "P0": {
        "meter": 3,
        "name": "C",
        "chord": [60, 64, 67],
        "bass": 36,
        "melody": [(0, 1, 72), (1, 1, 76), (2, 1, 79)],
    },
    "P1": {
        "meter": 3,
        "name": "F",
        "chord": [60, 65, 69],
        "bass": 41,
        "melody": [(0, 1.5, 77), (1.5, 0.5, 76), (2, 1, 81)],
    },
    "P2": {
        "meter": 3,
        "name": "G7",
        "chord": [62, 65, 67, 71],
        "bass": 43,
        "melody": [(0, 0.5, 79), (0.5, 0.5, 77), (1, 1, 74), (2, 1, 83)],
    },
    # ---- 4/4
    "P3": {
        "meter": 4,
        "name": "Am",
        "chord": [60, 64, 69],
        "bass": 45,
        "melody": [(0, 1, 76), (1, 1, 72), (2, 1.5, 81), (3.5, 0.5, 84)],
    },
    "P4": {
        "meter": 4,
        "name": "Dm",
        "chord": [62, 65, 69],
        "bass": 38,
        "melody": [(0, 0.5, 74), (0.5, 0.5, 77), (1, 1, 81), (2, 1, 86), (3, 1, 77)],
    },
    "P5": {
        "meter": 4,
        "name": "Eb",
        "chord": [63, 67, 70],
        "bass": 39,
        "melody": [(0, 2, 75), (2, 1, 79), (3, 1, 82)],
    },
    "P6": {
        "meter": 4,
        "name": "E7",
        "chord": [62, 64, 68, 71],
        "bass": 40,
        "melody": [(0, 1, 80), (1, 0.5, 83), (1.5, 0.5, 80), (2, 2, 76)],
    },
    "P7": {
        "meter": 4,
        "name": "F#",
        "chord": [61, 66, 70],
        "bass": 42,
        "melody": [(0, 1, 78), (1, 1, 85), (2, 1, 82), (3, 1, 73)],
    },
}

# ----------------------------------------------------------------------------- mapping

#: pattern -> {figure: weight}: the figures a pattern is danced with and how often
#: (weights sum to 1; the first figure dominates, so the music is informative).
PATTERN_FIGURES: dict[str, dict[str, float]] = {
    "P0": {"F00": 0.65, "F01": 0.35},
    "P1": {"F01": 0.5, "F02": 0.3, "F04": 0.2},
    "P2": {"F03": 0.6, "F04": 0.4},
    "P3": {"F05": 0.7, "F06": 0.3},
    "P4": {"F07": 0.55, "F08": 0.3, "F06": 0.15},
    "P5": {"F09": 0.7, "F02": 0.3},
    "P6": {"F10": 0.6, "F11": 0.4},
    "P7": {"F08": 0.6, "F11": 0.4},
}
#: transitions the figure grammar forbids (from, to)
FORBIDDEN: set[tuple[str, str]] = {
    ("F03", "F03"),
    ("F03", "F04"),
    ("F04", "F03"),
    ("F04", "F04"),
    ("F00", "F02"),
    ("F05", "F07"),
    ("F07", "F05"),
    ("F08", "F08"),
    ("F11", "F11"),
    ("F11", "F10"),
    ("F10", "F09"),
    ("F09", "F10"),
}

#: prob. that a repeated phrase repeats the choreography of its first occurrence
P_REPEAT_CHOREO = 0.6

# ----------------------------------------------------------------------------- figures


def _bump(x: np.ndarray) -> np.ndarray:
    """sin^2(pi x) on [0, 1], 0 outside: a smooth 0 -> 1 -> 0 pulse."""
    x = np.asarray(x, float)
    return np.where((x >= 0) & (x <= 1), np.sin(np.pi * np.clip(x, 0, 1)) ** 2, 0.0)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _down(b: np.ndarray) -> np.ndarray:
    """Per-beat bounce, 1 on each beat, 0 half-way between: 0.5 (1 + cos 2 pi b)."""
    return 0.5 * (1 + np.cos(2 * np.pi * b))


class _Pose:
    """Accumulates deviations from the base pose: ``ang`` (N, J, 3) deg, ``root`` (N, 3) cm."""

    def __init__(self, n: int) -> None:
        self.ang = np.zeros((n, _SK.n_joints, 3))
        self.root = np.zeros((n, 3))

    def add(self, joint: str, ch: int, v: np.ndarray | float) -> None:
        self.ang[:, _J[joint], ch] += v

    def arms(self, lz: Any = 0.0, rz: Any = 0.0, lx: Any = 0.0, rx: Any = 0.0) -> None:
        """Raise arms sideways (z, degrees outward) and forward (x, degrees forward)."""
        self.add("LeftArm", Z, lz)
        self.add("RightArm", Z, -np.asarray(rz))
        self.add("LeftArm", X, -np.asarray(lx))
        self.add("RightArm", X, -np.asarray(rx))

    def elbows(self, left: Any, right: Any | None = None) -> None:
        """Bend elbows (degrees, forearm forward)."""
        self.add("LeftForeArm", X, -np.asarray(left))
        self.add("RightForeArm", X, -np.asarray(left if right is None else right))

    def leg(self, side: str, lift: Any = 0.0, knee: Any = 0.0, out: Any = 0.0) -> None:
        """Hip flexion forward (deg), knee bend (deg), abduction sideways (deg)."""
        sgn = 1.0 if side == "Left" else -1.0
        self.add(f"{side}UpLeg", X, -np.asarray(lift))
        self.add(f"{side}Leg", X, knee)
        self.add(f"{side}UpLeg", Z, sgn * np.asarray(out))

    def steps(self, b: np.ndarray, lift: float, knee: float, first: str = "Left") -> None:
        """One step per beat, alternating legs: the stepping leg lifts during its beat."""
        idx = np.floor(b).astype(int)
        frac = b - idx
        bump = _bump(frac)
        first_leg = (idx % 2 == 0) if first == "Left" else (idx % 2 == 1)
        self.leg("Left", lift * bump * first_leg, knee * bump * first_leg)
        self.leg("Right", lift * bump * ~first_leg, knee * bump * ~first_leg)


def _knees(p: _Pose, amount: np.ndarray) -> None:
    """Bend both knees (deg) with matching hip flexion: a vertical bounce."""
    p.leg("Left", 0.5 * amount, amount)
    p.leg("Right", 0.5 * amount, amount)


def _fig_sway(u: np.ndarray, meter: int, p: _Pose) -> None:
    """F00 waltz sway: side-to-side weight shift, arms open, deep knee dip on beat 1."""
    s = np.sin(2 * np.pi * u)
    b = u * meter
    p.root[:, 0] += 9 * s
    p.add("Spine", Z, -6 * s)
    p.add("Neck", Z, 4 * s)
    p.arms(lz=55 + 15 * s, rz=55 - 15 * s, lx=10, rx=10)
    p.elbows(25)
    dip = _down(u) ** 2  # deepest at the downbeat
    _knees(p, 8 + 22 * dip + 6 * _down(b))
    p.leg("Left", out=5 * np.maximum(s, 0))
    p.leg("Right", out=5 * np.maximum(-s, 0))


def _fig_box(u: np.ndarray, meter: int, p: _Pose) -> None:
    """F01 box step: forward, side, close; arms in a ballroom frame; chest turns."""
    b = u * meter
    p.steps(b, lift=28, knee=35)
    p.root[:, 2] += 14 * np.sin(2 * np.pi * u)
    p.root[:, 0] += 8 * np.sin(4 * np.pi * u) * 0.5
    p.arms(lz=70, rz=60, lx=35, rx=45)
    p.elbows(70, 55)
    p.add("Chest", Y, 12 * np.sin(2 * np.pi * u))
    p.add("Head", Y, -15 * np.sin(2 * np.pi * u))


def _fig_wave(u: np.ndarray, meter: int, p: _Pose) -> None:
    """F02 arm wave: left arm up and over in the first half-bar, right in the second."""
    b = u * meter
    left = _bump(2 * u)
    right = _bump(2 * u - 1)
    p.arms(lz=150 * left + 10, rz=150 * right + 10)
    p.elbows(30 * left + 10, 30 * right + 10)
    p.add("Spine", Z, -12 * left + 12 * right)
    p.add("Head", Y, 18 * np.sin(2 * np.pi * u))
    _knees(p, 14 * _down(b))


def _fig_quarter_turn(u: np.ndarray, meter: int, p: _Pose) -> None:
    """F03 quarter turn: the body yaws 90 deg left and back while stepping, arms out."""
    b = u * meter
    p.add("Hips", Y, 90 * _bump(u))
    p.add("Head", Y, -25 * _bump(u))
    p.steps(b, lift=22, knee=30)
    p.arms(lz=80, rz=80)
    p.elbows(15)


def _fig_promenade(u: np.ndarray, meter: int, p: _Pose) -> None:
    """F04 promenade (2 bars): half turn to 180 deg in bar 1, back in bar 2, stepping
    every beat, arms in an open frame, chest leaning back."""
    b = u * meter
    yaw = np.where(u < 1, 180 * _smoothstep(u), 180 * (1 - _smoothstep(u - 1)))
    p.add("Hips", Y, yaw)
    p.steps(b, lift=20, knee=32, first="Right")
    p.arms(lz=95, rz=40, lx=0, rx=60)
    p.elbows(10, 70)
    p.add("Chest", X, -10 * _bump(u / 2))
    p.add("Head", Z, 10 * _bump(u / 2))


def _fig_march(u: np.ndarray, meter: int, p: _Pose) -> None:
    """F05 march: high knees on every beat, arms swinging opposite."""
    b = u * meter
    p.steps(b, lift=60, knee=85)
    sw = np.sin(np.pi * b)
    p.arms(lz=8, rz=8, lx=35 * sw, rx=-35 * sw)
    p.elbows(45)
    p.add("Spine", X, 6)


def _fig_sidestep_clap(u: np.ndarray, meter: int, p: _Pose) -> None:
    """F06 side step and clap: travel right and back, open-close hands on every beat."""
    b = u * meter
    p.root[:, 0] += -22 * _bump(u)
    p.leg("Right", out=22 * _bump(2 * u), knee=10 * _bump(2 * u))
    p.leg("Left", out=18 * _bump(2 * u - 1), knee=10 * _bump(2 * u - 1))
    clap = _down(b)
    p.arms(lz=35 * (1 - clap) + 5, rz=35 * (1 - clap) + 5, lx=70, rx=70)
    p.add("LeftShoulder", Y, -20 * clap)
    p.add("RightShoulder", Y, 20 * clap)
    p.elbows(35)
    _knees(p, 10 * clap)


def _fig_kick(u: np.ndarray, meter: int, p: _Pose) -> None:
    """F07 kick: a straight-leg kick forward on every second beat, arms out to the sides."""
    b = u * meter
    idx = np.floor(b).astype(int)
    frac = b - idx
    kick = (idx % 2 == 1) * _bump(frac)
    chamber = (idx % 2 == 1) * _bump(np.clip(2 * frac, 0, 1)) * (frac < 0.5)
    p.leg("Right", lift=75 * kick, knee=45 * chamber)
    _knees(p, 14 * 0.5 * (1 + np.cos(np.pi * b)))  # support-leg dip on the even beats
    p.arms(lz=90, rz=90)
    p.add("LeftArm", Y, 30 * kick)
    p.add("Spine", X, -8 * kick)


def _fig_twist(u: np.ndarray, meter: int, p: _Pose) -> None:
    """F08 twist: hips swivel left/right on alternate beats, chest counter-rotates,
    elbows bent 90 deg."""
    b = u * meter
    sw = np.sin(np.pi * b)
    p.add("Hips", Y, 25 * sw)
    p.add("Chest", Y, -35 * sw)
    p.add("Head", Y, 10 * sw)
    p.arms(lz=25, rz=25, lx=30, rx=30)
    p.elbows(90)
    _knees(p, 15 + 12 * _down(b))


def _fig_pump(u: np.ndarray, meter: int, p: _Pose) -> None:
    """F09 bounce and pump: deep knee bounce on each beat, both arms pump overhead."""
    b = u * meter
    d = _down(b)
    _knees(p, 12 + 30 * d)
    p.add("Spine", X, 10 * d)
    up = 1 - d
    p.arms(lz=60 + 95 * up, rz=60 + 95 * up)
    p.elbows(40 * d)
    p.add("Head", X, 12 * d)


def _fig_lunge(u: np.ndarray, meter: int, p: _Pose) -> None:
    """F10 lunge and reach: lunge left reaching the left arm up, then right."""
    left = _bump(2 * u)
    right = _bump(2 * u - 1)
    p.root[:, 0] += 22 * left - 22 * right
    p.leg("Left", out=30 * left + 8 * right, knee=40 * left, lift=10 * left)
    p.leg("Right", out=30 * right + 8 * left, knee=40 * right, lift=10 * right)
    p.arms(lz=150 * left + 20 * right + 10, rz=150 * right + 20 * left + 10)
    p.add("Spine", Z, -18 * left + 18 * right)
    p.add("Head", Z, 8 * left - 8 * right)
    p.add("Head", X, -10 * (left + right))


def _fig_spin_point(u: np.ndarray, meter: int, p: _Pose) -> None:
    """F11 spin and point (2 bars): half turn right with arms raised in bar 1, turn back
    in bar 2 pointing forward with the right arm and nodding on every beat."""
    b = u * meter
    yaw = np.where(u < 1, -180 * _smoothstep(u), -180 * (1 - _smoothstep(u - 1)))
    p.add("Hips", Y, yaw)
    p.steps(b, lift=18, knee=28)
    arms_up = np.where(u < 1, _bump(u), 0.0)
    point = np.where(u >= 1, _bump(u - 1), 0.0)
    p.arms(lz=120 * arms_up + 15, rz=120 * arms_up + 15, rx=95 * point)
    p.elbows(20 * arms_up, 20 * arms_up)
    p.add("Head", X, 12 * point * _down(b))


#: figure label -> (description, bars, trajectory function of (u, meter, pose))
FIGURES: dict[str, tuple[str, int, Callable[[np.ndarray, int, _Pose], None]]] = {
    "F00": ("waltz sway", 1, _fig_sway),
    "F01": ("box step", 1, _fig_box),
    "F02": ("arm wave", 1, _fig_wave),
    "F03": ("quarter turn", 1, _fig_quarter_turn),
    "F04": ("promenade (half turn and back)", 2, _fig_promenade),
    "F05": ("march", 1, _fig_march),
    "F06": ("side step and clap", 1, _fig_sidestep_clap),
    "F07": ("kick", 1, _fig_kick),
    "F08": ("twist", 1, _fig_twist),
    "F09": ("bounce and pump", 1, _fig_pump),
    "F10": ("lunge and reach", 1, _fig_lunge),
    "F11": ("spin and point", 2, _fig_spin_point),
}


def _base_pose(p: _Pose) -> None:
    p.arms(lz=10, rz=10)
    p.elbows(15)
    _knees(p, 6)


# ----------------------------------------------------------------------------- ground truth


def figure_patterns() -> dict[str, list[str]]:
    """figure -> sorted patterns it accompanies (inverse of :data:`PATTERN_FIGURES`)."""
    out: dict[str, list[str]] = {f: [] for f in FIGURES}
    for pat, figs in PATTERN_FIGURES.items():
        for f in figs:
            out[f].append(pat)
    return {f: sorted(v) for f, v in out.items()}


def figure_meters() -> dict[str, list[int]]:
    fp = figure_patterns()
    return {f: sorted({PATTERNS[p]["meter"] for p in fp[f]}) for f in FIGURES}


def allowed_transitions() -> dict[str, list[str]]:
    """figure -> figures that may follow it: those danced in a common meter, minus
    :data:`FORBIDDEN`."""
    fm = figure_meters()
    return {
        f: [g for g in FIGURES if set(fm[f]) & set(fm[g]) and (f, g) not in FORBIDDEN]
        for f in FIGURES
    }


def ground_truth() -> dict[str, Any]:
    """The designed mapping and grammar, as stored in ``corpus.json["ground_truth"]``."""
    fp = figure_patterns()
    exch = {f: sorted({g for p in fp[f] for g in PATTERN_FIGURES[p]} - {f}) for f in FIGURES}
    return {
        "generator": GENERATOR,
        "patterns": list(PATTERNS),
        "pattern_names": {p: d["name"] for p, d in PATTERNS.items()},
        "figures": list(FIGURES),
        "figure_names": {f: d[0] for f, d in FIGURES.items()},
        "figure_bars": {f: d[1] for f, d in FIGURES.items()},
        "pattern_figures": {p: list(f) for p, f in PATTERN_FIGURES.items()},
        "pattern_figure_weights": {p: dict(f) for p, f in PATTERN_FIGURES.items()},
        "figure_patterns": fp,
        "exchangeable_groups": exch,
        "allowed_transitions": allowed_transitions(),
        "forbidden_transitions": sorted([a, b] for a, b in FORBIDDEN),
        "meters": {
            "patterns": {p: d["meter"] for p, d in PATTERNS.items()},
            "figures": figure_meters(),
        },
    }


# ----------------------------------------------------------------------------- structure

_FORMS = ["AABA", "ABAB", "AABB", "ABAC", "AABAC", "ABCA"]


def _piece_structure(
    rng: np.random.Generator, meter: int
) -> tuple[list[str], list[str], list[int], int]:
    """Pattern per bar, the section letter per bar, the index within its section per bar
    and the phrase length: phrases of 4 or 8 bars in a form like AABA, 24-64 bars."""
    pats = [p for p, d in PATTERNS.items() if d["meter"] == meter]
    plen = int(rng.choice([4, 8]))
    lo, hi = math.ceil(24 / plen), 64 // plen
    n_sec = int(rng.integers(lo, hi + 1))
    form = str(rng.choice(_FORMS))
    letters = (form * (n_sec // len(form) + 1))[:n_sec]
    phrases: dict[str, list[str]] = {}
    for ch in sorted(set(letters)):
        # a phrase: mostly distinct patterns, sometimes one bar repeated
        seq = list(rng.choice(pats, size=plen, replace=True))
        if len(set(seq)) < 2:
            seq[-1] = pats[(pats.index(seq[0]) + 1) % len(pats)]
        phrases[ch] = [str(s) for s in seq]
    bar_pat, bar_sec, bar_pos = [], [], []
    for si, ch in enumerate(letters):
        bar_pat += phrases[ch]
        bar_sec += [f"{ch}{si}"] * plen
        bar_pos += list(range(plen))
    return bar_pat, bar_sec, bar_pos, plen


def _units_for(fig: str) -> list[tuple[str, int]]:
    return [(fig, k) for k in range(FIGURES[fig][1])]


def _choose_figures(
    rng: np.random.Generator, bar_pat: list[str], bar_sec: list[str], bar_pos: list[int]
) -> list[tuple[str, int]] | None:
    """Sample a figure sequence obeying the mapping and the grammar (None if none exists).

    States are bar units (figure, part). A backward pass marks which units can still
    reach the end; the forward pass samples among them by the pattern's weights and, in
    a repeated phrase, repeats the phrase's first choreography with prob. P_REPEAT_CHOREO.
    """
    n = len(bar_pat)
    allowed = allowed_transitions()
    fp = figure_patterns()
    states = [u for f in FIGURES for u in _units_for(f)]

    def ok_at(s: tuple[str, int], t: int) -> bool:
        return bar_pat[t] in fp[s[0]]

    def nexts(s: tuple[str, int]) -> list[tuple[str, int]]:
        f, k = s
        if k + 1 < FIGURES[f][1]:
            return [(f, k + 1)]
        return [(g, 0) for g in allowed[f]]

    feas = [set() for _ in range(n)]
    for t in range(n - 1, -1, -1):
        for s in states:
            if not ok_at(s, t):
                continue
            last = s[1] == FIGURES[s[0]][1] - 1
            if t == n - 1:
                if last:
                    feas[t].add(s)
            elif any(s2 in feas[t + 1] for s2 in nexts(s)):
                feas[t].add(s)
    out: list[tuple[str, int]] = []
    first_of: dict[tuple[str, int], tuple[str, int]] = {}  # (section letter, pos) -> unit
    repeat_now = False
    for t in range(n):
        starts = [s for s in states if s[1] == 0]
        cand = [s for s in (nexts(out[-1]) if out else starts) if s in feas[t]]
        if not cand:
            return None
        letter = bar_sec[t][0]
        if bar_pos[t] == 0:
            repeat_now = (letter, 0) in first_of and rng.random() < P_REPEAT_CHOREO
        prev = first_of.get((letter, bar_pos[t]))
        if len(cand) == 1:
            s = cand[0]
        elif repeat_now and prev in cand:
            s = prev
        else:
            w = np.array([PATTERN_FIGURES[bar_pat[t]][c[0]] if c[1] == 0 else 1.0 for c in cand])
            s = cand[int(rng.choice(len(cand), p=w / w.sum()))]
        first_of.setdefault((letter, bar_pos[t]), s)
        out.append(s)
    return out


# ----------------------------------------------------------------------------- tempo


def _beat_times(
    rng: np.random.Generator, n_bars: int, meter: int
) -> tuple[np.ndarray, float, float]:
    """Beat onset times (s), n_bars * meter + 1 of them (the last = end of the last bar),
    the start tempo and the end tempo (BPM). A third of the pieces change tempo
    gradually (linearly in beats over a middle stretch of the piece)."""
    bpm0 = float(rng.uniform(72, 136))
    n_beats = n_bars * meter
    bpm = np.full(n_beats, bpm0)
    bpm1 = bpm0
    if rng.random() < 0.35:
        bpm1 = float(np.clip(bpm0 * rng.uniform(0.82, 1.18), 70, 140))
        a, b = sorted(rng.uniform(0.1, 0.9, size=2))
        k = np.arange(n_beats) / n_beats
        bpm = bpm0 + (bpm1 - bpm0) * _smoothstep((k - a) / max(b - a, 1e-3))
    start = float(rng.uniform(0.4, 1.2))
    times = start + np.concatenate([[0.0], np.cumsum(60.0 / bpm)])
    return times, bpm0, bpm1


# ----------------------------------------------------------------------------- synthesis

_TABLE_N = 4096


def _wavetable(harm: np.ndarray) -> np.ndarray:
    ph = np.arange(_TABLE_N) / _TABLE_N
    k = np.arange(1, len(harm) + 1)
    tab = (harm[:, None] * np.sin(2 * np.pi * k[:, None] * ph[None, :])).sum(0)
    return tab / np.max(np.abs(tab))


def _midi_hz(m: float) -> float:
    return 440.0 * 2.0 ** ((m - 69.0) / 12.0)


class _Synth:
    """Additive note/percussion synthesis into one float buffer (wavetable oscillators)."""

    def __init__(self, n: int, sr: int, rng: np.random.Generator) -> None:
        self.buf = np.zeros(n)
        self.sr = sr
        self.rng = rng
        # per-performance timbres (slightly different harmonic mixes) and tuning
        self.tab_mel = _wavetable(np.array([1.0, 0.5, 0.33, 0.2, 0.1]) * rng.uniform(0.7, 1.3, 5))
        self.tab_chd = _wavetable(np.array([1.0, 0.35, 0.15]) * rng.uniform(0.7, 1.3, 3))
        self.tab_bass = _wavetable(np.array([1.0, 0.6, 0.2]))
        self.tune = float(rng.uniform(-0.08, 0.08))  # semitones
        self.mel_decay = float(rng.uniform(2.0, 4.0))
        self._envs: dict[float, np.ndarray] = {}
        self._ar = np.arange(int(4.0 * sr), dtype=float)

    def _place(self, t0: float, sig: np.ndarray) -> None:
        i0 = int(round(t0 * self.sr))
        if i0 >= len(self.buf):
            return
        i1 = min(len(self.buf), i0 + len(sig))
        self.buf[i0:i1] += sig[: i1 - i0]

    def _env(self, decay: float, n: int) -> np.ndarray:
        """Cached 8 ms attack + exponential decay envelope, first ``n`` samples."""
        e = self._envs.get(decay)
        if e is None or len(e) < n:
            t = np.arange(max(n, int(8.0 * self.sr))) / self.sr
            e = np.minimum(1.0, t / 0.008) * np.exp(-decay * t)
            self._envs[decay] = e
        return e[:n]

    def tone(
        self,
        t0: float,
        dur: float,
        midi: float,
        vel: float,
        tab: np.ndarray,
        decay: float,
        restrikes: tuple[tuple[float, float, float], ...] = (),
    ) -> None:
        """A note of ``dur`` s (+ 60 ms release) with 8 ms attack and exponential decay;
        ``restrikes`` (offset s, level, decay) re-articulate it softly (e.g. on each beat)."""
        rel = 0.06
        n = int((dur + rel) * self.sr)
        f = _midi_hz(midi + self.tune)
        if len(self._ar) < n:
            self._ar = np.arange(n, dtype=float)
        idx = (self._ar[:n] * (f * _TABLE_N / self.sr)).astype(np.int64) & (_TABLE_N - 1)
        env = self._env(decay, n).copy()
        for off, lev, dec in restrikes:
            i = int(off * self.sr)
            if i < n:
                env[i:] += lev * self._env(dec, n - i)
        nr = min(n, int(rel * self.sr))
        env[n - nr :] *= np.linspace(1.0, 0.0, nr)
        self._place(t0, vel * env * tab[idx])

    def kick(self, t0: float, vel: float) -> None:
        n = int(0.25 * self.sr)
        t = np.arange(n) / self.sr
        f = 50 + 90 * np.exp(-t / 0.03)
        ph = 2 * np.pi * np.cumsum(f) / self.sr
        self._place(t0, vel * np.sin(ph) * np.exp(-t / 0.08))

    def snare(self, t0: float, vel: float) -> None:
        n = int(0.18 * self.sr)
        t = np.arange(n) / self.sr
        noise = self.rng.standard_normal(n)
        noise = np.diff(noise, prepend=0.0) * 0.5
        body = np.sin(2 * np.pi * 185 * t)
        self._place(t0, vel * (0.5 * noise * np.exp(-t / 0.05) + 0.4 * body * np.exp(-t / 0.03)))

    def hat(self, t0: float, vel: float) -> None:
        n = int(0.05 * self.sr)
        t = np.arange(n) / self.sr
        noise = np.diff(self.rng.standard_normal(n + 2), n=2) * 0.25
        self._place(t0, vel * noise * np.exp(-t / 0.012))


def _synthesize(
    rng: np.random.Generator,
    beats: np.ndarray,
    meter: int,
    bar_pat: list[str],
    sr: int,
    duration_s: float,
) -> np.ndarray:
    """Render the piece: float64 mono samples at ``sr`` Hz, peak 0.9."""
    syn = _Synth(int(round(duration_s * sr)), sr, rng)
    beat_idx = np.arange(len(beats), dtype=float)
    # per-performance arrangement: some pieces double one chord tone an octave up
    # (fixed per pattern for the piece); single bars get melody ornaments (below)
    voicing = {
        p: d["chord"]
        + ([d["chord"][int(rng.integers(len(d["chord"])))] + 12] if rng.random() < 0.3 else [])
        for p, d in PATTERNS.items()
    }
    scale = np.array([0, 2, 4, 5, 7, 9, 11])

    def at(bar: int, beat: float) -> float:
        return float(np.interp(bar * meter + beat, beat_idx, beats))

    def jit() -> float:
        """Timing jitter of one onset (s)."""
        return float(rng.normal(0, 0.004))

    for bar, pat in enumerate(bar_pat):
        d = PATTERNS[pat]
        t_bar, t_end = at(bar, 0), at(bar, meter)
        accent = float(rng.uniform(0.9, 1.1))
        # chord: sustained for the bar, re-struck softly on the other beats
        for m in voicing[pat]:
            v = 0.16 * accent * rng.uniform(0.85, 1.15)
            t0 = t_bar + jit()
            re = tuple((at(bar, k) + jit() - t0, 0.35, 3.0) for k in range(1, meter))
            syn.tone(t0, t_end - t_bar, m, v, syn.tab_chd, 1.2, re)
        # melody
        melody = list(d["melody"])
        if rng.random() < 0.25:  # ornament: one non-downbeat note moves to a scale neighbour
            i = int(rng.integers(1, len(melody)))
            on, ln, m = melody[i]
            pc = scale[np.argmin(np.abs(scale - m % 12))]
            k = (int(np.nonzero(scale == pc)[0][0]) + int(rng.choice([-1, 1]))) % 7
            melody[i] = (on, ln, m - m % 12 + int(scale[k]) + (12 if k == 0 and pc == 11 else 0))
        for on, ln, m in melody:
            t0 = at(bar, on)
            dur = at(bar, on + ln) - t0
            v = 0.28 * rng.uniform(0.8, 1.2) * (1.15 if on == 0 else 1.0)
            syn.tone(t0 + jit(), 0.92 * dur, m, v, syn.tab_mel, syn.mel_decay)
        # bass on the downbeat
        syn.tone(t_bar + jit(), 0.9 * (t_end - t_bar), d["bass"], 0.22 * accent, syn.tab_bass, 1.5)
        # drums: loud kick on beat 1, softer kick mid-bar in 4/4, snare on the backbeats,
        # hats on every beat and off-beat
        syn.kick(t_bar + jit(), 0.95 * accent)
        if meter == 4:
            syn.kick(at(bar, 2) + jit(), 0.45 * rng.uniform(0.85, 1.15))
        for k in range(1, meter):
            syn.snare(at(bar, k) + jit(), 0.25 * rng.uniform(0.8, 1.2))
        for k in range(2 * meter):
            syn.hat(at(bar, k / 2) + jit(), (0.06 if k % 2 == 0 else 0.035) * rng.uniform(0.8, 1.2))
    y = syn.buf + rng.uniform(0.0003, 0.0012) * rng.standard_normal(len(syn.buf))
    return 0.9 * y / np.max(np.abs(y))


# ----------------------------------------------------------------------------- motion


def _smooth_noise(rng: np.random.Generator, n: int, dims: int, scale: float) -> np.ndarray:
    """Slowly varying noise (n, dims): random knots every 15 frames, interpolated."""
    n_knots = n // 15 + 3
    knots = rng.normal(0, scale, size=(n_knots, dims))
    x = np.arange(n) / 15.0
    out = np.empty((n, dims))
    for d in range(dims):
        out[:, d] = np.interp(x, np.arange(n_knots), knots[:, d])
    k = np.ones(9) / 9
    return np.apply_along_axis(lambda c: np.convolve(c, k, mode="same"), 0, out)


def _figure_pose(fig: str, u: np.ndarray, meter: int, rng: np.random.Generator) -> _Pose:
    """One performance of figure ``fig`` at bar phases ``u`` (0..n_bars): deviations
    from the base pose, with per-performance amplitude and timing variation."""
    nb = FIGURES[fig][1]
    a = float(rng.uniform(-0.25, 0.25))  # timing warp, monotone since |a| < 1
    uw = u + a * np.sin(2 * np.pi * u / nb) * nb / (2 * np.pi)
    p = _Pose(len(u))
    FIGURES[fig][2](uw, meter, p)
    p.ang *= rng.uniform(0.85, 1.15)
    p.ang *= rng.uniform(0.9, 1.1, size=(1, _SK.n_joints, 1))
    p.root *= rng.uniform(0.8, 1.2)
    return p


def _synthesize_motion(
    rng: np.random.Generator,
    bar_times: np.ndarray,
    meter: int,
    figures: list[tuple[str, int]],
    fps: float = FPS,
) -> tuple[np.ndarray, np.ndarray]:
    """root_pos (F, 3) cm and angles (F, J, 3) deg at ``fps`` from ``bar_times[0]`` on."""
    n = int(math.floor((bar_times[-1] - bar_times[0]) * fps)) + 1
    t = bar_times[0] + np.arange(n) / fps
    ug = np.interp(t, bar_times, np.arange(len(bar_times)))  # bar position of each frame
    ang = np.zeros((n, _SK.n_joints, 3))
    root = np.zeros((n, 3))
    base = _Pose(1)
    _base_pose(base)

    def ramp(x: np.ndarray) -> np.ndarray:
        return _smoothstep((x + 1) / 2)

    b0 = 0
    for i, (fig, nb) in enumerate(figures):
        t0 = bar_times[b0] if i > 0 else -np.inf
        t1 = bar_times[b0 + nb] if i < len(figures) - 1 else np.inf
        w = ramp((t - t0) / BLEND_S) - ramp((t - t1) / BLEND_S)
        sel = np.nonzero(w > 0)[0]
        u = np.clip(ug[sel] - b0, 0.0, float(nb))
        p = _figure_pose(fig, u, meter, rng)
        ang[sel] += w[sel, None, None] * p.ang
        root[sel] += w[sel, None] * p.root
        b0 += nb
    ang += base.ang
    ang += _smooth_noise(rng, n, _SK.n_joints * 3, 1.2).reshape(n, _SK.n_joints, 3)
    # keep a standing foot flat-ish: the ankle compensates hip + knee pitch, less so the
    # higher the leg is lifted (a kicked or lifted leg keeps its foot pointed)
    for side in ("Left", "Right"):
        hip, knee = ang[:, _J[f"{side}UpLeg"], X], ang[:, _J[f"{side}Leg"], X]
        ang[:, _J[f"{side}Foot"], X] = -0.85 * (hip + knee) / (1 + (hip / 35.0) ** 2)
    root[:, 1] = 0.0
    root[:, 1] = -foot_floor_height(root, ang)
    return root, ang


def foot_floor_height(root_pos: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Lowest foot point (toes, toe tips, heels) per frame (F,) in cm, via FK on the
    demo skeleton."""
    pos, rot = forward_kinematics(_SK, root_pos, angles)
    pts = []
    for side in ("Left", "Right"):
        toe = _J[f"{side}Toe"]
        foot = _J[f"{side}Foot"]
        pts.append(pos[:, toe, 1])
        pts.append(pos[:, toe, 1] + (rot[:, toe] @ _SK.end_sites[toe])[:, 1])
        pts.append(pos[:, foot, 1] + (rot[:, foot] @ _HEEL)[:, 1])
    return np.min(np.stack(pts, 1), axis=1)


# ----------------------------------------------------------------------------- corpus


def generate_piece(seed: int, index: int, meter: int, sample_rate: int) -> dict[str, Any]:
    """Generate one piece (no files written): a dict with ``meter``, ``bar_times`` (T+1,)
    s, ``beats`` (B, 2), ``figures`` [(label, n_bars)], ``bar_patterns``, ``audio``
    (n,) float in [-1, 1], ``duration_s``, ``root_pos`` (F, 3), ``angles`` (F, J, 3),
    ``tempo_bpm`` (start, end), ``form``."""
    rng = np.random.default_rng([seed, index])
    for _ in range(100):
        bar_pat, bar_sec, bar_pos, plen = _piece_structure(rng, meter)
        units = _choose_figures(rng, bar_pat, bar_sec, bar_pos)
        if units is not None:
            break
    else:  # pragma: no cover - the mapping always admits a path in practice
        raise ParameterError("could not build a figure sequence obeying the grammar")
    figures = [(f, FIGURES[f][1]) for f, k in units if k == 0]
    n_bars = len(bar_pat)
    beats, bpm0, bpm1 = _beat_times(rng, n_bars, meter)
    bar_times = beats[::meter]
    duration = float(bar_times[-1] + rng.uniform(1.0, 2.0))
    audio = _synthesize(rng, beats, meter, bar_pat, sample_rate, duration)
    root, ang = _synthesize_motion(rng, bar_times, meter, figures)
    beat_rows = np.stack([beats[:-1], np.arange(n_bars * meter) % meter + 1], 1)
    form = "".join(s[0] for s in dict.fromkeys(bar_sec))
    return {
        "meter": meter,
        "bar_times": bar_times,
        "beats": beat_rows,
        "figures": figures,
        "bar_patterns": bar_pat,
        "bar_sections": bar_sec,
        "phrase_bars": plen,
        "form": form,
        "audio": audio,
        "duration_s": duration,
        "root_pos": root,
        "angles": ang,
        "tempo_bpm": (bpm0, bpm1),
    }


def _piece_meters(seed: int, n_pieces: int) -> list[int]:
    """About 40% of the pieces in 3/4 (at least one of each meter when n >= 2)."""
    rng = np.random.default_rng([seed, 10**6])
    n3 = max(1, round(0.4 * n_pieces)) if n_pieces >= 2 else int(rng.random() < 0.4)
    m = np.array([3] * n3 + [4] * (n_pieces - n3))
    rng.shuffle(m)
    return [int(x) for x in m]


def generate_demo_corpus(
    out_dir: str | Path,
    *,
    seed: int = 0,
    n_pieces: int = 16,
    sample_rate: int = 22050,
    progress: Callable[[int, int, str], None] | None = None,
) -> Path:
    """Write the procedural demo corpus to ``out_dir`` and return its path.

    Parameters
    ----------
    out_dir : directory to create (existing files of the same names are overwritten)
    seed : every random choice derives from it; same seed -> byte-identical files
    n_pieces : number of pieces (>= 1); the default 16 gives about 25 min of audio
    sample_rate : audio sample rate in Hz (8000..96000)
    progress : called as ``progress(i, n_pieces, piece_id)`` after each piece
    """
    if not isinstance(n_pieces, int) or n_pieces < 1:
        raise ParameterError(f"n_pieces must be an integer >= 1, got {n_pieces!r}")
    if not 8000 <= int(sample_rate) <= 96000:
        raise ParameterError(f"sample_rate must be 8000..96000 Hz, got {sample_rate!r}")
    import soundfile as sf

    root = Path(out_dir)
    root.mkdir(parents=True, exist_ok=True)
    sk = demo_skeleton()
    ids = [f"p{i:03d}" for i in range(n_pieces)]
    for i, (pid, meter) in enumerate(zip(ids, _piece_meters(seed, n_pieces), strict=True)):
        g = generate_piece(seed, i, meter, int(sample_rate))
        pdir = root / "pieces" / pid
        pdir.mkdir(parents=True, exist_ok=True)
        pcm = np.round(g["audio"] * 32767).astype(np.int16)
        sf.write(str(pdir / "audio.wav"), pcm, int(sample_rate), subtype="PCM_16", format="WAV")
        motion = Motion(sk, FPS, float(g["bar_times"][0]), g["root_pos"], g["angles"])
        write_piece(
            root,
            pid,
            meter=meter,
            bar_times=g["bar_times"],
            figures=g["figures"],
            audio_file="audio.wav",
            sample_rate=int(sample_rate),
            duration_s=len(pcm) / int(sample_rate),
            beats=g["beats"],
            motion=motion,
            skeleton_name=SKELETON_NAME,
            source={
                "generator": GENERATOR,
                "seed": int(seed),
                "index": i,
                "bar_patterns": g["bar_patterns"],
                "bar_sections": g["bar_sections"],
                "phrase_bars": g["phrase_bars"],
                "form": g["form"],
                "tempo_bpm": [round(g["tempo_bpm"][0], 3), round(g["tempo_bpm"][1], 3)],
            },
        )
        if progress is not None:
            progress(i + 1, n_pieces, pid)
    gt = ground_truth()
    write_corpus_json(root, f"demo-seed{seed}", ids, {SKELETON_NAME: sk}, gt)
    return root
