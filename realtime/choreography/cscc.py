"""Music features of Learn2Dance (Section II-A): chromatic scale cepstral coefficients (CSCC).

Definition (the paper's, followed literally):

1. Short-time power spectrum |X_n(f)|^2 of Hann-windowed frames.
2. 60 triangular filters centred on the semitone frequencies
   ``f = 16.35 * 2**(n + k/12)`` Hz for octaves ``n = 4..8`` and ``k = 0..11`` (C4 = 261.6 Hz
   .. B8 = 7902 Hz). Filter i rises linearly from the previous semitone frequency to its
   centre and falls to the next semitone frequency (the outermost filters use the
   semitones B3 = 246.9 Hz and C9 = 8372 Hz as their outer edges). Each filter has unit
   peak; its energy is ``E_i[n] = sum_f w_i(f) |X_n(f)|^2``.
3. Log semitone energies ``log(E_i + eps)`` (natural log).
4. The first 12 coefficients (c0..c11, c0 included, as in MFCC practice) of the
   orthonormal DCT-II of the 60 log energies: the static CSCC ``f^m[n]``.
5. Delta and delta-delta by the regression formula (1) over r = -2..2 (edge frames are
   replicated, HTK style); delta-delta is formula (1) applied to the deltas.
6. ``f_delta^m[n] = [f, Δf, Δ²f]``: 36 features per frame.

Frame and hop sizes (defaults, stored in every model via :class:`FeatureSettings`):

- ``sample_rate = 22050`` Hz. B8 = 7902 Hz and the top filter's upper edge C9 = 8372 Hz must
  lie below Nyquist, so the sample rate must be at least ~16.8 kHz (checked).
- ``win_length = 2048`` samples (92.9 ms Hann window) zero-padded to ``n_fft = 4096``.
  At C4 the semitone spacing is 15.6 Hz; the Hann main lobe of a 2048 window is +-21.5 Hz,
  so the lowest octave's neighbouring semitones overlap somewhat, while all higher octaves
  are resolved. Zero padding to 4096 gives 5.4 Hz bins, so even the narrowest filter
  (B3..C#4, 30 Hz wide) is sampled by 5+ bins and no filter is empty.
- ``hop_length = 512`` samples (23.2 ms): 60-90 frames per bar at 100-140 BPM in 3/4 or 4/4,
  enough for a 3-6 state left-to-right HMM.

Framing: frame n is centred on sample ``n * hop_length`` (time ``n * hop / sr``); samples
outside the signal count as zero; a signal of L samples gives ``1 + L // hop`` frames. The
bar features ``F^{m_t}`` of bar t are the frames whose centre lies in ``[t_t, t_{t+1})``.

Streaming: :func:`bar_cscc` computes one bar from a short segment on the same absolute
frame grid. Given ``context_samples(settings)`` samples of audio before and after the bar
(or the file start), its output equals the batch path exactly (to float rounding): the
window needs ``win_length // 2`` samples beyond a frame centre and the Δ² regression needs
4 more frames on each side. With less context only the first / last few frames of the bar
differ (edge frames), and the interior frames are identical.

Pure numpy/scipy; resampling (when the input rate differs) uses soxr (``audio.resample``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy.fft import dct, rfft

from learn2dance.realtime.errors import ParameterError

#: C0 pitch (Hz), Shepard's helix model as in the paper
C0_HZ = 16.35
#: octaves n of the semitone filters (C4..B8)
OCTAVES = (4, 5, 6, 7, 8)
N_SEMITONES = 12 * len(OCTAVES)
N_CEPS = 12
N_FEATURES = 3 * N_CEPS
#: regression half-width of formula (1)
DELTA_WIDTH = 2
_EPS = 1e-10


@dataclass(frozen=True)
class FeatureSettings:
    """CSCC analysis settings; stored in ``model.json`` under ``"features"``.

    sample_rate : Hz the audio is analysed at (resampled if needed), >= 16800
    win_length : Hann window length in samples
    n_fft : FFT size in samples (>= win_length; zero padding)
    hop_length : frame advance in samples
    n_ceps : static cepstral coefficients (the paper: 12)
    """

    sample_rate: int = 22050
    win_length: int = 2048
    n_fft: int = 4096
    hop_length: int = 512
    n_ceps: int = N_CEPS

    def __post_init__(self) -> None:
        for name in ("sample_rate", "win_length", "n_fft", "hop_length", "n_ceps"):
            v = getattr(self, name)
            hi = 192_000 if name == "sample_rate" else 2**17
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or not 0 < v <= hi:
                raise ParameterError(f"FeatureSettings.{name} must be an int in 1..{hi}, got {v!r}")
        if self.n_fft < self.win_length:
            raise ParameterError(
                f"FeatureSettings.n_fft ({self.n_fft}) must be >= win_length ({self.win_length})"
            )
        top = semitone_edges()[-1]
        if self.sample_rate / 2 <= top:
            raise ParameterError(
                f"FeatureSettings.sample_rate {self.sample_rate} Hz is too low: the top CSCC "
                f"filter (B8, upper edge {top:.0f} Hz) needs a Nyquist above it (>= 16800 Hz)"
            )
        if not 1 <= self.n_ceps <= N_SEMITONES:
            raise ParameterError(f"FeatureSettings.n_ceps must be 1..{N_SEMITONES}")

    @property
    def n_features(self) -> int:
        """Features per frame: 3 * n_ceps (36 by default)."""
        return 3 * self.n_ceps

    @property
    def hop_s(self) -> float:
        """Frame advance in seconds."""
        return self.hop_length / self.sample_rate

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["kind"] = "cscc"
        d["n_features"] = self.n_features
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FeatureSettings:
        if not isinstance(d, dict):
            raise ParameterError(f"feature settings must be a JSON object, got {type(d).__name__}")
        if d.get("kind", "cscc") != "cscc":
            raise ParameterError(f"feature kind {d.get('kind')!r} is not 'cscc'")
        known = {"sample_rate", "win_length", "n_fft", "hop_length", "n_ceps"}
        missing = known - set(d)
        if missing:
            raise ParameterError(f"feature settings lack {sorted(missing)}")
        return cls(**{k: d[k] for k in known})  # __post_init__ checks types and ranges


def semitone_freqs() -> np.ndarray:
    """The 60 filter centre frequencies (Hz), C4..B8: ``16.35 * 2**(n + k/12)``."""
    return np.array([C0_HZ * 2.0 ** (n + k / 12.0) for n in OCTAVES for k in range(12)])


def semitone_edges() -> np.ndarray:
    """62 frequencies (Hz): B3, the 60 centres, C9 (filter i spans edges[i]..edges[i+2])."""
    c = semitone_freqs()
    return np.concatenate([[c[0] / 2 ** (1 / 12)], c, [c[-1] * 2 ** (1 / 12)]])


_FB_CACHE: dict[tuple[int, int], np.ndarray] = {}


def semitone_filterbank(sample_rate: int, n_fft: int) -> np.ndarray:
    """Triangular filter weights, shape (60, n_fft // 2 + 1), unit peak at each centre."""
    key = (int(sample_rate), int(n_fft))
    fb = _FB_CACHE.get(key)
    if fb is None:
        freqs = np.arange(n_fft // 2 + 1) * sample_rate / n_fft
        e = semitone_edges()
        lo, ce, hi = e[:-2, None], e[1:-1, None], e[2:, None]
        up = (freqs[None, :] - lo) / (ce - lo)
        down = (hi - freqs[None, :]) / (hi - ce)
        fb = np.clip(np.minimum(up, down), 0.0, None)
        _FB_CACHE[key] = fb
    return fb


_FBT_CACHE: dict[tuple[int, int], tuple[int, int, np.ndarray]] = {}
_HANN_CACHE: dict[int, np.ndarray] = {}


def _filterbank_band(sample_rate: int, n_fft: int) -> tuple[int, int, np.ndarray]:
    """(b0, b1, W): the FFT bins b0..b1-1 where any filter is non-zero and the contiguous
    (b1 - b0, 60) transposed weights there, so ``spec[:, b0:b1] @ W`` equals
    ``spec @ fb.T`` (the other weights are exact zeros) with a third of the work."""
    key = (int(sample_rate), int(n_fft))
    out = _FBT_CACHE.get(key)
    if out is None:
        fb = semitone_filterbank(sample_rate, n_fft)
        nz = np.flatnonzero(fb.any(axis=0))
        b0, b1 = (int(nz[0]), int(nz[-1]) + 1) if nz.size else (0, fb.shape[1])
        out = (b0, b1, np.ascontiguousarray(fb[:, b0:b1].T))
        _FBT_CACHE[key] = out
    return out


def _hann(w: int) -> np.ndarray:
    """Periodic Hann window of length w (cached: it is on the live path)."""
    h = _HANN_CACHE.get(w)
    if h is None:
        h = np.hanning(w + 1)[:-1]
        _HANN_CACHE[w] = h
    return h


def context_samples(settings: FeatureSettings) -> int:
    """Samples of audio needed on each side of a bar for :func:`bar_cscc` to equal the
    batch path exactly: half a window plus 2 * DELTA_WIDTH hops (Δ and Δ²) and one hop."""
    return settings.win_length // 2 + (2 * DELTA_WIDTH + 1) * settings.hop_length


def _check_audio(y: np.ndarray) -> np.ndarray:
    y = np.asarray(y, dtype=np.float64)
    if y.ndim == 2:
        y = y.mean(axis=1)
    if y.ndim != 1:
        raise ParameterError(
            f"audio must be 1-D (samples,) or 2-D (samples, channels), got {y.shape}"
        )
    if not np.all(np.isfinite(y)):
        y = np.nan_to_num(y, nan=0.0, posinf=0.0, neginf=0.0)
    return y


def _resample(y: np.ndarray, sr: int, settings: FeatureSettings) -> np.ndarray:
    if int(sr) == settings.sample_rate:
        return y
    if sr <= 0:
        raise ParameterError(f"sample rate must be > 0 Hz, got {sr}")
    from learn2dance.realtime.audio.resample import resample  # soxr, as librosa's soxr_hq

    return resample(y, int(sr), settings.sample_rate)


def _log_energies(y: np.ndarray, centres: np.ndarray, settings: FeatureSettings) -> np.ndarray:
    """Log semitone energies (len(centres), 60) of frames centred on the sample indices
    ``centres`` (relative to ``y``; samples outside y are zero)."""
    w = settings.win_length
    half = w // 2
    lo = int(centres.min()) - half
    hi = int(centres.max()) - half + w
    pad_l = max(0, -lo)
    pad_r = max(0, hi - y.size)
    yp = np.pad(y, (pad_l, pad_r)) if (pad_l or pad_r) else y
    starts = centres - half + pad_l
    idx = starts[:, None] + np.arange(w)[None, :]
    frames = yp[idx] * _hann(w)[None, :]  # periodic Hann
    spec = np.abs(rfft(frames, n=settings.n_fft, axis=1)) ** 2
    b0, b1, wt = _filterbank_band(settings.sample_rate, settings.n_fft)
    return np.log(spec[:, b0:b1] @ wt + _EPS)


def _static(y: np.ndarray, centres: np.ndarray, settings: FeatureSettings) -> np.ndarray:
    """Static CSCC (len(centres), n_ceps): DCT-II (orthonormal) of the log energies."""
    if centres.size == 0:
        return np.zeros((0, settings.n_ceps))
    loge = _log_energies(y, centres, settings)
    return dct(loge, type=2, norm="ortho", axis=1)[:, : settings.n_ceps]


def log_semitone_energies(
    y: np.ndarray, sr: int, settings: FeatureSettings | None = None
) -> np.ndarray:
    """The 60 log semitone energies (natural log) per frame, before the DCT:
    (n_frames, 60), column i = filter centred on ``semitone_freqs()[i]``."""
    settings = settings or FeatureSettings()
    y = _resample(_check_audio(y), sr, settings)
    centres = np.arange(n_frames(y.size, settings)) * settings.hop_length
    return _log_energies(y, centres, settings)


def delta(x: np.ndarray, width: int = DELTA_WIDTH) -> np.ndarray:
    """Regression formula (1): ``sum_r r x[n+r] / sum_r r^2`` over r = -width..width,
    edges replicated. x: (frames, dims) -> (frames, dims)."""
    if x.shape[0] == 0:
        return x.copy()
    n = x.shape[0]
    xp = x[np.clip(np.arange(-width, n + width), 0, n - 1)]  # edges replicated (np.pad "edge")
    num = sum(
        r * (xp[width + r : width + r + n] - xp[width - r : width - r + n])
        for r in range(1, width + 1)
    )
    return num / (2 * sum(r * r for r in range(1, width + 1)))


def _with_deltas(c: np.ndarray) -> np.ndarray:
    d1 = delta(c)
    return np.hstack([c, d1, delta(d1)])


def n_frames(n_samples: int, settings: FeatureSettings) -> int:
    """Number of frames of a signal of ``n_samples`` samples (at settings.sample_rate)."""
    return 1 + int(n_samples) // settings.hop_length


def frame_times(n: int, settings: FeatureSettings) -> np.ndarray:
    """Centre times (s) of frames 0..n-1."""
    return np.arange(n) * settings.hop_s


def cscc(y: np.ndarray, sr: int, settings: FeatureSettings | None = None) -> np.ndarray:
    """CSCC features of a whole signal.

    y : (samples,) or (samples, channels) audio, any scale; NaN/inf are zeroed
    sr : its sample rate (Hz); resampled to ``settings.sample_rate`` when different
    returns : (n_frames, 3 * n_ceps) float64, frame n centred at ``n * hop / sample_rate`` s
    """
    settings = settings or FeatureSettings()
    y = _resample(_check_audio(y), sr, settings)
    centres = np.arange(n_frames(y.size, settings)) * settings.hop_length
    return _with_deltas(_static(y, centres, settings))


def bar_features(feats: np.ndarray, times: np.ndarray, bar_times: np.ndarray) -> list[np.ndarray]:
    """Split a feature matrix into per-bar matrices ``F^{m_t}`` (eq. 3).

    feats : (n_frames, D); times : (n_frames,) frame centre times (s);
    bar_times : (T+1,) bar boundaries (s). Returns T arrays (N_t, D) of the frames whose
    centre lies in ``[bar_times[t], bar_times[t+1])``. A bar shorter than a hop gets the
    single frame nearest its centre, so no bar is ever empty.
    """
    feats = np.asarray(feats)
    times = np.asarray(times, float)
    bt = np.asarray(bar_times, float)
    if feats.shape[0] != times.shape[0]:
        raise ParameterError(f"feats has {feats.shape[0]} frames but times has {times.shape[0]}")
    if feats.shape[0] == 0:
        raise ParameterError("no feature frames")
    idx = np.searchsorted(times, bt, side="left")
    out = []
    for t in range(bt.size - 1):
        a, b = idx[t], idx[t + 1]
        if b <= a:
            c = int(np.clip(np.searchsorted(times, 0.5 * (bt[t] + bt[t + 1])), 0, times.size - 1))
            a, b = c, c + 1
        out.append(feats[a:b])
    return out


def bar_cscc(
    segment: np.ndarray,
    sr: int,
    settings: FeatureSettings | None = None,
    *,
    segment_start_s: float = 0.0,
    bar_start_s: float | None = None,
    bar_end_s: float | None = None,
) -> np.ndarray:
    """CSCC ``F^{m_t}`` of one bar from a short audio segment (the live engine's call).

    segment : audio samples (at ``sr``) beginning at absolute time ``segment_start_s`` (s)
    bar_start_s, bar_end_s : the bar in absolute time; default: the whole segment
    returns : (N_t, 3 * n_ceps) the frames of the absolute grid ``n * hop / sample_rate``
        whose centre lies in ``[bar_start_s, bar_end_s)``

    Frames lie on the same absolute grid as :func:`cscc` of the whole file. When the segment
    extends :func:`context_samples` samples before and after the bar (or starts at time 0),
    the result equals ``bar_features(cscc(whole), ...)`` for that bar to float rounding;
    with less context, the frames within that margin of the segment edges (edge frames)
    differ. Resampling: pass audio at ``settings.sample_rate`` in live use (resampling a
    short segment is accurate only away from its edges).
    """
    settings = settings or FeatureSettings()
    y = _resample(_check_audio(segment), sr, settings)
    srf = settings.sample_rate
    hop = settings.hop_length
    s0 = int(round(segment_start_s * srf))
    t0 = segment_start_s if bar_start_s is None else bar_start_s
    t1 = segment_start_s + y.size / srf if bar_end_s is None else bar_end_s
    if t1 <= t0:
        raise ParameterError(f"bar_end_s ({t1}) must be > bar_start_s ({t0})")
    # absolute frame indices with centre in [t0, t1)
    n_lo = int(np.ceil(t0 * srf / hop - 1e-9))
    n_hi = int(np.ceil(t1 * srf / hop - 1e-9))  # exclusive
    if n_hi <= n_lo:
        c = int(round(0.5 * (t0 + t1) * srf / hop))
        n_lo, n_hi = c, c + 1
    k = 2 * DELTA_WIDTH
    ext = np.arange(max(0, n_lo - k), n_hi + k)
    # frames beyond the end of the available segment are treated like the end of a file
    last_abs = (s0 + y.size) // hop
    ext = ext[ext <= max(last_abs, n_hi - 1)]
    static = _static(y, ext * hop - s0, settings)
    full = _with_deltas(static)
    sel = (ext >= n_lo) & (ext < n_hi)
    return full[sel]
