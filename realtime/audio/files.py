"""Reading audio files into float32 arrays (wav, flac, ogg via soundfile; mp3 and others
via soundfile when libsndfile supports it, else librosa/audioread)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from learn2dance.realtime.errors import AudioError


def _librosa_load(path: Path) -> tuple[np.ndarray, int]:
    """``librosa.load`` (native rate, all channels) without its fallback chatter: the
    "PySoundFile failed. Trying audioread instead." UserWarning and the audioread
    deprecation FutureWarning. A file it cannot decode still raises."""
    import librosa

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"PySoundFile failed", category=UserWarning)
        warnings.filterwarnings(
            "ignore", message=r"(?s).*__audioread_load.*Deprecated", category=FutureWarning
        )
        return librosa.load(str(path), sr=None, mono=False)


def load_audio(
    path: str | Path, sr: int | None = None, mono: bool = True
) -> tuple[np.ndarray, int]:
    """Return ``(samples, sample_rate)``: float32, shape (n,) if mono else (n, channels).

    Resampled to ``sr`` (Hz) if given (soxr via librosa). Raises :class:`AudioError`
    naming the file when it cannot be read.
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
        except Exception as e:
            why = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
            sf_why = str(e_sf).splitlines()[0] if str(e_sf) else type(e_sf).__name__
            raise AudioError(f"{p}: cannot decode audio ({why}; soundfile: {sf_why})") from e
    if mono:
        y = y.mean(axis=1)
    if sr is not None and sr != file_sr:
        import librosa

        y = librosa.resample(
            y.T if not mono else y, orig_sr=file_sr, target_sr=sr, res_type="soxr_hq"
        )
        if not mono:
            y = y.T
        file_sr = sr
    return np.ascontiguousarray(y, dtype=np.float32), int(file_sr)
