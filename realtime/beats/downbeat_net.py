"""The beat network's downbeat evidence for the classic tracker's bar filter
(``BeatTracker(downbeats="network")``, the ``hybrid`` live tracker).

The network (:mod:`~learn2dance.realtime.beats.network`) reads the features of the network
tracker's front end (:mod:`~learn2dance.realtime.beats.logfb`: 40 log mel bands, 30 Hz -
10 kHz, of a 46 ms Hann window, and their rectified difference). Here they are computed
from the classic front end's magnitude spectrum (the same window length and shape) on
every other classic frame, so the network runs at half the classic frame rate (50 frames
per second; at 22.05 kHz a hop of 440 samples instead of the network tracker's 441) and
no second FFT is needed. At each beat, ``log(p(downbeat) / p(beat))`` over the network
frames within one frame of the beat is the evidence that the beat is a downbeat.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from learn2dance.realtime.beats.frontend import OnsetFrontend, mel_filterbank
from learn2dance.realtime.beats.kernels import downbeat_frame, row_ranges
from learn2dance.realtime.beats.logfb import FMAX, FMIN, N_BANDS, N_FEATURES
from learn2dance.realtime.beats.network import load_network

#: the evidence is clipped to +-this (nats)
CLIP = 6.0


class NetworkDownbeats:
    """Runs the network on the classic front end's spectra; :meth:`evidence` per beat."""

    def __init__(
        self, fe: OnsetFrontend, weights: str | Path | None = None, history: int = 64
    ) -> None:
        self._fe = fe
        self.fb = mel_filterbank(fe.sr, fe.n, N_BANDS, FMIN, min(FMAX, 0.5 * fe.sr))
        self._fb_lo, self._fb_hi = row_ranges(self.fb)
        self.net = load_network(weights)
        self.hop = 2 * fe.hop
        self._prev = np.zeros(N_BANDS, np.float32)
        self.features = np.zeros(N_FEATURES, np.float32)
        self._hist = int(history)  # network frames of probabilities kept
        self._pd = np.zeros(self._hist)
        self._pb = np.zeros(self._hist)
        # kernels.downbeat_frame's fixed arguments (arrays filled in place)
        self._args = (fe._mag, self.fb, self._fb_lo, self._fb_hi, self._prev, self.features)
        self._args += (*self.net.step_args, self._pd, self._pb)
        self.reset()

    def reset(self) -> None:
        self.net.reset()
        self._prev[:] = 0.0
        self._pd[:] = 0.0
        self._pb[:] = 0.0
        self.frames = 0  # network frames completed

    def on_frame(self, k: int) -> None:
        """After the classic front end's frame ``k``: network frame ``j`` is classic frame
        ``2 j + 1`` (its window ends at sample ``(j + 1) * 2 * hop``). Compiled, one call
        (``kernels.downbeat_frame``: features, GRU step, the probabilities into the
        history)."""
        if k % 2 == 0:
            return
        downbeat_frame(*self._args, self.frames % self._hist, self._fe.silent)
        self.frames += 1

    def evidence(self, beat_time_s: float) -> float:
        """``log(p(downbeat) / p(beat))``, the probabilities summed over the network frames
        whose window centre is within one network frame of the beat (0 without them)."""
        fe = self._fe
        # centre of network frame j: (j + 1) * 2 * hop / sr - n / (2 sr)
        j = int(np.rint((beat_time_s + 0.5 * fe.n / fe.sr) * fe.sr / self.hop - 1.0))
        lo, hi = max(j - 1, self.frames - self._hist, 0), min(j + 1, self.frames - 1)
        if hi < lo:
            return 0.0
        pd = pb = 0.0
        for i in range(lo, hi + 1):
            pd += self._pd[i % self._hist]
            pb += self._pb[i % self._hist]
        return float(np.clip(np.log((pd + 1e-3) / (pb + 1e-3)), -CLIP, CLIP))
