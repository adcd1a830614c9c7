"""When the sound of an audio time leaves the output (``AudioSource.output_time``): the
stream's sample 0 dated by the median of PortAudio's per-callback DAC times
(:class:`StreamTimes`), for the pass-through's duplex stream (through its ring's delay)
and for ``--play`` (through the pre-roll); driven here without a device, on a fake
monotonic clock."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from learn2dance.realtime.audio import sources
from learn2dance.realtime.audio.sources import (
    ArraySource,
    AudioSource,
    ResampledSource,
    SoundcardSource,
    StreamTimes,
)

SR = 8000


class _Flags:
    output_underflow = input_overflow = False

    def __bool__(self) -> bool:
        return False


class _Clock:
    """A fake ``time`` module for the sources: ``monotonic()`` returns ``now``."""

    def __init__(self) -> None:
        self.now = 0.0

    def monotonic(self) -> float:
        return self.now


def test_stream_times_median_rides_out_late_callbacks_and_resets():
    st = StreamTimes(SR, n=64)
    assert st.sample0() is None
    for k in range(200):  # sample 0 played at 10.0; every 7th callback ran 20 ms late
        n0 = 256 * k
        late = 0.02 if k % 7 == 0 else 0.0
        st.add(mono=10.0 + n0 / SR + late, now=5.0 + n0 / SR, t=5.0 + n0 / SR, index=n0)
    assert st.sample0() == pytest.approx(10.0, abs=1e-9)
    st.add(1.0, 0.0, 1.0, 0)  # no stream time reported: not stored
    st.add(1.0, 1.0, 0.0, 0)  # no DAC time reported: not stored
    assert st.count == 200
    st.reset()
    assert st.sample0() is None


def _duplex(lead_s: float) -> SoundcardSource:
    src = SoundcardSource("none", sample_rate=SR, block_size=256, pass_through=True)
    src.set_lead(lead_s)
    return src


def test_pass_through_output_time_is_the_dac_time_of_the_delayed_sample(monkeypatch):
    clock = _Clock()
    monkeypatch.setattr(sources, "time", clock)
    src = _duplex(1.0)
    src._delay.set_delay(7000)  # the lead less a 125 ms output lead
    assert src.plays_output and src.output_time(0.5) is None  # no callback yet
    x = np.zeros((256, 1), np.float32)
    out = np.zeros((256, 2), np.float32)
    for k in range(100):
        n0 = 256 * k
        now = 100.0 + n0 / SR  # PortAudio's stream time of the callback
        times = SimpleNamespace(
            currentTime=now, inputBufferAdcTime=now - 0.03, outputBufferDacTime=now + 0.125
        )
        # the callback runs 2 ms after its stream time on the monotonic clock (+ 50), one
        # in ten 15 ms later (the interpreter lock)
        clock.now = now - 50.0 + 0.002 + (0.015 if k % 10 == 3 else 0.0)
        src._duplex_callback(x, out, 256, times, _Flags())
    s0 = 100.0 - 50.0 + 0.002 + 0.125  # output sample 0 leaves the DAC then
    # input sample t * SR is played as output sample t * SR + 7000
    assert src.output_time(0.5) == pytest.approx(s0 + 0.5 + 7000 / SR, abs=1e-9)
    st = src.stats()["pass_through"]
    assert st["sample0_dac_monotonic"] == pytest.approx(s0, abs=1e-6)
    assert st["sample0_adc_monotonic"] == pytest.approx(s0 - 0.155, abs=1e-6)
    # after a reconnect the stream's sample 0 is this source's sample _stream_base
    src._stream_base = 4000
    assert src.output_time(0.5) == pytest.approx(s0 + 7000 / SR, abs=1e-9)


def test_without_pass_through_or_play_there_is_no_output_time():
    assert AudioSource().output_time(1.0) is None and not AudioSource.plays_output
    src = SoundcardSource("none", sample_rate=SR, block_size=256)
    assert not src.plays_output and src.output_time(1.0) is None
    rs = ResampledSource(_duplex(1.0), 4000, 128)
    assert rs.plays_output and rs.output_time(1.0) is None
    y = np.zeros(SR, np.float32)
    assert ArraySource(y, SR, speed=1).output_time(0.0) is None


def test_play_output_time_is_the_dac_time_of_the_track_sample(monkeypatch):
    clock = _Clock()
    monkeypatch.setattr(sources, "time", clock)
    src = ArraySource(np.zeros(SR, np.float32), SR, block_size=256, speed=1, play=True)
    assert src.plays_output and src.output_time(0.0) is None
    src._pre = 800  # 0.1 s of pre-roll before the track in the play buffer
    src._play_buf = np.zeros(src._pre + SR, np.float32)
    src._dac_times = StreamTimes(SR)
    out = np.zeros((256, 1), np.float32)
    for k in range(20):
        now = 7.0 + 256 * k / SR
        clock.now = now + 3.0
        times = SimpleNamespace(currentTime=now, outputBufferDacTime=now + 0.2)
        src._callback(out, 256, times, _Flags())
    # buffer sample 0 leaves at 10.2; track time t is buffer sample 800 + t * SR
    assert src.output_time(0.25) == pytest.approx(10.2 + 0.1 + 0.25, abs=1e-9)
