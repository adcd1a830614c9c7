"""Building blocks of the beat and bar tracker: a streaming onset-strength front end and
the beat / bar state spaces (forward filter for live use, Viterbi for the offline mode).

Buffers are allocated once in ``__init__`` and reused per frame; the per-frame arithmetic
after the FFT is compiled (:mod:`~learn2dance.realtime.beats.kernels`).

Glossary
--------
hop : frame advance in samples, ``round(sr / 100)`` (441 at 44.1 kHz, 480 at 48 kHz,
    220 at 22.05 kHz), so the frame rate ``fps = sr / hop`` is about 100 Hz.
frame t : the analysis window that *ends* at sample ``(t + 1) * hop``; it is complete (and
    analysed) once that many samples have arrived. Its onset-strength peak lags the true
    onset by :data:`ONSET_DELAY_FRAMES` frames (measured on synthetic clicks), so the audio
    time given to frame t is ``((t + 1) * hop) / sr - delay``.
beat state space : madmom-style (Krebs et al. 2015) states (interval tau, phase k),
    k = 0..tau-1, one interval per integer number of frames between ``min_bpm`` and
    ``max_bpm``; the phase advances one frame per frame, at the end of a beat period the
    interval may change with probability ``exp(-lambda |tau'/tau - 1|)``.
"""

from __future__ import annotations

import numpy as np
from scipy.fft import rfft as _rfft

from learn2dance.realtime.beats.kernels import onset_features, reblock, row_ranges
from learn2dance.realtime.errors import ParameterError

try:
    # pocketfft's real FFT into a given buffer: what scipy.fft.rfft runs, without its
    # per-call dispatch and argument checks (about 10 us a call) and the new result array
    from scipy.fft._pocketfft.pypocketfft import r2c as _r2c
except ImportError:  # pragma: no cover - a scipy without that module
    _r2c = None

#: frames between the true onset and the frame the tracker dates it to (window centre)
ONSET_DELAY_FRAMES = 1.8


def frame_params(sr: int) -> tuple[int, int]:
    """Return ``(hop, frame_size)`` in samples for sample rate ``sr`` (Hz)."""
    hop = int(round(sr / 100.0))
    frame_size = 2048 if sr >= 32000 else 1024
    return hop, frame_size


def _mel(f: np.ndarray) -> np.ndarray:
    return 2595.0 * np.log10(1.0 + f / 700.0)


def _mel_inv(m: np.ndarray) -> np.ndarray:
    return 700.0 * (10.0 ** (m / 2595.0) - 1.0)


def mel_filterbank(
    sr: int, n_fft: int, n_bands: int = 48, fmin: float = 30.0, fmax: float = 16000.0
) -> np.ndarray:
    """Triangular mel filters, shape (n_bands, n_fft // 2 + 1), each summing to 1.

    Bands narrower than one FFT bin fall back to their nearest bin, so no band is empty.
    """
    fmax = min(fmax, sr / 2.0)
    freqs = np.arange(n_fft // 2 + 1) * sr / n_fft
    edges = _mel_inv(np.linspace(_mel(np.array(fmin)), _mel(np.array(fmax)), n_bands + 2))
    fb = np.zeros((n_bands, freqs.size), dtype=np.float64)
    for i in range(n_bands):
        lo, c, hi = edges[i], edges[i + 1], edges[i + 2]
        up = (freqs - lo) / max(c - lo, 1e-9)
        down = (hi - freqs) / max(hi - c, 1e-9)
        w = np.maximum(0.0, np.minimum(up, down))
        if w.sum() <= 0:
            w[int(np.argmin(np.abs(freqs - c)))] = 1.0
        fb[i] = w / w.sum()
    # merge duplicate single-bin bands at the bottom: keep them, they are harmless
    return fb.astype(np.float32)


def chroma_matrix(
    sr: int, n_fft: int, fmin: float = 65.0, fmax: float = 2100.0
) -> tuple[np.ndarray, int, int]:
    """Pitch-class weights, shape (12, b1 - b0), for FFT bins ``b0:b1`` (65 Hz - 2.1 kHz)."""
    freqs = np.arange(n_fft // 2 + 1) * sr / n_fft
    b0 = int(np.searchsorted(freqs, fmin))
    b1 = int(np.searchsorted(freqs, min(fmax, sr / 2.0)))
    f = freqs[b0:b1]
    pc = 12.0 * np.log2(f / 440.0) + 9.0  # 0 = C
    cm = np.zeros((12, f.size))
    for k in range(12):
        d = np.abs(((pc - k) + 6.0) % 12.0 - 6.0)
        cm[k] = np.exp(-0.5 * (d / 0.5) ** 2)
    return cm.astype(np.float32), b0, b1


#: frames windowed into one buffer and transformed by one FFT call (per ``push``)
BATCH_FRAMES = 16


def rfft_rows(frames: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``out[:] = scipy.fft.rfft(frames)`` (the same numbers) for C-contiguous rows
    ``frames`` (k, n), float32 (``out`` complex64) or float64 (complex128), ``out``
    (k, n // 2 + 1); returns ``out``."""
    if _r2c is None:  # pragma: no cover - a scipy without pocketfft's module
        out[:] = _rfft(frames)
        return out
    return _r2c(frames, (1,), True, 0, out, 1)


class RingFramer:
    """Re-blocking into a fixed hop over a ring buffer of one window (shared by the
    front ends). A subclass sets ``n`` (window), ``hop`` and ``window`` (float32, ``n``),
    calls :meth:`_alloc_ring` from ``__init__`` and :meth:`_reset_ring` from ``reset``,
    and implements ``_analyse(spec, energy)`` (one frame's spectrum, ``rfft`` of the
    windowed frame, and its energy)."""

    n: int
    hop: int
    window: np.ndarray

    def _alloc_ring(self) -> None:
        self._ring = np.zeros(self.n, np.float32)
        self._frames = np.zeros((BATCH_FRAMES, self.n), np.float32)  # windowed frames
        self._energy = np.zeros(BATCH_FRAMES)  # their sums of squares
        self._spec = np.zeros((BATCH_FRAMES, self.n // 2 + 1), np.complex64)  # their rfft

    def _reset_ring(self) -> None:
        self._ring[:] = 0.0
        self._w = 0  # ring write index
        self._fill = 0  # samples since the last frame
        self.frames = 0  # frames completed

    def push(self, x: np.ndarray, on_frame) -> None:
        """Feed mono float32 samples ``x`` (n,), calling ``on_frame(t)`` per new frame;
        non-finite samples count as 0, all are clipped to [-1, 1].

        The frames a call completes are windowed (compiled, ``kernels.reblock``) and
        transformed together, up to :data:`BATCH_FRAMES` at a time; then each is analysed
        and ``on_frame`` called, in order."""
        x = np.ascontiguousarray(x, np.float32)
        i = 0
        while i < x.shape[0]:
            k, i, self._w, self._fill = reblock(
                x, i, self._ring, self._w, self._fill, self.hop, self.window, self._frames,
                self._energy,
            )  # fmt: skip
            if k == 0:
                break
            spec = rfft_rows(self._frames[:k], self._spec[:k])  # single precision
            for j in range(k):
                self._analyse(spec[j], float(self._energy[j]))
                on_frame(self.frames)
                self.frames += 1

    def _analyse(self, spec: np.ndarray, energy: float) -> None:  # pragma: no cover
        raise NotImplementedError

    @property
    def end_s(self) -> float:
        """Audio time (s) of the last sample pushed."""
        return (self.frames * self.hop + self._fill) / self.sr


def feed_block(block, channels: int, who: str, buf: np.ndarray, push) -> None:
    """Check a block, (n,) or (n, channels), float or int16 / int32 (scaled to [-1, 1]),
    and pass it to ``push`` (a front end's :meth:`RingFramer.push` with its callback
    bound) in chunks of at most ``buf.size`` mono float32 samples, channels averaged
    (``push`` makes non-finite samples 0 and clips to [-1, 1]). ``who`` names the caller
    in errors."""
    x = np.asarray(block)
    if x.ndim == 2:
        if x.shape[1] != channels and not (channels == 1 and x.shape[1] == 1):
            raise ParameterError(
                f"{who}.process: block has {x.shape[1]} channels, expected {channels}"
            )
    elif x.ndim != 1:
        raise ParameterError(f"{who}.process: block must be (n,) or (n, channels), got {x.shape}")
    scale = 1.0 / float(np.iinfo(x.dtype).max) if x.dtype.kind in "iu" else 1.0
    step = buf.shape[0]
    for i in range(0, x.shape[0], step):
        seg = x[i : i + step]
        b = buf[: seg.shape[0]]
        if seg.ndim == 2:
            np.sum(seg, axis=1, out=b, dtype=np.float32)
            b *= 1.0 / seg.shape[1]
        else:
            b[:] = seg
        if scale != 1.0:
            b *= scale
        push(b)  # RingFramer.push: non-finite samples become 0, all are clipped


class OnsetFrontend(RingFramer):
    """Streaming spectral-flux front end at a fixed hop (re-blocks any input size).

    Per frame (complete window of ``frame_size`` samples ending at the sample counter) it
    produces: ``odf`` (mean half-wave-rectified log-mel flux), ``bands`` (that flux per
    mel band, (48,)), ``bass`` (log-energy flux
    30-180 Hz, half-wave rectified), ``chroma`` (12,) magnitude per pitch class and
    ``silent`` (window RMS below ``silence_db`` dBFS).

    Samples must already be mono float; :meth:`push` takes at most ``max_chunk`` samples
    and calls ``on_frame(t)`` for every completed frame t (features in the attributes).
    """

    def __init__(self, sr: int, *, silence_db: float = -60.0) -> None:
        self.sr = int(sr)
        self.hop, self.n = frame_params(self.sr)
        self.fps = self.sr / self.hop
        n = self.n
        self.window = np.hanning(n + 1)[:-1].astype(np.float32)
        self.window *= 2.0 / self.window.sum()  # full-scale sine -> peak magnitude 1
        self.fb = mel_filterbank(self.sr, n)
        freqs = np.arange(n // 2 + 1) * self.sr / n
        self.bass_lo = int(np.searchsorted(freqs, 30.0))
        self.bass_hi = max(int(np.searchsorted(freqs, 180.0)), self.bass_lo + 2)
        self._fb_lo, self._fb_hi = row_ranges(self.fb)
        self.cm, self.c0, self.c1 = chroma_matrix(self.sr, n)
        self._cm_t = np.ascontiguousarray(self.cm.T)
        # silence threshold on the mean squared windowed sample (window sums to 2)
        self.silence_energy = (10.0 ** (silence_db / 10.0)) * float(np.sum(self.window**2))
        # buffers
        self._alloc_ring()
        self._mag = np.zeros(n // 2 + 1, np.float32)
        self._logm_prev = np.zeros(self.fb.shape[0], np.float32)
        self._diff = np.zeros(self.fb.shape[0], np.float32)
        #: this frame's half-wave-rectified log-mel flux per band (48,), updated in place
        self.bands = self._diff
        self.chroma = np.zeros(12, np.float32)
        # the arguments of kernels.onset_features after the spectrum (arrays filled in place)
        self._onset_args = (self._mag, self.fb, self._fb_lo, self._fb_hi, self._logm_prev)
        self._onset_args += (self._diff, self.bass_lo, self.bass_hi, self._cm_t, self.c0)
        self._onset_args += (self.chroma,)
        self.reset()

    def reset(self) -> None:
        self._reset_ring()
        self._logm_prev[:] = 0.0
        self._bass_prev = 0.0
        self.odf = 0.0
        self.bass = 0.0
        self.silent = True
        self.chroma[:] = 0.0

    def frame_time(self, t: float) -> float:
        """Audio time (s) of frame index ``t`` (may be fractional)."""
        return ((t + 1.0) * self.hop) / self.sr - ONSET_DELAY_FRAMES / self.fps

    def _analyse(self, spec: np.ndarray, energy: float) -> None:
        self.odf, lb = onset_features(spec, *self._onset_args)
        self.bass = max(0.0, lb - self._bass_prev)
        self._bass_prev = lb
        self.silent = energy < self.silence_energy


class BeatStateSpace:
    """Beat-period x phase states (madmom ``BeatStateSpace`` layout), with transitions.

    Parameters
    ----------
    fps : frame rate (Hz)
    min_bpm, max_bpm : tempo range (beats per minute)
    transition_lambda : tempo-change stiffness at beat boundaries (madmom uses 100)
    tempo_prior_bpm, tempo_prior_octaves : log-normal tempo prior (centre, standard
        deviation in octaves); ``None`` disables it
    prior_strength : weight of the tempo prior in nats per second of audio (the prior's
        log-density is added at this rate to every tempo's path score)
    obs_lambda : ratio of non-beat to beat likelihood normalisation (madmom's
        ``observation_lambda``): a non-beat frame has likelihood ``(1 - a) / (lambda - 1)``
    beat_width : a frame is a beat frame when its phase is within this many frames of 0
    """

    def __init__(
        self,
        fps: float,
        *,
        min_bpm: float,
        max_bpm: float,
        transition_lambda: float = 60.0,
        tempo_prior_bpm: float | None = 110.0,
        tempo_prior_octaves: float = 0.8,
        obs_lambda: float = 16.0,
        beat_width: int = 1,
        prior_strength: float = 2.0,
    ) -> None:
        self.fps = float(fps)
        lo = int(np.floor(60.0 * fps / max_bpm))
        hi = int(np.ceil(60.0 * fps / min_bpm))
        self.intervals = np.arange(max(lo, 2), hi + 1)
        self.n_tempi = self.intervals.size
        self.first = np.concatenate([[0], np.cumsum(self.intervals)[:-1]]).astype(np.intp)
        self.last = (self.first + self.intervals - 1).astype(np.intp)
        self.n_states = int(self.intervals.sum())
        self.tempo_of = np.repeat(np.arange(self.n_tempi), self.intervals)
        self.phase_of = np.arange(self.n_states) - self.first[self.tempo_of]
        self.tau_of = self.intervals[self.tempo_of].astype(np.float64)
        self.frac_of = self.phase_of / self.tau_of
        self.bpm_of_tempo = 60.0 * fps / self.intervals
        ratio = self.intervals[None, :] / self.intervals[:, None]
        T = np.exp(-transition_lambda * np.abs(ratio - 1.0))
        T /= T.sum(axis=1, keepdims=True)
        # tempo prior, as a log-density per second of audio: it weighs metrical levels
        # (half / double tempo) fairly whatever their number of beats per second
        if tempo_prior_bpm is not None:
            lp = -0.5 * (np.log2(self.bpm_of_tempo / tempo_prior_bpm) / tempo_prior_octaves) ** 2
        else:
            lp = np.zeros(self.n_tempi)
        self.tempo_prior = np.exp(lp)
        self.log_frame_prior = (prior_strength * lp / self.fps)[self.tempo_of]
        self.frame_prior = np.exp(self.log_frame_prior)
        self.trans = T  # (n_tempi, n_tempi): from row tempo to column tempo
        self.log_trans = np.log(np.maximum(T, 1e-300))
        # beat frames: phase within +-beat_width frames of 0 (the onset-strength peak is
        # about 3 frames wide whatever the tempo)
        circ = np.minimum(self.phase_of, self.tau_of - self.phase_of)
        self.beat_idx = np.flatnonzero(circ <= beat_width).astype(np.intp)
        self.obs_lambda = obs_lambda
        self.beat_fraction = self.beat_idx.size / self.n_states

    def initial(self) -> np.ndarray:
        """Initial distribution: tempo prior, uniform phase, shape (n_states,)."""
        p = (self.tempo_prior / self.intervals)[self.tempo_of]
        return p / p.sum()

    def viterbi(
        self,
        act: np.ndarray,
        informative: np.ndarray,
        tempo_loglik: np.ndarray | None = None,
        every: int = 25,
    ) -> np.ndarray:
        """Offline best path over frames: returns the state per frame, shape (T,).

        act : (T,) beat activation in (0, 1); informative : (T,) bool, False = silence
        (no observation update); tempo_loglik : optional (ceil(T / every) + 1, n_tempi)
        extra log-likelihood per frame for each tempo, one row per ``every`` frames.
        """
        T = act.shape[0]
        S = self.n_states
        delta = np.log(self.initial())
        new = np.empty(S)
        bp = np.zeros((T, self.n_tempi), dtype=np.int16)
        lam = self.obs_lambda
        for t in range(T):
            new[1:] = delta[:-1]
            cand = delta[self.last][:, None] + self.log_trans  # (from, to)
            arg = np.argmax(cand, axis=0)
            bp[t] = arg
            new[self.first] = cand[arg, np.arange(self.n_tempi)]
            new += self.log_frame_prior
            if tempo_loglik is not None:
                if t % every == 0:
                    tl = tempo_loglik[t // every][self.tempo_of]
                new += tl
            if informative[t]:
                a = act[t]
                new += np.log((1.0 - a) / (lam - 1.0))
                new[self.beat_idx] += np.log(a) - np.log((1.0 - a) / (lam - 1.0))
            new -= new.max()
            delta, new = new, delta
        path = np.empty(T, dtype=np.intp)
        s = int(np.argmax(delta))
        for t in range(T - 1, -1, -1):
            path[t] = s
            k = self.tempo_of[s]
            if s == self.first[k]:
                s = int(self.last[bp[t, k]])
            else:
                s -= 1
        return path
