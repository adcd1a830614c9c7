"""Small corpora built in a test's folder: chord music with optional motion, fast to train."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import soundfile as sf

from learn2dance.offline.corpus.format import Motion, write_corpus_json, write_piece
from learn2dance.realtime.motion.kinematics import Skeleton

SR = 22050
CHORDS = {
    "A": (262.0, 330.0, 392.0),
    "B": (294.0, 370.0, 440.0),
    "C": (349.0, 440.0, 523.0),
    "D": (392.0, 494.0, 587.0),
}
#: figures danced in each meter
METER_LABELS = {3: ("A", "B"), 4: ("C", "D")}
FAST = ["--states", "2", "--mix", "1", "--iter", "2", "--k-max", "3"]


def _skeleton() -> Skeleton:
    return Skeleton(["Hips", "Spine"], [-1, 0], np.array([[0, 0, 0], [0, 10, 0]]), ["ZXY"] * 2)


def chord_corpus(
    root: Path,
    meters: list[int],
    *,
    n_bars: int = 6,
    bar_s: float = 1.0,
    motion: bool = False,
    seed: int = 0,
) -> Path:
    """Pieces ``p0, p1, ...``, piece i in ``meters[i]``; bars alternate the two figures
    of the meter (METER_LABELS), starting with a random one."""
    rng = np.random.default_rng(seed)
    sk = _skeleton()
    ids = []
    t = np.arange(int(bar_s * SR)) / SR
    for i, meter in enumerate(meters):
        a, b = METER_LABELS[meter]
        first = int(rng.integers(2))
        labs = [(a, b)[(first + k) % 2] for k in range(n_bars)]
        y = np.concatenate(
            [
                0.2
                * sum(np.sin(2 * np.pi * f * t + rng.uniform(0, 6)) for f in CHORDS[lab])
                * np.exp(-2 * t)
                + 0.01 * rng.standard_normal(t.size)
                for lab in labs
            ]
            + [np.zeros(SR // 4)]
        )
        pid = f"p{i}"
        pdir = root / "pieces" / pid
        pdir.mkdir(parents=True)
        sf.write(pdir / "audio.wav", y.astype(np.float32), SR)
        mot = None
        if motion:
            n = int(n_bars * bar_s * 30)
            ang = np.zeros((n, 2, 3))
            ang[:, 1, 1] = 10 * np.sin(2 * np.pi * np.arange(n) / 30.0)
            mot = Motion(sk, 30.0, 0.0, np.tile([0.0, 90.0, 0.0], (n, 1)), ang)
        write_piece(
            root,
            pid,
            meter=meter,
            bar_times=np.arange(n_bars + 1) * bar_s,
            figures=[(lab, 1) for lab in labs],
            audio_file="audio.wav",
            sample_rate=SR,
            duration_s=y.size / SR,
            motion=mot,
            skeleton_name="sk" if motion else None,
        )
        ids.append(pid)
    write_corpus_json(root, "chords", ids, {"sk": sk} if motion else {})
    return root
