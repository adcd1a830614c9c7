"""Per-bar chroma of the C4..B8 band: how well a corpus's music carries its bar patterns.

Used by ``tests.benchmarks.bench_democorpus`` (and the same measure as the demo-corpus
tests' ``bar_chroma``).
"""

from __future__ import annotations

import numpy as np


def bar_chroma(y: np.ndarray, sr: int, bar_times: np.ndarray) -> np.ndarray:
    """Mean chroma (T, 12) of each bar, unit norm, from STFT energy in C4..B8 only
    (the range of the paper's CSCC features): each bin's energy goes to its pitch class."""
    import librosa

    n_fft, hop = 4096, 1024
    s = np.abs(librosa.stft(y, n_fft=n_fft, hop_length=hop, center=True)) ** 2
    freqs = np.fft.rfftfreq(n_fft, 1 / sr)
    lo, hi = librosa.midi_to_hz(60 - 0.5), librosa.midi_to_hz(119 + 0.5)
    sel = (freqs >= lo) & (freqs <= hi)
    pc = np.round(librosa.hz_to_midi(freqs[sel])).astype(int) % 12
    proj = np.zeros((12, sel.sum()))
    proj[pc, np.arange(sel.sum())] = 1.0
    chroma = proj @ s[sel]  # (12, frames)
    t = librosa.frames_to_time(np.arange(chroma.shape[1]), sr=sr, hop_length=hop)
    out = np.empty((len(bar_times) - 1, 12))
    for i in range(len(bar_times) - 1):
        m = (t >= bar_times[i]) & (t < bar_times[i + 1])
        v = np.log1p(chroma[:, m].mean(1) / (chroma[:, m].mean() + 1e-12))
        out[i] = v / (np.linalg.norm(v) + 1e-12)
    return out
