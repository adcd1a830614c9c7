"""Reading audio files into float32 arrays: soundfile (libsndfile: wav, flac, ogg, mp3 and
more) and, when the sample rate differs, :func:`learn2dance.realtime.audio.resample.resample`
(soxr). Formats libsndfile cannot decode (m4a/aac, ...) fall back to librosa/audioread when
librosa is installed (the "train" extra); the show install does not need it."""

from __future__ import annotations

import logging
import warnings
from pathlib import Path

import numpy as np

from learn2dance.realtime.audio.resample import resample
from learn2dance.realtime.errors import AudioError, ParameterError

log = logging.getLogger("learn2dance.audio")

#: sample rates (Hz) of the audio files the tools read
SAMPLE_RATE_RANGE = (8000, 192000)


def _librosa_load(path: Path) -> tuple[np.ndarray, int]:
    """``librosa.load`` (native rate, all channels) without its fallback chatter: the
    "PySoundFile failed. Trying audioread instead." UserWarning and the audioread
    deprecation FutureWarning. A file it cannot decode still raises; without librosa (the
    show install) this raises ImportError."""
    import librosa

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"PySoundFile failed", category=UserWarning)
        warnings.filterwarnings(
            "ignore", message=r"(?s).*__audioread_load.*Deprecated", category=FutureWarning
        )
        return librosa.load(str(path), sr=None, mono=False)


def sanitise_audio(y: np.ndarray, source: str | Path = "audio") -> np.ndarray:
    """NaN / inf samples -> 0 and samples clipped to [-1, 1] (a float WAV may hold
    anything), each fault logged once with its count; ``y`` itself when clean."""
    bad = ~np.isfinite(y)
    n_bad = int(bad.sum())
    if n_bad:
        y = np.where(bad, np.float32(0.0), y)
        log.warning("%s: %d non-finite samples (NaN / inf) set to 0", source, n_bad)
    over = np.abs(y) > 1.0
    if over.any():
        log.warning("%s: %d samples beyond [-1, 1] clipped", source, int(over.sum()))
        y = np.clip(y, -1.0, 1.0)
    return y


def load_audio(
    path: str | Path, sr: int | None = None, mono: bool = True
) -> tuple[np.ndarray, int]:
    """Return ``(samples, sample_rate)``: float32, shape (n,) if mono else (n, channels).

    Sanitised first (:func:`sanitise_audio`: NaN / inf -> 0, clipped to [-1, 1]), then
    resampled to ``sr`` (Hz) if given (soxr, the same numbers as librosa's default
    ``soxr_hq``). Raises :class:`AudioError` naming the file when it cannot be read or
    its rate is outside :data:`SAMPLE_RATE_RANGE`.
    """
    p = Path(path)
    if p.is_dir():
        raise AudioError(f"{p}: is a directory, not an audio file")
    if not p.is_file():
        raise AudioError(f"{p}: audio file not found")
    try:
        import soundfile as sf

        y, file_sr = sf.read(str(p), dtype="float32", always_2d=True)
    except Exception as e_sf:
        try:
            y, file_sr = _librosa_load(p)
            y = np.atleast_2d(y).T.astype(np.float32)
        except ImportError:
            sf_why = str(e_sf).splitlines()[0] if str(e_sf) else type(e_sf).__name__
            raise AudioError(
                f"{p}: cannot decode audio (soundfile: {sf_why}); convert it to wav, flac or "
                'ogg, or add the librosa/audioread decoders: pip install "learn2dance[train]"'
            ) from e_sf
        except Exception as e:
            why = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
            sf_why = str(e_sf).splitlines()[0] if str(e_sf) else type(e_sf).__name__
            raise AudioError(f"{p}: cannot decode audio ({why}; soundfile: {sf_why})") from e
    lo, hi = SAMPLE_RATE_RANGE
    if not lo <= int(file_sr) <= hi:
        raise AudioError(f"{p}: sample rate {file_sr} Hz is outside {lo}..{hi} Hz")
    if y.shape[0] == 0:
        raise AudioError(f"{p}: holds no audio samples")
    y = sanitise_audio(y, p)  # before any resampling: soxr refuses NaN / inf
    if mono:
        y = y.mean(axis=1)
    if sr is not None and sr != file_sr:
        try:
            y = resample(y if mono else y.T, int(file_sr), int(sr))
        except ParameterError as e:
            raise AudioError(f"{p}: cannot resample {file_sr} -> {sr} Hz ({e})") from e
        if not mono:
            y = y.T
        file_sr = sr
    return np.ascontiguousarray(y, dtype=np.float32), int(file_sr)
