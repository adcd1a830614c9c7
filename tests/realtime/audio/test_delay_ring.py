"""The pass-through's delay ring (:class:`DelayRing`): an exact delay in samples whatever
the callback sizes, silence before, no allocation per call; and the sound-card source's
full-duplex callback around it (driven here without a device)."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from learn2dance.realtime.audio.delay_ring import DelayRing
from learn2dance.realtime.audio.sources import SoundcardSource
from learn2dance.realtime.errors import ParameterError


def _run(ring: DelayRing, x: np.ndarray, sizes: list[int]) -> np.ndarray:
    """Feed ``x`` through ``ring`` in calls of ``sizes`` (cycled); the output stream."""
    out = np.full(x.shape[0], np.nan, np.float32)
    i, k = 0, 0
    while i < x.shape[0]:
        n = min(sizes[k % len(sizes)], x.shape[0] - i)
        ring.process(x[i : i + n], out[i : i + n])
        i, k = i + n, k + 1
    return out


@pytest.mark.parametrize("delay", [0, 1, 37, 511, 512, 4096, 22050])
@pytest.mark.parametrize("sizes", [[512], [1], [7, 300, 1, 2048, 64], [16384], [1000, 16384, 3]])
def test_exact_delay_over_callback_sizes(delay: int, sizes: list[int]):
    rng = np.random.default_rng(delay + len(sizes))
    x = rng.uniform(-1, 1, 60000).astype(np.float32)
    ring = DelayRing(delay)
    y = _run(ring, x, sizes)
    assert np.all(y[: min(delay, x.size)] == 0.0)  # silence until the ring has filled
    np.testing.assert_array_equal(y[delay:], x[: x.size - delay])
    assert ring.oversize_calls == 0
    assert ring.total_written == x.size


def test_random_sizes_and_reset_restart_the_silence():
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, 50000).astype(np.float32)
    ring = DelayRing(1000, max_block=4096)
    sizes = [int(s) for s in rng.integers(1, 4097, 200)]
    np.testing.assert_array_equal(_run(ring, x, sizes)[1000:], x[:-1000])
    ring.reset()
    y = _run(ring, x, sizes[::-1])
    assert np.all(y[:1000] == 0.0)
    np.testing.assert_array_equal(y[1000:], x[:-1000])


def test_set_delay_within_capacity():
    ring = DelayRing(2000, max_block=512)
    assert ring.max_delay == 2000
    ring.set_delay(150)  # shorter than allocated (the output latency taken off)
    x = np.arange(1, 5001, dtype=np.float32)
    y = _run(ring, x, [512, 100])
    assert np.all(y[:150] == 0.0)
    np.testing.assert_array_equal(y[150:], x[:-150])
    with pytest.raises(ParameterError):
        ring.set_delay(2001)
    with pytest.raises(ParameterError):
        ring.set_delay(-1)


def test_oversize_call_is_silence_and_counted():
    ring = DelayRing(10, max_block=64)
    out = np.ones(100, np.float32)
    ring.process(np.ones(100, np.float32), out)
    assert ring.oversize_calls == 1
    assert np.all(out == 0.0)


def _peak_growth(fn, calls: int) -> int:
    """Bytes the traced peak rises above the start while ``fn`` runs ``calls`` times."""
    tracemalloc.start()
    try:
        for _ in range(200):  # warm up, traced (one-time caches; the lead is followed after 1 s)
            fn()
        base, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        for _ in range(calls):
            fn()
        cur, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert cur - base < 512, "memory kept growing"
    return peak - base


def test_process_does_not_allocate():
    n = 4096  # a temporary of one block would be >= 16 KiB
    ring = DelayRing(30000)
    x = np.ones(n, np.float32)
    out = np.zeros(n, np.float32)
    assert _peak_growth(lambda: ring.process(x, out), 2000) < 2048


def _duplex_source(lead_s: float, channels: int = 2, block: int = 256) -> SoundcardSource:
    src = SoundcardSource(
        "none", sample_rate=8000, block_size=block, channels=channels, pass_through=True
    )
    src.set_lead(lead_s)
    src._delay.set_delay(int(round(lead_s * 8000)))
    return src


class _Times:
    currentTime, inputBufferAdcTime, outputBufferDacTime = 100.0, 99.99, 100.05


class _Flags:
    def __init__(self, under: bool = False, over: bool = False) -> None:
        self.output_underflow, self.input_overflow = under, over

    def __bool__(self) -> bool:
        return self.output_underflow or self.input_overflow


def test_duplex_callback_feeds_the_engine_and_delays_the_output():
    src = _duplex_source(0.1)  # 800 samples
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, (8000, 2)).astype(np.float32)
    played = []
    for i in range(0, 8000, 256):
        blk = x[i : i + 256]
        out = np.full((blk.shape[0], 2), np.nan, np.float32)
        src._duplex_callback(blk, out, blk.shape[0], _Times(), _Flags(under=i == 512))
        played.append(out)
    y = np.concatenate(played)
    mono = x.mean(axis=1)
    np.testing.assert_allclose(y[:, 0], y[:, 1])
    assert np.all(y[:800] == 0.0)
    np.testing.assert_allclose(y[800:, 0], mono[:-800], rtol=0, atol=1e-7)
    got = np.zeros(256 * 31, np.float32)
    assert src._ring.read_into(got)  # the engine's ring has the input, undelayed
    np.testing.assert_allclose(got, mono[: got.size], rtol=0, atol=1e-7)
    st = src.stats()["pass_through"]
    assert st["delay_samples"] == 800
    assert st["output_underflows"] == 1 and st["input_overflows"] == 0
    assert src.callback_errors == 0
    # sample 0's capture and play on the monotonic clock, from the latest callback
    assert st["sample0_dac_monotonic"] - st["sample0_adc_monotonic"] == pytest.approx(0.06)
    assert st["input_backlog_ms"] == pytest.approx(10.0)


def test_duplex_callback_does_not_allocate():
    src = _duplex_source(0.5, channels=2, block=2048)  # a mono temporary: 8 KiB
    src._calibrating = True  # the delay calibrated on the output lead, as on a device
    ind = np.ones((2048, 2), np.float32)
    out = np.zeros((2048, 2), np.float32)
    flags = _Flags()

    def call() -> None:
        src._duplex_callback(ind, out, 2048, _Times(), flags)
        src._ring.clear()  # the engine reads it

    assert _peak_growth(call, 2000) < 2048


def test_set_lead_without_pass_through_is_a_no_op():
    src = SoundcardSource("none", sample_rate=8000, block_size=256)
    src.set_lead(1.0)
    assert src._delay is None and "pass_through" not in src.stats()
    with pytest.raises(ParameterError):
        src.set_lead(-1.0)


def test_input_callback_does_not_allocate():
    src = SoundcardSource("none", sample_rate=8000, block_size=2048, channels=2)
    ind = np.ones((2048, 2), np.float32)

    def call() -> None:
        src._callback(ind, 2048, None, _Flags())
        src._ring.clear()

    assert _peak_growth(call, 2000) < 2048
    got = np.zeros(2048, np.float32)
    src._callback(
        np.stack([np.ones(2048), np.zeros(2048)], axis=1).astype(np.float32), 2048, None, _Flags()
    )
    assert src._ring.read_into(got) and np.all(got == 0.5)


def test_duplex_delay_calibrated_on_the_reported_output_lead_during_the_silence():
    src = SoundcardSource("none", sample_rate=8000, block_size=256, pass_through=True)
    src.set_lead(2.0)
    src._delay.set_delay(16000 - 560)  # as opened: the lead less the reported latency
    src._calibrating = True
    times = _Times()  # DAC time - stream time = 50 ms
    rng = np.random.default_rng(2)
    x = rng.uniform(-1, 1, (40192, 1)).astype(np.float32)
    played = []
    for i in range(0, 40192, 256):
        out = np.zeros((256, 2), np.float32)
        src._duplex_callback(x[i : i + 256], out, 256, times, _Flags())
        played.append(out[:, 0])
    y = np.concatenate(played)
    d = 16000 - 400  # the lead less the 50 ms measured
    st = src.stats()["pass_through"]
    assert st["delay_samples"] == d and st["calibrated_output_ms"] == pytest.approx(50.0)
    assert st["calibration_callbacks"] > 10 and not src._calibrating
    assert np.all(y[:d] == 0.0)
    np.testing.assert_array_equal(y[d:], x[: x.shape[0] - d, 0])
