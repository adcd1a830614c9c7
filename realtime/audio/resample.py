"""Whole-signal resampling with soxr (the show install has no librosa).

:func:`resample` is the call librosa 0.10/0.11 makes for
``librosa.resample(y, orig_sr=..., target_sr=..., res_type="soxr_hq")`` (its default),
written out: each channel through ``soxr.resample(..., quality="HQ")``, then the length
fixed to ``ceil(n * target_sr / orig_sr)`` samples (trailing samples cut or zeros
appended), in the input's dtype. So features of resampled audio are bit-identical to the
ones computed with librosa (``tests/realtime/audio/test_resample.py`` checks it when
librosa is installed). The live sources' block-by-block resampler is
:class:`learn2dance.realtime.audio.sources.ResampledSource` (scipy polyphase).
"""

from __future__ import annotations

import numpy as np

from learn2dance.realtime.errors import ParameterError

#: soxr quality: "HQ" is librosa's default ``res_type="soxr_hq"``
QUALITY = "HQ"


def resampled_length(n: int, orig_sr: int, target_sr: int) -> int:
    """Samples after resampling ``n`` samples from ``orig_sr`` to ``target_sr`` Hz:
    ``ceil(n * target_sr / orig_sr)`` (librosa's rule)."""
    return int(np.ceil(n * (float(target_sr) / orig_sr)))


def resample(y: np.ndarray, orig_sr: int, target_sr: int) -> np.ndarray:
    """Resample ``y`` along its last axis from ``orig_sr`` to ``target_sr`` (Hz, > 0).

    Parameters
    ----------
    y : (..., n) float32 or float64 audio, finite; the last axis is time
    orig_sr, target_sr : sample rates in Hz

    Returns
    -------
    (..., resampled_length(n, orig_sr, target_sr)) array of ``y``'s dtype; ``y`` itself
    when the rates are equal.
    """
    if orig_sr <= 0 or target_sr <= 0:
        raise ParameterError(f"sample rates must be > 0 Hz, got {orig_sr} -> {target_sr}")
    y = np.asarray(y)
    if orig_sr == target_sr:
        return y
    if not np.issubdtype(y.dtype, np.floating):
        raise ParameterError(f"audio must be floating point, got dtype {y.dtype}")
    if y.ndim == 0:
        raise ParameterError("audio must have a time axis, got a scalar")
    if not np.all(np.isfinite(y)):
        raise ParameterError("audio must be finite (it contains NaN or inf samples)")
    import soxr

    rows = y.reshape(-1, y.shape[-1])
    n_out = resampled_length(y.shape[-1], orig_sr, target_sr)
    out = np.zeros((rows.shape[0], n_out), dtype=y.dtype)
    for i, row in enumerate(rows):  # one channel at a time, as librosa does
        r = soxr.resample(np.ascontiguousarray(row), orig_sr, target_sr, quality=QUALITY)
        k = min(n_out, r.shape[-1])
        out[i, :k] = r[:k]
    return out.reshape(y.shape[:-1] + (n_out,))


#: the sample rates the beat tracker is made for (its front end's window and the two
#: activation weight files, realtime/beats): audio outside is resampled into it
TRACKER_RATE_RANGE = (22050, 48000)


def tracker_rate(sr: int) -> int:
    """The rate to track beats of ``sr`` Hz audio at: ``sr`` itself inside
    :data:`TRACKER_RATE_RANGE`, 44.1 kHz above it (88.2, 96, 176.4, 192 kHz), 22.05 kHz
    below it (8, 11.025, 16 kHz)."""
    lo, hi = TRACKER_RATE_RANGE
    if sr > hi:
        return 44100
    return max(int(sr), lo)
