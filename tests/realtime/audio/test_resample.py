"""Whole-signal resampling with soxr: the same numbers as librosa's default resampler
(``res_type="soxr_hq"``), which the live path used before the show install dropped
librosa."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.realtime.audio.files import load_audio
from learn2dance.realtime.audio.resample import resample, resampled_length
from learn2dance.realtime.errors import AudioError, ParameterError

RATES = [(44100, 22050), (48000, 22050), (8000, 22050), (22050, 16800), (32000, 44100)]


@pytest.mark.parametrize(("rin", "rout"), RATES)
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_resample_bit_identical_to_librosa_soxr_hq(rin, rout, dtype, rng):
    librosa = pytest.importorskip("librosa")
    n = rin + 37  # a length that does not divide evenly
    y = (0.3 * rng.standard_normal(n)).astype(dtype)
    ref = librosa.resample(y, orig_sr=rin, target_sr=rout, res_type="soxr_hq")
    out = resample(y, rin, rout)
    assert out.dtype == ref.dtype == dtype
    assert out.shape == ref.shape == (resampled_length(n, rin, rout),)
    np.testing.assert_array_equal(out, ref)
    # several channels (channels, n): each resampled on its own, as librosa does
    y2 = np.stack([y, -0.5 * y, np.roll(y, 11)])
    ref2 = librosa.resample(y2, orig_sr=rin, target_sr=rout, res_type="soxr_hq")
    np.testing.assert_array_equal(resample(y2, rin, rout), ref2)


def test_resample_same_rate_is_identity_and_lengths():
    y = np.linspace(-1, 1, 1000, dtype=np.float32)
    assert resample(y, 22050, 22050) is y
    assert resampled_length(1000, 44100, 22050) == 500
    assert resampled_length(1001, 44100, 22050) == 501  # ceil
    out = resample(y, 44100, 22050)
    assert out.shape == (500,) and out.dtype == np.float32
    stereo = np.stack([y, y])
    assert resample(stereo, 8000, 16000).shape == (2, 2000)


def test_resample_rejects_bad_input():
    with pytest.raises(ParameterError, match="finite"):
        resample(np.array([0.0, np.nan, 0.0]), 44100, 22050)
    with pytest.raises(ParameterError, match="floating"):
        resample(np.arange(10), 44100, 22050)
    with pytest.raises(ParameterError, match="> 0"):
        resample(np.zeros(10), 0, 22050)


@pytest.mark.parametrize("mono", [True, False])
def test_load_audio_resamples_like_librosa(tmp_path, mono, rng):
    import soundfile as sf

    sr_file, sr = 44100, 22050
    y = (0.2 * rng.standard_normal((sr_file // 2 + 5, 2))).astype(np.float32)
    p = tmp_path / "a.wav"
    sf.write(p, y, sr_file, subtype="FLOAT")
    out, out_sr = load_audio(p, sr=sr, mono=mono)
    assert out_sr == sr and out.dtype == np.float32 and out.flags.c_contiguous
    n = resampled_length(y.shape[0], sr_file, sr)
    assert out.shape == ((n,) if mono else (n, 2))
    librosa = pytest.importorskip("librosa")
    src = y.mean(axis=1) if mono else y.T
    ref = librosa.resample(src, orig_sr=sr_file, target_sr=sr, res_type="soxr_hq")
    np.testing.assert_array_equal(out, ref if mono else ref.T)


def test_load_audio_undecodable_file_names_it(tmp_path):
    p = tmp_path / "noise.m4a"
    p.write_bytes(b"\x00\x01 not audio at all" * 10)
    with pytest.raises(AudioError, match="noise.m4a"):
        load_audio(p)
