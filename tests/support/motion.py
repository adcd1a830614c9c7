"""A tiny synthetic corpus with motion (no audio) for the figure-model tests: a 5-joint
skeleton, three units ``A``, ``B`` and the 2-bar figure ``C`` (units ``C#1/2``, ``C#2/2``),
30 fps, 3/4 bars of 1.4-1.8 s, each bar a beat-synchronous curve varied per instance."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from learn2dance.offline.corpus.format import Motion, write_corpus_json, write_piece
from learn2dance.realtime.motion.kinematics import Skeleton

FPS = 30.0


def tiny_skeleton() -> Skeleton:
    return Skeleton(
        ["Hips", "Spine", "Head", "LeftLeg", "LeftFoot"],
        [-1, 0, 1, 0, 3],
        np.array([[0, 90.0, 0], [0, 20, 0], [0, 30, 0], [10, -5, 0], [0, -80, 0]]),
        ["ZXY"] * 5,
        end_sites={2: np.array([0, 15.0, 0]), 4: np.array([0, 0, 12.0])},
    )


def _bar_curve(unit: str, u: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Angles (n, 5, 3) for phase u in [0, 1) of one bar of ``unit``."""
    a = np.zeros((u.size, 5, 3))
    a[:, 0, 0] = 180.0  # root yaw at the +-180 cut: the stored data flickers across it
    amp = rng.uniform(0.85, 1.15, size=5)
    beat = np.sin(np.pi * 3 * u) ** 2  # three bumps per 3/4 bar, zero speed on the beats
    if unit == "A":
        a[:, 1, 0] = 20 * amp[0] * beat
        a[:, 3, 1] = 30 * amp[1] * np.sin(2 * np.pi * u)
    elif unit == "B":
        a[:, 2, 2] = 25 * amp[2] * beat
        a[:, 3, 1] = -20 * amp[1] * np.sin(2 * np.pi * u)
        a[:, 4, 1] = 40 * amp[3] * beat
    elif unit == "C#1/2":
        a[:, 0, 0] = 180 + 20 * u  # a turn that crosses the cut
        a[:, 1, 1] = 15 * beat
    else:  # "C#2/2"
        a[:, 0, 0] = 200 - 20 * u
        a[:, 1, 1] = -15 * beat
    a += rng.normal(0, 0.2, size=a.shape)
    return a


def tiny_corpus(root: Path, *, n_pieces: int = 3, n_bars: int = 12, seed: int = 0) -> Path:
    """Write the corpus to ``root`` and return it."""
    rng = np.random.default_rng(seed)
    sk = tiny_skeleton()
    ids = []
    for i in range(n_pieces):
        figs: list[tuple[str, int]] = []
        nb = 0
        while nb < n_bars:
            f = ("A", "B", "C")[int(rng.integers(3))]
            n = 2 if f == "C" else 1
            if nb + n > n_bars:
                f, n = "A", 1
            figs.append((f, n))
            nb += n
        units = []
        for f, n in figs:
            units += [f] if n == 1 else [f"{f}#{k + 1}/{n}" for k in range(n)]
        dur = rng.uniform(1.4, 1.8, size=n_bars)
        bars = np.concatenate([[0.5], 0.5 + np.cumsum(dur)])
        t = np.arange(int(np.floor((bars[-1] - bars[0]) * FPS)) + 1) / FPS + bars[0]
        ang = np.zeros((t.size, 5, 3))
        for b, unit in enumerate(units):
            sel = (t >= bars[b]) & (t < bars[b + 1])
            ang[sel] = _bar_curve(unit, (t[sel] - bars[b]) / dur[b], rng)
        ang[-1] = ang[-2]
        ang = (ang + 180.0) % 360.0 - 180.0  # stored wrapped, as BVH exporters do
        root_pos = np.zeros((t.size, 3))
        root_pos[:, 0] = 5 * np.sin(0.3 * t)
        beats = [[float(bars[b] + k * dur[b] / 3), k + 1] for b in range(n_bars) for k in range(3)]
        pid = f"t{i:02d}"
        write_piece(
            root,
            pid,
            meter=3,
            bar_times=bars,
            figures=figs,
            beats=np.array(beats),
            motion=Motion(sk, FPS, float(bars[0]), root_pos, ang),
            skeleton_name="tiny",
        )
        ids.append(pid)
    write_corpus_json(root, "tiny", ids, {"tiny": sk})
    return root


#: a 3-joint, 3-frame BVH with End Sites and mixed channel orders
SMALL_BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0.0 90.0 0.0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Spine
  {
    OFFSET 0.0 10.0 0.0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0.0 20.0 0.0
    }
  }
  JOINT Leg
  {
    OFFSET 10.0 -5.0 0.0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0.0 -40.0 0.0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
1.5 0.25 -3 10 20 30 0 0 0 45 0 0
1.5 0.25 -3 10 20 30 90 0 0 0 45 0
0.123456789012345 0 0 -179.999 0.5 1e-05 0 90 0 0 0 90
"""
