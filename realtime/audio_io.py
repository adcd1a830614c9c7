"""Reading audio files into float32 arrays (wav, flac, ogg via soundfile; mp3 and others
via soundfile when libsndfile supports it, else librosa/audioread)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import AudioError


def load_audio(
    path: str | Path, sr: int | None = None, mono: bool = True
) -> tuple[np.ndarray, int]:
    """Return ``(samples, sample_rate)``: float32, shape (n,) if mono else (n, channels).

    Resampled to ``sr`` (Hz) if given (soxr via librosa). Raises :class:`AudioError`
    naming the file when it cannot be read.
    """
    p = Path(path)
    if not p.is_file():
        raise AudioError(f"{p}: audio file not found")
    try:
        import soundfile as sf

        y, file_sr = sf.read(str(p), dtype="float32", always_2d=True)
    except Exception:
        try:
            import librosa

            y, file_sr = librosa.load(str(p), sr=None, mono=False)
            y = np.atleast_2d(y).T.astype(np.float32)
        except Exception as e:
            raise AudioError(f"{p}: cannot decode audio ({type(e).__name__}: {e})") from e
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
