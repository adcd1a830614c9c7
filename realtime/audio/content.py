"""Is there music in this audio? Silence, a constant (DC) signal and stationary noise
are told apart from music before a tool dances to them (``l2d synth``, ``l2d beats``;
``l2d live`` says so at the start of a file).

The measures, on the mono signal in 46 ms frames (no look at the tempo or the tracker):

- **silence**: peak below :data:`SILENCE_PEAK` (-80 dBFS);
- **DC**: the signal minus its mean has a peak below :data:`SILENCE_PEAK` but the mean
  does not (an unplugged input with an offset, a broken converter);
- **noise** (or a steady tone): the level never moves. Each frame's log power
  spectrum minus the mean log spectrum of the file (so the spectral tilt of white, pink
  or brown noise does not matter) is averaged over the frequency bins; the standard
  deviation of that broadband level over the frames is about 0.07 nats for stationary
  noise whatever its colour, 0.1-0.25 for a steady tone or mains hum, and 1.6-10 for
  music (notes, chords and beats change the level; 1.2 for quiet synthetic music over
  a -66 dBFS white noise floor). Below :data:`STEADY_LEVEL_STD` it is not music.

The threshold was set on the test tracks of ``realtime.beats.synthetic`` against
synthetic white / pink / brown noise, tones and hum; the procedural demo corpus's music
passes (``tests/realtime/audio/test_content.py``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from learn2dance.realtime.errors import AudioError

SILENCE_PEAK = 1e-4  #: -80 dBFS
STEADY_LEVEL_STD = 0.3  #: nats; the broadband level of music moves more
MIN_SECONDS = 0.5  #: shorter audio is not judged


MAX_FRAMES = 4000  #: frames judged at most (evenly spread over a long file)


def _frames(x: np.ndarray, sr: int) -> np.ndarray:
    """Up to MAX_FRAMES frames of ~46 ms, evenly spread over ``x``, float64."""
    n = 1 << int(np.round(np.log2(0.046 * sr)))
    k = x.shape[0] // n
    idx = np.unique(np.linspace(0, k - 1, min(k, MAX_FRAMES)).astype(np.int64))
    return x[: k * n].reshape(k, n)[idx].astype(np.float64)


def describe_content(y: np.ndarray, sr: int) -> str | None:
    """None when ``y`` (mono (n,) or (n, channels)) may hold music, else what it is:
    ``"silence"``, ``"a constant (DC) signal"`` or ``"noise or a steady tone ..."``."""
    x = np.asarray(y, dtype=np.float32)
    if x.ndim == 2:
        x = x.mean(axis=1)
    x = np.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0)
    if x.size < MIN_SECONDS * sr:
        return None
    if float(np.max(np.abs(x))) < SILENCE_PEAK:
        return "silence"
    ac = x - np.float32(x.mean(dtype=np.float64))
    if float(np.max(np.abs(ac))) < SILENCE_PEAK:
        return "a constant (DC) signal"
    fr = _frames(ac, sr)
    if fr.shape[0] < 4:
        return None
    p = np.abs(np.fft.rfft(fr * np.hanning(fr.shape[1]), axis=1))[:, 1:] ** 2
    logp = np.log(p + 1e-12 * p.mean() + 1e-30)
    level = (logp - logp.mean(axis=0)).mean(axis=1)  # broadband level change per frame
    if float(np.std(level)) < STEADY_LEVEL_STD:
        return "noise or a steady tone (its level never changes)"
    return None


def check_music(y: np.ndarray, sr: int, source: str | Path = "audio") -> None:
    """AudioError ("<source>: holds silence / ... : no music to dance to") unless
    :func:`describe_content` finds it may be music."""
    what = describe_content(y, sr)
    if what is not None:
        raise AudioError(f"{source}: holds {what}, no music to track or dance to (check the input)")
