"""Audio augmentation for beat training material (every choice from a seeded generator):
gain, EQ (random low / high shelf tilt), additive noise (white or pink at 15-40 dB SNR)
and reverb (a synthetic exponentially decaying noise impulse response, RT60 0.2-1.5 s)."""

from __future__ import annotations

import numpy as np
from scipy.signal import fftconvolve


def eq_tilt(y: np.ndarray, sr: int, rng: np.random.Generator) -> np.ndarray:
    """Random shelving: +-9 dB below ~250 Hz and above ~3 kHz, applied in the spectrum."""
    n = y.shape[0]
    Y = np.fft.rfft(y)
    f = np.fft.rfftfreq(n, 1.0 / sr)
    lo = rng.uniform(-9, 9) / (1.0 + (f / rng.uniform(150, 400)) ** 2)
    hi = rng.uniform(-9, 9) / (1.0 + (rng.uniform(2000, 5000) / np.maximum(f, 1.0)) ** 2)
    return np.fft.irfft(Y * 10.0 ** ((lo + hi) / 20.0), n).astype(np.float32)


def add_noise(y: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    snr_db = rng.uniform(15, 40)
    nz = rng.standard_normal(y.shape[0])
    if rng.random() < 0.5:  # pink: 1/f power
        Z = np.fft.rfft(nz)
        Z /= np.sqrt(np.maximum(np.arange(Z.size), 1.0))
        nz = np.fft.irfft(Z, y.shape[0])
    p_sig = float(np.mean(y**2)) + 1e-12
    nz *= np.sqrt(p_sig / (float(np.mean(nz**2)) + 1e-12) / 10.0 ** (snr_db / 10.0))
    return (y + nz).astype(np.float32)


def add_reverb(y: np.ndarray, sr: int, rng: np.random.Generator) -> np.ndarray:
    rt60 = rng.uniform(0.2, 1.5)
    n = int(rt60 * sr)
    ir = rng.standard_normal(n) * np.exp(-6.9 * np.arange(n) / n)
    ir[0] = 1.0 / rng.uniform(0.3, 1.0)  # direct sound over the tail
    ir /= np.sqrt(np.sum(ir**2))
    wet = fftconvolve(y, ir)[: y.shape[0]]
    mix = rng.uniform(0.2, 0.6)
    return ((1 - mix) * y + mix * wet).astype(np.float32)


def augment(y: np.ndarray, sr: int, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """Apply each augmentation with its probability; returns audio in [-1, 1] and what
    was applied."""
    info: dict = {}
    y = np.asarray(y, np.float32)
    if rng.random() < 0.6:
        y = eq_tilt(y, sr, rng)
        info["eq"] = True
    if rng.random() < 0.4:
        y = add_reverb(y, sr, rng)
        info["reverb"] = True
    if rng.random() < 0.4:
        y = add_noise(y, rng)
        info["noise"] = True
    peak = float(np.max(np.abs(y))) + 1e-9
    gain_db = float(rng.uniform(-24, -1))
    info["gain_db"] = round(gain_db, 1)
    return np.clip(y / peak * 10.0 ** (gain_db / 20.0), -1.0, 1.0).astype(np.float32), info
