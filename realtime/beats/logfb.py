"""Streaming log-filterbank front end of the network tracker (50 frames per second).

Per frame: a Hann window of about 46 ms (1024 samples below 32 kHz, 2048 above) ending at
the sample counter, its magnitude spectrum through 40 triangular mel bands from 30 Hz to
10 kHz (below every supported Nyquist from 22.05 kHz up, so 22.05, 44.1 and 48 kHz input
give nearly the same features and one set of weights serves them), ``log1p(1000 x)``, and
the half-wave-rectified difference to the previous frame: 80 features. Also the window's
mean square for the silence test.

Frame t is the window that ends at sample ``(t + 1) * hop`` (``hop = round(sr / 50)``); its
time is that end minus half a window (:meth:`LogFilterbankFrontend.frame_time`), so a beat
is labelled, and reported, on the frame whose window is centred on it: the declared
analysis latency is half a window (23.2 ms).

Everything is allocated in ``__init__``; :meth:`push` re-blocks any input size.
"""

from __future__ import annotations

import numpy as np

from learn2dance.realtime.beats.frontend import RingFramer, mel_filterbank
from learn2dance.realtime.beats.kernels import logmel_features, row_ranges

FPS = 50.0
N_BANDS = 40
FMIN, FMAX = 30.0, 10000.0
N_FEATURES = 2 * N_BANDS


def frame_params(sr: int) -> tuple[int, int]:
    """``(hop, window)`` in samples at ``sr``."""
    return int(round(sr / FPS)), (2048 if sr >= 32000 else 1024)


class LogFilterbankFrontend(RingFramer):
    """Streaming features, one frame per ``hop`` samples (``features`` (80,), ``energy``)."""

    def __init__(self, sr: int) -> None:
        self.sr = int(sr)
        self.hop, self.n = frame_params(self.sr)
        self.fps = self.sr / self.hop
        n = self.n
        self.window = np.hanning(n + 1)[:-1].astype(np.float32)
        self.window *= 2.0 / self.window.sum()  # full-scale sine -> peak magnitude 1
        self.fb = mel_filterbank(self.sr, n, N_BANDS, FMIN, min(FMAX, 0.5 * self.sr))
        self._fb_lo, self._fb_hi = row_ranges(self.fb)
        #: mean squared windowed sample of a full-scale sine would be ~ sum(window^2) / 2
        self.energy_scale = 1.0 / float(np.sum(self.window**2))
        self.latency_s = 0.5 * n / self.sr
        self._alloc_ring()
        self._mag = np.zeros(n // 2 + 1, np.float32)
        self._prev = np.zeros(N_BANDS, np.float32)
        #: this frame's features (80,): log bands, then their rectified difference
        self.features = np.zeros(N_FEATURES, np.float32)
        self.reset()

    def reset(self) -> None:
        self._reset_ring()
        self._prev[:] = 0.0
        self.energy = 0.0  # mean square of the windowed frame, relative to full scale
        self.features[:] = 0.0

    def frame_time(self, t: float) -> float:
        """Audio time (s) of frame ``t`` (may be fractional): the centre of its window."""
        return ((t + 1.0) * self.hop) / self.sr - self.latency_s

    def _analyse(self, spec: np.ndarray, energy: float) -> None:
        self.energy = energy * self.energy_scale
        np.abs(spec, out=self._mag)
        logmel_features(self._mag, self.fb, self._fb_lo, self._fb_hi, self._prev, self.features)


def file_features(y: np.ndarray, sr: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Features of a whole mono file as the live front end computes them:
    ``(features (T, 80), energy (T,), fps)``."""
    fe = LogFilterbankFrontend(sr)
    x = np.asarray(y, np.float32)
    T = x.shape[0] // fe.hop
    F = np.zeros((T, N_FEATURES), np.float32)
    E = np.zeros(T, np.float64)

    def grab(t: int) -> None:
        F[t] = fe.features
        E[t] = fe.energy

    fe.push(x[: T * fe.hop], grab)
    return F, E, fe.fps
