"""Audio sources: ring buffer, file / array replay, the sound-card callback and stalls
(driven without a device)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from learn2dance.realtime.audio.sources import (
    ArraySource,
    FileSource,
    RingBuffer,
    SoundcardSource,
    open_source,
)
from learn2dance.realtime.errors import AudioError, ParameterError
from tests.support.fakes import FakeOutputStream


def test_ring_buffer_wraps_and_counts_overflow():
    rb = RingBuffer(10)
    out = np.zeros(4, np.float32)
    assert rb.write(np.arange(6, dtype=np.float32)) == 6
    assert rb.read_into(out) and list(out) == [0, 1, 2, 3]
    assert rb.write(np.arange(6, 14, dtype=np.float32)) == 8  # wraps
    assert rb.available == 10
    assert rb.write(np.ones(3, np.float32)) == 0 and rb.overflow_samples == 3
    got = []
    while rb.read_into(out):
        got += list(out)
    assert got == [4, 5, 6, 7, 8, 9, 10, 11]
    assert not rb.read_into(out)


def test_array_source_blocks_stamped_and_padded():
    y = np.arange(1000, dtype=np.float32) / 1000
    src = ArraySource(y, 8000, block_size=256)
    src.start()
    blocks = []
    while (b := src.read()) is not None:
        blocks.append(b)
    assert [s for s, _ in blocks] == [0, 256, 512, 768]
    assert all(x.shape == (256,) for _, x in blocks)
    np.testing.assert_array_equal(np.concatenate([x for _, x in blocks])[:1000], y)
    assert np.all(blocks[-1][1][1000 - 768 :] == 0)


def test_array_source_paced_in_real_time():
    src = ArraySource(np.zeros(4000, np.float32), 8000, block_size=400, speed=2.0)
    src.start()
    t0 = time.monotonic()
    n = 0
    while src.read() is not None:
        n += 1
    dt = time.monotonic() - t0
    assert n == 10 and dt >= 0.9 * (9 * 400 / 8000 / 2.0)


@pytest.mark.parametrize("fmt", ["wav", "flac", "ogg"])
def test_file_source_formats(tmp_path, fmt):
    import soundfile as sf

    sr = 22050
    y = (0.3 * np.sin(2 * np.pi * 440 * np.arange(sr) / sr)).astype(np.float32)
    p = tmp_path / f"a.{fmt}"
    sf.write(p, np.stack([y, y], axis=1), sr)
    src = FileSource(p, sample_rate=sr, block_size=512)
    assert src.duration_s == pytest.approx(1.0, abs=0.01)
    src.start()
    first = src.read()
    assert first[0] == 0 and first[1].shape == (512,)
    assert isinstance(open_source(str(p), sample_rate=sr, speed=0), FileSource)
    with pytest.raises(AudioError):
        FileSource(tmp_path / "missing.wav")


class FakeStream:
    def __init__(self):
        self.active = True
        self.closed = False

    def stop(self):
        self.active = False

    def close(self):
        self.closed = True


def fake_card(monkeypatch, **kw):
    src = SoundcardSource("fake", sample_rate=8000, block_size=128, **kw)
    opened = []

    def _open():
        s = FakeStream()
        opened.append(s)
        src._stream = s
        src._last_data_wall = time.monotonic()

    monkeypatch.setattr(src, "_open", _open)
    return src, opened


def test_callback_mixes_to_mono_and_never_raises(monkeypatch):
    src, _ = fake_card(monkeypatch)
    src.start()
    stereo = np.stack([np.ones(128, np.float32), -np.ones(128, np.float32) * 0.5], axis=1)
    src._callback(stereo, 128, None, 0)
    start, blk = src.read(timeout_s=0.5)
    assert start == 0 and np.allclose(blk, 0.25)
    src._callback(np.zeros((128, 1), np.float32), 128, None, 1)  # a status flag
    assert src.status_flags == 1
    src._callback("not an array", 128, None, 0)  # raises inside: caught, flagged
    assert src.callback_errors == 1
    with pytest.raises(AudioError, match="callback failed"):
        src.read(timeout_s=0.5)


def test_overflow_counted_as_dropped_blocks(monkeypatch):
    src, _ = fake_card(monkeypatch, ring_seconds=0.05)  # 400 samples -> 4 blocks min cap 512
    src.start()
    for _ in range(10):
        src._callback(np.zeros((128, 1), np.float32), 128, None, 0)
    st = src.stats()
    assert st["overflows"] >= 1 and st["dropped_blocks"] >= 1


def test_stalled_device_clear_error(monkeypatch):
    src, opened = fake_card(monkeypatch, stall_timeout_s=0.05, reconnect=False)
    src.start()
    with pytest.raises(AudioError, match="stalled|no audio"):
        src.read(timeout_s=0.2)


def test_vanished_device_reconnects_then_errors(monkeypatch):
    src, opened = fake_card(monkeypatch, stall_timeout_s=0.05, reconnect=True, max_reconnects=2)
    src.start()
    opened[-1].active = False  # the device vanished
    with pytest.raises(AudioError, match="reconnect"):
        src.read(timeout_s=0.2)
    assert src.reconnects == 2 and len(opened) == 3
    assert src._next_sample > 0  # the clock jumped over the gap (monotonic time)


def test_reconnect_resumes_stream(monkeypatch):
    src, opened = fake_card(monkeypatch, stall_timeout_s=0.05, reconnect=True)
    src.start()
    opened[-1].active = False
    # after the reopen, data arrives again
    orig = src._handle_stall

    def stall_then_data(dead):
        orig(dead)
        src._callback(np.ones((128, 1), np.float32), 128, None, 0)

    monkeypatch.setattr(src, "_handle_stall", stall_then_data)
    start, blk = src.read(timeout_s=0.5)
    assert src.reconnects == 1 and np.all(blk == 1) and start > 0


def test_parameters_validated():
    with pytest.raises(ParameterError):
        ArraySource(np.zeros(10), 8000, block_size=4)
    with pytest.raises(ParameterError):
        ArraySource(np.zeros(10), 8000, speed=-1)
    with pytest.raises(ParameterError):
        open_source("default", speed=0)


def _fake_sd(monkeypatch, device_rate=None):
    import sounddevice as sd

    def check(device, channels, dtype, extra, samplerate):
        if device_rate is not None and samplerate != device_rate:
            raise ValueError("invalid sample rate")

    monkeypatch.setattr(sd, "OutputStream", FakeOutputStream)
    FakeOutputStream.played = []
    monkeypatch.setattr(sd, "check_output_settings", check)
    monkeypatch.setattr(
        sd, "query_devices", lambda *a, **k: {"default_samplerate": device_rate or 0}
    )


def test_play_is_callback_driven_and_paced_by_the_device_clock(monkeypatch):
    import time

    _fake_sd(monkeypatch)
    sr = 22050
    y = (np.random.default_rng(0).standard_normal(sr) * 0.1).astype(np.float32)  # 1 s
    src = ArraySource(y, sr, block_size=512, speed=1.0, play=True)
    src.start()
    t0 = time.monotonic()
    n = 0
    while (b := src.read()) is not None:
        assert b[0] == n
        n += 512
    wall = time.monotonic() - t0
    src.stop()
    # the device clock runs 4x: the replay follows it (0.25 s), not the wall clock (1 s)
    assert 0.15 < wall < 0.6, wall
    out = np.concatenate(FakeOutputStream.played)
    pre = src._pre  # the pre-roll silence, then the track
    assert pre == round(0.3 * sr) and not out[:pre].any()
    np.testing.assert_array_equal(out[pre : pre + y.size], y)  # the track, handed over
    st = src.stats()
    assert st["output_rate"] == sr and st["output_underflows"] == 0


def test_play_resamples_once_when_the_device_refuses_the_rate(monkeypatch):
    _fake_sd(monkeypatch, device_rate=48000)
    sr = 22050
    y = np.sin(2 * np.pi * 440 * np.arange(sr // 2) / sr).astype(np.float32)
    src = ArraySource(y, sr, block_size=512, speed=1.0, play=True)
    src.start()
    while src.read() is not None:
        pass
    src.stop()
    assert src.stats()["output_rate"] == 48000
    assert abs(src._play_buf.size - src._pre - y.size * 48000 / sr) <= 2
    with pytest.raises(ParameterError):
        ArraySource(y, sr, speed=0.0, play=True)


@pytest.mark.parametrize("rin,rout", [(48000, 22050), (44100, 22050), (16000, 22050)])
def test_stream_resampler_equals_whole_signal_resample_poly(rin, rout):
    from math import gcd

    from scipy.signal import resample_poly

    from learn2dance.realtime.audio.sources import StreamResampler

    x = np.random.default_rng(1).standard_normal(rin).astype(np.float32)
    rs = StreamResampler(rin, rout)
    sizes = np.random.default_rng(2).integers(100, 900, 200)
    out, i = [], 0
    for n in sizes:
        out.append(rs.process(x[i : i + n]))
        i += n
        if i >= x.size:
            break
    y = np.concatenate(out)
    g = gcd(rin, rout)
    ref = resample_poly(x.astype(np.float64), rout // g, rin // g)
    assert y.size > 0.9 * ref.size
    np.testing.assert_allclose(y, ref[: y.size], atol=1e-5)


def test_resampled_source_blocks_at_the_model_rate():
    from learn2dance.realtime.audio.sources import ResampledSource

    x = np.sin(2 * np.pi * 5 * np.arange(48000) / 48000).astype(np.float32)
    src = ResampledSource(ArraySource(x, 48000, block_size=480), 22050, 512)
    src.start()
    blocks = []
    while (b := src.read()) is not None:
        blocks.append(b)
    src.stop()
    assert [b[0] for b in blocks] == [512 * k for k in range(len(blocks))]
    assert all(b[1].shape == (512,) for b in blocks)
    assert len(blocks) >= 22050 // 512 - 2


def test_resampled_source_zeroes_nonfinite_input_before_the_filter():
    """A NaN from a 96 kHz device becomes zeros before resampling (the filter would
    smear it over its taps): the model-rate blocks stay finite, the fault is counted."""
    from learn2dance.realtime.audio.sources import ResampledSource

    x = (0.5 * np.sin(2 * np.pi * 220 * np.arange(96000) / 96000)).astype(np.float32)
    x[5000:5010] = np.nan
    x[20000] = np.inf
    src = ResampledSource(ArraySource(x, 96000, block_size=960), 22050, 512)
    src.start()
    out = []
    while (b := src.read()) is not None:
        out.append(b[1])
    src.stop()
    y = np.concatenate(out)
    assert np.all(np.isfinite(y)) and src.stats()["nonfinite_device_blocks"] == 2
    assert np.abs(y[: len(y) // 2]).max() > 0.4  # the music is still there
