"""The tiny corpus of the corpus-format tests: 2 s of audio, 3 bars, 2 joints, built
with the format's own writers (``tests/offline/corpus``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import soundfile as sf

from learn2dance.offline.corpus.format import Motion, write_corpus_json, write_piece
from learn2dance.realtime.motion.kinematics import Skeleton

SR = 8000
BARS = [0.1, 0.7, 1.3, 1.9]  # 3 bars of 0.6 s (3/4 at 300 BPM: tiny but valid)


def _skeleton() -> Skeleton:
    return Skeleton(["Hips", "Spine"], [-1, 0], np.array([[0, 0, 0], [0, 10, 0]]), ["ZXY"] * 2)


def _motion(sk: Skeleton, n: int = 60) -> Motion:
    t = np.arange(n) / 30.0
    ang = np.zeros((n, 2, 3))
    ang[:, 1, 1] = 10 * np.sin(2 * np.pi * t)
    return Motion(sk, 30.0, 0.0, np.tile([0.0, 90.0, 0.0], (n, 1)), ang)


def make_corpus(root: Path, n_pieces: int = 2, **piece_kw) -> Path:
    """A valid tiny corpus: pieces p0, p1, ... each with audio, bars, beats, figures, motion."""
    sk = _skeleton()
    ids = [f"p{i}" for i in range(n_pieces)]
    for pid in ids:
        pdir = root / "pieces" / pid
        pdir.mkdir(parents=True)
        y = 0.1 * np.sin(2 * np.pi * 440 * np.arange(2 * SR) / SR)
        sf.write(str(pdir / "audio.wav"), y, SR, subtype="PCM_16")
        beats = np.array([[BARS[0] + 0.2 * k, k % 3 + 1] for k in range(9)])
        kw = dict(
            meter=3,
            bar_times=np.array(BARS),
            figures=[("A", 1), ("B", 2)],
            audio_file="audio.wav",
            sample_rate=SR,
            duration_s=2.0,
            beats=beats,
            motion=_motion(sk),
            skeleton_name="sk",
        )
        kw.update(piece_kw)
        write_piece(root, pid, **kw)
    write_corpus_json(root, "tiny", ids, {"sk": sk}, {"note": "test"})
    return root
