"""Input sanitising and the music check: NaN / inf before resampling, rates 8-192 kHz,
silence / DC / noise told from music."""

from __future__ import annotations

import json

import numpy as np
import pytest
import soundfile as sf

from learn2dance.realtime.audio.content import STEADY_LEVEL_STD, check_music, describe_content
from learn2dance.realtime.audio.files import load_audio
from learn2dance.realtime.audio.resample import tracker_rate
from learn2dance.realtime.beats.synthetic import synth_track
from learn2dance.realtime.errors import AudioError

SR = 22050


def _noises(sr: int, seconds: float = 10.0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    w = rng.normal(0, 0.1, int(sr * seconds))
    f = np.maximum(np.fft.rfftfreq(w.size, 1 / sr), 1.0)
    spec = np.fft.rfft(w)
    out = {"white": w}
    for name, tilt in (("pink", np.sqrt(f)), ("brown", f)):
        x = np.fft.irfft(spec / tilt, n=w.size)
        out[name] = 0.1 * x / x.std()
    t = np.arange(w.size) / sr
    out["tone"] = 0.3 * np.sin(2 * np.pi * 440 * t)
    out["hum"] = 0.3 * np.sin(2 * np.pi * 50 * t) + 0.1 * np.sin(2 * np.pi * 150 * t)
    return {k: v.astype(np.float32) for k, v in out.items()}


@pytest.mark.parametrize("name", ["white", "pink", "brown", "tone", "hum"])
def test_noise_and_steady_tones_are_not_music(name):
    assert describe_content(_noises(SR)[name], SR).startswith("noise")


def test_silence_and_dc_are_not_music():
    n = 10 * SR
    assert describe_content(np.zeros(n, np.float32), SR) == "silence"
    assert describe_content(np.full(n, 0.3, np.float32), SR) == "a constant (DC) signal"
    with pytest.raises(AudioError, match="in.wav: holds a constant .DC. signal"):
        check_music(np.full(n, -0.5, np.float32), SR, "in.wav")


@pytest.mark.parametrize(
    "kw", [{}, {"meter": 3, "bpm": 90.0}, {"bpm": 170.0, "syncopation": True}, {"bpm": 60.0}]
)
def test_test_tracks_are_music(kw):
    tr = synth_track(SR, bars=8, **kw)
    assert describe_content(tr.y, SR) is None


def test_demo_corpus_music_passes(demo_corpus_dir):
    for wav in sorted(demo_corpus_dir.glob("pieces/*/audio.wav")):
        y, sr = load_audio(wav)
        assert describe_content(y, sr) is None, wav
        # with margin: the level of music moves several times the threshold
        assert describe_content(y * 0.01, sr) is None, wav


def test_quiet_music_with_a_noise_floor_is_music():
    tr = synth_track(SR, bars=8)
    # a -66 dBFS white noise floor under quiet music
    y = 0.05 * tr.y + _noises(SR, len(tr.y) / SR)["white"][: len(tr.y)] * 0.005
    assert describe_content(y, SR) is None
    assert STEADY_LEVEL_STD > 0


@pytest.mark.parametrize("rate", [44100, 22050, 96000])
def test_nonfinite_samples_sanitised_before_resampling(tmp_path, rate):
    """Issue 23: a 44.1 kHz float WAV with NaN / inf crashed `l2d synth` and `l2d live`
    (the resampler refuses non-finite input; at the model's rate it was handled)."""
    y = synth_track(rate, bars=2).y.copy()
    y[1000:1010] = np.nan
    y[5000] = np.inf
    y[6000] = -np.inf
    y[7000] = 3.0
    f = tmp_path / "bad.wav"
    sf.write(f, y, rate, subtype="FLOAT")
    z, sr = load_audio(f, sr=SR)
    assert sr == SR and np.all(np.isfinite(z)) and np.abs(z).max() <= 1.0 + 1e-3


def test_sample_rate_range(tmp_path):
    f = tmp_path / "low.wav"
    sf.write(f, np.zeros(4000, np.float32), 4000)
    with pytest.raises(AudioError, match="4000 Hz is outside 8000..192000"):
        load_audio(f)
    assert [tracker_rate(r) for r in (8000, 16000, 22050, 44100, 48000, 96000, 192000)] == [
        22050,
        22050,
        22050,
        44100,
        48000,
        44100,
        44100,
    ]


@pytest.mark.parametrize("rate", [8000, 96000, 192000])
def test_l2d_beats_tracks_any_rate(tmp_path, rate):
    """Issue 23: `l2d beats` on 96 and 192 kHz copies of a 128 BPM song said 67 and 66 BPM."""
    from learn2dance.realtime.cli.main import main

    tr = synth_track(rate, bpm=128.0, bars=12)
    f = tmp_path / f"s{rate}.wav"
    sf.write(f, tr.y, rate, subtype="FLOAT")
    out = tmp_path / "b.json"
    assert main(["beats", str(f), "--json", str(out)]) == 0
    assert json.loads(out.read_text())["tempo_bpm"] == pytest.approx(128.0, rel=0.03)


def test_l2d_beats_refuses_silence(tmp_path, capsys):
    from learn2dance.realtime.cli.main import main

    f = tmp_path / "dc.wav"
    sf.write(f, np.full(10 * SR, 0.2, np.float32), SR)
    assert main(["beats", str(f), "--json", str(tmp_path / "b.json")]) == 1
    assert "no music" in capsys.readouterr().err
