"""Audio sources for the live engine: one interface, two implementations.

Every source delivers mono float32 blocks stamped with the **audio sample counter**
(the index of the block's first sample since the source started), never with the wall
clock. The engine does not know which source it drives::

    src = FileSource("song.ogg", block_size=512, speed=0)     # or SoundcardSource(...)
    src.start()
    while (blk := src.read(timeout_s=1.0)) is not None:
        start_sample, samples = blk            # samples: (block_size,) float32
        ...
    src.stop()

- :class:`SoundcardSource` (sounddevice/PortAudio): the PortAudio callback only mixes the
  channels to mono into a preallocated scratch row and copies it into a preallocated
  :class:`RingBuffer`; no allocation, no logging, no lock. Overflows (the ring is full
  because the engine fell behind) and PortAudio status flags are counted; an exception in
  the callback is caught and flagged, and :meth:`SoundcardSource.read` re-raises it as
  :class:`AudioError` on the engine thread. A device that delivers nothing for
  ``stall_timeout_s`` is reported (``AudioError``) or, with ``reconnect=True``, reopened
  (the sample counter keeps running across the gap, so time stays monotonic).
- :class:`FileSource`: wav/flac/ogg/mp3 (anything :func:`load_audio` reads), replayed
  block by block. ``speed=1`` paces blocks in real time; ``play=True`` also plays the
  file to the output device through a callback-driven stream and paces the replay by the
  device's clock (so the audience hears the music and the dancer follows what is
  played); ``speed=0`` delivers them as fast as the engine takes them (tests, batch runs,
  benchmarks). An :class:`ArraySource` replays an in-memory array the same way.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from learn2dance.realtime.audio.delay_ring import MAX_BLOCK, DelayRing
from learn2dance.realtime.errors import AudioError, ParameterError

Block = tuple[int, np.ndarray]

#: the output latency the pass-through asks for (s): a deep output buffer rides out a
#: late callback on a loaded machine (an output underflow), and costs nothing in sync,
#: since the ring's delay is shortened by the output latency the stream reports
PASS_THROUGH_OUTPUT_LATENCY_S = 0.2
#: the pass-through's delay is calibrated on the output lead reported from this much
#: audio on (s; after the ALSA pulse plugin's start-up stall)
CALIBRATE_FROM_S = 1.0
#: callbacks whose reported DAC times date the output: the median of the last this many
#: (0.74 s at 512 samples, 22050 Hz) is taken, which rides out a callback run late (the
#: interpreter lock) and follows a jump of the output's delay (an underrun) within
#: half of it
STREAM_TIMES = 32
#: the ADC times kept for ``--stats`` (``sample0_adc_monotonic``: the whole show's median
#: up to about 3 minutes, as a recorder of the same input dates it; on the ALSA ``pulse``
#: plugin the reported capture delay saws by about ±4 ms over ~6 s)
ADC_TIMES = 8192


class StreamTimes:
    """The monotonic time of sample 0 of a stream, from PortAudio's per-callback times.

    The audio callback calls :meth:`add` with the callback's ``time.monotonic()``, the
    stream time (``currentTime``), the ADC / DAC time PortAudio reports for the
    callback's first sample and that sample's index: it stores ``time + (monotonic -
    currentTime) - index / rate`` into a preallocated ring (no allocation, no lock).
    Another thread reads :meth:`sample0`, the median of the last :data:`STREAM_TIMES`
    (a torn entry is one outlier of the median)."""

    def __init__(self, rate: float, n: int = STREAM_TIMES) -> None:
        self.rate = float(rate)
        self._v = np.zeros(int(n))
        self.count = 0
        self._cache = (-1, None)

    def reset(self) -> None:
        self.count = 0
        self._cache = (-1, None)

    def add(self, mono: float, now: float, t: float, index: int) -> None:
        """In the callback; ``t`` = 0 (no time reported) is not stored."""
        if t and now:
            c = self.count
            self._v[c % self._v.shape[0]] = t + (mono - now) - index / self.rate
            self.count = c + 1

    def sample0(self) -> float | None:
        """The median monotonic time of sample 0 (None: none reported yet)."""
        c = self.count
        if not c:
            return None
        if self._cache[0] != c:
            self._cache = (c, float(np.median(self._v[: min(c, self._v.shape[0])])))
        return self._cache[1]


class RingBuffer:
    """Single-producer single-consumer float32 ring of ``capacity`` samples.

    The producer (audio callback) calls :meth:`write`; the consumer (engine thread) calls
    :meth:`read_into`. Indices are plain Python ints updated after the data copy, so under
    the GIL the consumer never sees a half-written region; there is no lock. When the ring
    is full the incoming samples are dropped and counted in :attr:`overflow_samples`.
    """

    def __init__(self, capacity: int) -> None:
        if capacity < 2:
            raise ParameterError(f"RingBuffer capacity must be >= 2 samples, got {capacity}")
        self.capacity = int(capacity)
        self._buf = np.zeros(self.capacity, dtype=np.float32)
        self._w = 0  # total samples written (monotonic)
        self._r = 0  # total samples read (monotonic)
        self.overflow_samples = 0
        self.overflow_events = 0

    @property
    def available(self) -> int:
        """Samples written and not yet read."""
        return self._w - self._r

    @property
    def total_written(self) -> int:
        return self._w

    def write(self, x: np.ndarray) -> int:
        """Copy ``x`` (1-D float32) in; returns the number of samples kept. Allocation-free."""
        n = x.shape[0]
        free = self.capacity - (self._w - self._r)
        if n > free:
            self.overflow_samples += n - free
            self.overflow_events += 1
            n = free
            if n <= 0:
                return 0
        pos = self._w % self.capacity
        first = min(n, self.capacity - pos)
        self._buf[pos : pos + first] = x[:first]
        if first < n:
            self._buf[: n - first] = x[first:n]
        self._w += n
        return n

    def read_into(self, out: np.ndarray) -> bool:
        """Fill ``out`` (1-D float32) if enough samples are available; returns success."""
        n = out.shape[0]
        if self._w - self._r < n:
            return False
        pos = self._r % self.capacity
        first = min(n, self.capacity - pos)
        out[:first] = self._buf[pos : pos + first]
        if first < n:
            out[first:] = self._buf[: n - first]
        self._r += n
        return True

    def clear(self) -> None:
        self._r = self._w


class AudioSource:
    """The interface the engine drives. Subclasses set ``sample_rate`` and ``block_size``."""

    sample_rate: int
    block_size: int
    #: True for sources whose samples arrive in real time and cannot be re-read (devices)
    is_live: bool = False
    #: a short human-readable name (device name or file path)
    name: str = "source"

    def start(self) -> None:
        """Open the device / file. Blocks are available from :meth:`read` afterwards."""

    def read(self, timeout_s: float = 1.0) -> Block | None:
        """Next ``(start_sample, samples)`` block, or ``None`` at the end of the stream.

        ``samples`` is a (block_size,) float32 array owned by the caller (a fresh copy; the
        engine may keep it). Raises :class:`AudioError` for a device that failed or stalled.
        """
        raise NotImplementedError

    def stop(self) -> None:
        """Close the device / file; safe to call twice."""

    #: True for a source that plays its audio to an output device (``--play``,
    #: ``--pass-through``): :meth:`output_time` then dates when it is heard
    plays_output: bool = False

    def output_time(self, t: float) -> float | None:
        """When the sound of audio time ``t`` (s, the block stamps' clock) leaves the
        output device, on ``time.monotonic()``, from the DAC times the device reports;
        None when it plays nothing or has reported no times yet."""
        return None

    def stats(self) -> dict:
        """Counters for ``--stats``: ``dropped_blocks``, ``overflows``, ``reconnects``..."""
        return {}

    def __enter__(self) -> AudioSource:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


# --------------------------------------------------------------------------- devices


def resolve_device(device: str | int | None, kind: str = "input") -> int | None:
    """Turn ``"default"`` / ``None`` / an index / a (sub)string of a device name into a
    PortAudio device index (``None`` = the default device). Raises :class:`AudioError`
    listing the devices when nothing matches."""
    import sounddevice as sd

    if device is None or device == "default" or device == "":
        return None
    if isinstance(device, int) or (isinstance(device, str) and device.isdigit()):
        idx = int(device)
        try:
            info = sd.query_devices(idx)
        except Exception as e:  # sounddevice raises ValueError / PortAudioError
            raise AudioError(f"audio device {idx}: {e}") from e
        if info[f"max_{kind}_channels"] < 1:
            raise AudioError(f"audio device {idx} ({info['name']}) has no {kind} channels")
        return idx
    devs = sd.query_devices()
    matches = [
        i
        for i, d in enumerate(devs)
        if device.lower() in d["name"].lower() and d[f"max_{kind}_channels"] > 0
    ]
    if not matches:
        names = "; ".join(f"{i}: {d['name']}" for i, d in enumerate(devs))
        raise AudioError(f"no {kind} audio device matches {device!r} (devices: {names})")
    exact = [i for i in matches if devs[i]["name"].lower() == device.lower()]
    return (exact or matches)[0]


def mix_mono(indata: np.ndarray, m: np.ndarray) -> None:
    """The channels of ``indata`` (frames, channels) averaged into ``m`` (frames,), in
    place: for the audio callback (``np.mean(axis=1, out=m)`` allocates an iteration
    buffer, 32 KiB at 2048 frames)."""
    m[:] = indata[:, 0]
    ch = indata.shape[1]
    if ch > 1:
        for c in range(1, ch):
            np.add(m, indata[:, c], out=m)
        np.multiply(m, 1.0 / ch, out=m)


class SoundcardSource(AudioSource):
    """Live input from a sound card through sounddevice (PortAudio).

    Parameters
    ----------
    device : "default", a device index, or a substring of its name (see ``l2d live --help``)
    sample_rate : Hz (22050, 44100, 48000 ...)
    block_size : samples per delivered block (also the PortAudio block size)
    channels : input channels opened; they are averaged to mono in the callback
    ring_seconds : ring-buffer capacity in seconds of audio
    stall_timeout_s : no samples for this long while running = a stalled / vanished device
    reconnect : reopen a stalled device (up to ``max_reconnects`` times) instead of raising
    pass_through : broadcast mode (``l2d live --pass-through``): open ONE full-duplex
        stream (input and output in the same callback, paced together) and
        play the input, mixed to mono, to ``pass_through_device`` (None: the input
        device), delayed so that it is *heard* :meth:`set_lead` seconds after it was
        captured, as the engine's delayed poses are: the callback copies the input into
        the engine's ring and into a preallocated :class:`DelayRing` of ``lead_s -
        output latency`` samples (the stream's reported output latency; silence until it
        fills), whose output it writes to the device. Rule: a pose stamped ``t`` leaves
        the engine when it has read the audio up to ``t + lead_s``, i.e. ``lead_s`` +
        the input latency after ``t`` was captured; the sound of ``t`` leaves the
        callback ``ring delay`` + the input latency after its capture and is heard the
        output latency later; the input latency is on both sides.
    """

    is_live = True

    def __init__(
        self,
        device: str | int | None = "default",
        *,
        sample_rate: int = 44100,
        block_size: int = 512,
        channels: int = 1,
        ring_seconds: float = 4.0,
        stall_timeout_s: float = 2.0,
        reconnect: bool = True,
        max_reconnects: int = 5,
        pass_through: bool = False,
        pass_through_device: str | int | None = None,
    ) -> None:
        if block_size < 16 or block_size > 16384:
            raise ParameterError(f"block_size must be in 16..16384 samples, got {block_size}")
        if channels < 1:
            raise ParameterError(f"channels must be >= 1, got {channels}")
        self.device = device
        self.sample_rate = int(sample_rate)
        self.block_size = int(block_size)
        self.channels = int(channels)
        self.stall_timeout_s = float(stall_timeout_s)
        self.reconnect = bool(reconnect)
        self.max_reconnects = int(max_reconnects)
        cap = max(int(ring_seconds * sample_rate), 4 * self.block_size)
        self._ring = RingBuffer(cap)
        # callback scratch: preallocated for the largest block PortAudio may hand us
        self._mono = np.zeros(MAX_BLOCK, dtype=np.float32)
        self._stream = None
        self._next_sample = 0
        self._error: BaseException | None = None
        self.status_flags = 0  # PortAudio input overflow / underflow flags seen
        self.callback_errors = 0
        self.reconnects = 0
        self.blocks_read = 0
        self._last_data_wall = 0.0
        self.name = str(device)
        self.pass_through = bool(pass_through)
        self.pass_through_device = pass_through_device
        self.lead_s = 0.0
        self._delay: DelayRing | None = None  # the pass-through ring (set_lead)
        self._pt_out = np.zeros(MAX_BLOCK, dtype=np.float32)  # callback scratch
        self.pt_name = ""
        self.pt_latency = (0.0, 0.0)  # the duplex stream's (input, output) latency, s
        #: the latest duplex callback's (monotonic, stream time, ADC time, DAC time, the
        #: samples before its first one since the stream opened)
        self._pt_clock = np.zeros(5)
        self._pt_cal = np.zeros(2)  # the output leads measured: sum, count (_calibrate)
        #: the duplex stream's sample 0 on the monotonic clock: played (DAC), captured (ADC)
        self._dac_times = StreamTimes(self.sample_rate)
        self._adc_times = StreamTimes(self.sample_rate, ADC_TIMES)
        #: this source's sample index of the open stream's sample 0 (a reconnect's gap)
        self._stream_base = 0
        self._calibrating = False
        #: a full-duplex stream on the ALSA ``pulse`` plugin delivers nothing for ~2 s
        #: after its first callbacks: its first block may take this much longer
        self._grace_s = 4.0 if self.pass_through else 0.0
        self._got_data = False
        self.output_underflows = 0  # PortAudio flags seen by the duplex callback
        self.input_overflows = 0
        if self.pass_through:
            self.set_lead(0.0)

    def set_lead(self, lead_s: float) -> None:
        """Broadcast mode: the pass-through is heard ``lead_s`` after its capture (see
        the class docstring); before :meth:`start`. No effect without ``pass_through``."""
        if not 0 <= lead_s <= 120:
            raise ParameterError(f"lead_s must be in 0..120 s, got {lead_s}")
        if not self.pass_through:
            return
        self.lead_s = float(lead_s)
        self._delay = DelayRing(int(round(self.lead_s * self.sample_rate)))

    # the real-time callback: copy, count, never raise
    def _callback(self, indata, frames, time_info, status) -> None:  # noqa: ANN001
        try:
            if status:
                self.status_flags += 1
            m = self._mono[:frames]
            mix_mono(indata, m)
            self._ring.write(m)
        except BaseException as e:  # noqa: BLE001 - must never propagate into PortAudio
            self.callback_errors += 1
            self._error = e

    # the full-duplex callback (pass-through): the same, and the delayed mono to outdata
    def _duplex_callback(self, indata, outdata, frames, time_info, status) -> None:  # noqa: ANN001
        try:
            if status:
                self.status_flags += 1
                if status.output_underflow:
                    self.output_underflows += 1
                if status.input_overflow:
                    self.input_overflows += 1
            m = self._mono[:frames]
            mix_mono(indata, m)
            self._ring.write(m)
            if self._calibrating:
                self._calibrate(time_info, frames)
            o = self._pt_out[:frames]
            self._delay.process(m, o)
            outdata[:] = o[:, None]
            mono, now = time.monotonic(), time_info.currentTime
            adc, dac = time_info.inputBufferAdcTime, time_info.outputBufferDacTime
            n0 = self._delay.total_written - frames
            c = self._pt_clock  # the latest callback's times (they date sample 0)
            c[0], c[1], c[2], c[3], c[4] = mono, now, adc, dac, n0
            self._dac_times.add(mono, now, dac, n0)
            self._adc_times.add(mono, now, adc, n0)
        except BaseException as e:  # noqa: BLE001 - must never propagate into PortAudio
            outdata.fill(0)
            self.callback_errors += 1
            self._error = e

    def _calibrate(self, time_info, frames: int) -> None:  # noqa: ANN001
        """In the callback, while the pass-through still plays the ring's initial
        silence (where a change of its delay is not heard): the ring's delay from the
        output's lead PortAudio reports in each callback (DAC time - stream time),
        averaged over the callbacks from :data:`CALIBRATE_FROM_S` of audio on (after the
        ALSA ``pulse`` plugin's start-up), instead of the stream's reported latency."""
        d, cal = self._delay, self._pt_cal
        w = d.total_written
        ahead = time_info.outputBufferDacTime - time_info.currentTime
        if w + 2 * frames > d.delay or not 0.0 < ahead < 2.0:
            self._calibrating = w + 2 * frames <= d.delay  # past the silence: frozen
            return
        if w < CALIBRATE_FROM_S * self.sample_rate:
            return
        cal[0] += ahead
        cal[1] += 1.0
        new = int(round((self.lead_s - cal[0] / cal[1]) * self.sample_rate))
        new = min(d.max_delay, max(0, new))
        if w + 2 * frames <= new:
            d.delay = new

    def _duplex_stream(self, sd, idx: int | None, ch: int):  # noqa: ANN001, ANN202
        """The pass-through's full-duplex stream (opened, not started), its ring delay
        set from the stream's reported output latency."""
        spec = self.pass_through_device
        out = resolve_device(self.device if spec in (None, "") else spec, "output")
        oinfo = (
            sd.query_devices(out, "output") if out is not None else sd.query_devices(kind="output")
        )
        och = min(2, int(oinfo["max_output_channels"])) or 1
        stream = sd.Stream(
            device=(idx, out),
            samplerate=self.sample_rate,
            blocksize=self.block_size,
            channels=(ch, och),
            dtype="float32",
            latency=(
                "high",
                max(PASS_THROUGH_OUTPUT_LATENCY_S, 4 * self.block_size / self.sample_rate),
            ),
            callback=self._duplex_callback,
        )
        self.pt_name = f"{oinfo['name']}"
        self.pt_latency = (float(stream.latency[0]), float(stream.latency[1]))
        ring = self._delay
        ring.set_delay(
            min(
                ring.max_delay, max(0, round((self.lead_s - self.pt_latency[1]) * self.sample_rate))
            )
        )
        ring.reset()
        self._pt_clock[:] = 0.0
        self._dac_times.reset()
        self._adc_times.reset()
        self._pt_cal[:] = 0.0
        self._calibrating = True
        return stream

    def _open(self) -> None:
        import sounddevice as sd

        idx = resolve_device(self.device, "input")
        try:
            info = (
                sd.query_devices(idx, "input")
                if idx is not None
                else sd.query_devices(kind="input")
            )
            self.name = f"{info['name']}"
            ch = min(self.channels, int(info["max_input_channels"])) or 1
            if self.pass_through:
                self._stream = self._duplex_stream(sd, idx, ch)
                # the stream's input sample 0 is read after what the ring still holds
                self._stream_base = self._next_sample + self._ring.available
            else:
                self._stream = sd.InputStream(
                    device=idx,
                    samplerate=self.sample_rate,
                    blocksize=self.block_size,
                    channels=ch,
                    dtype="float32",
                    callback=self._callback,
                )
            self._stream.start()
        except AudioError:
            raise
        except Exception as e:
            raise AudioError(
                f"audio input {self.device!r}: cannot open at {self.sample_rate} Hz, "
                f"{self.channels} ch ({type(e).__name__}: {e})"
            ) from e
        self._last_data_wall = time.monotonic()
        self._got_data = False

    def start(self) -> None:
        self._open()

    @property
    def plays_output(self) -> bool:  # type: ignore[override]
        return self.pass_through

    def output_time(self, t: float) -> float | None:
        """Pass-through: when the sound of audio time ``t`` leaves the output, on the
        monotonic clock: input sample ``t * rate`` is played as the stream's output
        sample D (the ring's delay) later, dated by the median of the DAC times PortAudio
        reports (:class:`StreamTimes`). None without pass-through or stream times."""
        s0 = self._dac_times.sample0() if self._delay is not None else None
        if s0 is None or not self.pass_through:
            return None
        n = t * self.sample_rate - self._stream_base + self._delay.delay
        return s0 + n / self.sample_rate

    def _close_stream(self) -> None:
        s, self._stream = self._stream, None
        if s is not None:
            try:
                s.stop()
                s.close()
            except Exception:  # noqa: BLE001 - closing a dead device must not fail
                pass

    def stop(self) -> None:
        self._close_stream()

    def read(self, timeout_s: float = 1.0) -> Block | None:
        if self._error is not None:
            e, self._error = self._error, None
            raise AudioError(f"audio input {self.name!r}: callback failed ({e!r})")
        out = np.empty(self.block_size, dtype=np.float32)
        while True:
            if self._ring.read_into(out):
                start = self._next_sample
                self._next_sample += self.block_size
                self.blocks_read += 1
                self._last_data_wall = time.monotonic()
                self._got_data = True
                return start, out
            now = time.monotonic()
            stream = self._stream
            dead = stream is None or not stream.active
            limit = self.stall_timeout_s + (self._grace_s if not self._got_data else 0.0)
            if dead or now - self._last_data_wall > limit:
                self._handle_stall(dead)
                continue
            time.sleep(min(0.002, self.block_size / self.sample_rate / 4))

    def _handle_stall(self, dead: bool) -> None:
        what = "stopped" if dead else f"delivered no audio for {self.stall_timeout_s:.1f} s"
        if not self.reconnect or self.reconnects >= self.max_reconnects:
            raise AudioError(
                f"audio input {self.name!r} {what} (device unplugged or stalled); "
                f"{self.reconnects} reconnect(s) tried"
            )
        self._close_stream()
        self.reconnects += 1
        gap = int(self.stall_timeout_s * self.sample_rate)
        # keep the clock monotonic across the gap: the missing audio counts as time passed
        self._next_sample += gap - gap % self.block_size
        time.sleep(0.2)
        try:
            self._open()
        except AudioError:
            if self.reconnects >= self.max_reconnects:
                raise
            self._last_data_wall = time.monotonic()

    def stats(self) -> dict:
        return {
            "overflows": self._ring.overflow_events,
            "overflow_samples": self._ring.overflow_samples,
            "dropped_blocks": int(np.ceil(self._ring.overflow_samples / self.block_size)),
            "status_flags": self.status_flags,
            "callback_errors": self.callback_errors,
            "reconnects": self.reconnects,
            **({"pass_through": self.pass_through_stats()} if self.pass_through else {}),
        }

    def pass_through_stats(self) -> dict:
        """``--stats`` ``source.pass_through``: the output device, the ring's delay, the
        duplex stream's reported latencies and the PortAudio under/overflow flags."""
        d = self._delay
        return {
            "device": self.pt_name,
            "lead_s": self.lead_s,
            "delay_samples": d.delay if d is not None else 0,
            "delay_s": round(d.delay / self.sample_rate, 6) if d is not None else 0.0,
            "input_latency_ms": round(self.pt_latency[0] * 1e3, 2),
            "output_latency_ms": round(self.pt_latency[1] * 1e3, 2),
            "output_underflows": self.output_underflows,
            "input_overflows": self.input_overflows,
            "oversize_calls": d.oversize_calls if d is not None else 0,
            "calibrated_output_ms": round(self._pt_cal[0] / self._pt_cal[1] * 1e3, 2)
            if self._pt_cal[1]
            else None,
            "calibration_callbacks": int(self._pt_cal[1]),
            **self._pt_clock_stats(),
        }

    def _pt_clock_stats(self) -> dict:
        """The monotonic times (``time.monotonic()``, s) of sample 0 of the stream's
        input, extrapolated back from the ADC times PortAudio reports, and of the
        output's sample 0 (its DAC times), the medians of the last callbacks
        (:class:`StreamTimes`), i.e. PortAudio's view of the pass-through's timing in its
        steady state (None when the host API reports no stream times); from the latest
        callback, ``input_backlog_ms``: how long before the callback its input was
        captured (the ALSA ``pulse`` plugin's start-up can leave a lasting backlog, on
        the sound and the poses alike) and ``output_ahead_ms``."""
        mono, now, adc, dac, _ = (float(v) for v in self._pt_clock)
        a0, d0 = self._adc_times.sample0(), self._dac_times.sample0()
        if not mono or not now:
            return {"sample0_adc_monotonic": None, "sample0_dac_monotonic": None}
        return {
            "sample0_adc_monotonic": round(a0, 6) if a0 is not None else None,
            "sample0_dac_monotonic": round(d0, 6) if d0 is not None else None,
            "input_backlog_ms": round((now - adc) * 1e3, 2) if adc else None,
            "output_ahead_ms": round((dac - now) * 1e3, 2) if dac else None,
        }


class StreamResampler:
    """Block-wise rational resampling (``up / down``) equal to a whole-signal
    :func:`scipy.signal.resample_poly` away from the signal's start.

    Input is processed in chunks whose start is a multiple of ``down`` input samples (so
    the output grid lines up) with ``ctx`` input samples of context on each side (longer
    than the polyphase filter's half length), so the result does not depend on how the
    input was cut into blocks. Latency: up to one chunk plus ``ctx`` input samples.
    """

    def __init__(self, rate_in: int, rate_out: int, chunk_s: float = 0.01) -> None:
        from math import gcd

        if rate_in < 1000 or rate_out < 1000:
            raise ParameterError(f"sample rates must be >= 1000 Hz, got {rate_in} -> {rate_out}")
        g = gcd(int(rate_in), int(rate_out))
        self.up, self.down = int(rate_out) // g, int(rate_in) // g
        half = 10 * max(self.up, self.down) // self.up + 2  # filter half length (input)
        self.ctx = self.down * int(np.ceil(half / self.down))
        self.chunk = self.down * max(1, int(round(chunk_s * rate_in / self.down)))
        self._buf = np.zeros(self.ctx, np.float32)  # [ctx of past, pending input ...]

    def process(self, x: np.ndarray) -> np.ndarray:
        """Feed input samples; returns the output samples now final (float32)."""
        from scipy.signal import resample_poly

        self._buf = np.concatenate([self._buf, np.asarray(x, np.float32)])
        n = (self._buf.size - 2 * self.ctx) // self.chunk * self.chunk
        if n <= 0:
            return np.zeros(0, np.float32)
        seg = self._buf[: n + 2 * self.ctx]
        y = resample_poly(seg.astype(np.float64), self.up, self.down)
        a = self.ctx * self.up // self.down
        out = y[a : a + n * self.up // self.down].astype(np.float32)
        self._buf = self._buf[n:]
        return out


class ResampledSource(AudioSource):
    """Wraps a source (a sound card opened at its own rate) and delivers blocks of
    ``block_size`` samples at ``sample_rate`` (the model's rate), stamped with the
    resampled sample counter. A gap in the inner counter (a reconnect) is carried over."""

    def __init__(self, inner: AudioSource, sample_rate: int, block_size: int) -> None:
        self.inner = inner
        self.sample_rate = int(sample_rate)
        self.block_size = int(block_size)
        self.is_live = inner.is_live
        self.name = f"{inner.name} ({inner.sample_rate} Hz -> {self.sample_rate} Hz)"
        self._rs = StreamResampler(inner.sample_rate, self.sample_rate)
        self._pending = np.zeros(0, np.float32)
        self._next = 0  # output sample counter of the next block
        self._inner_next = 0
        self.nonfinite_blocks = 0  #: device blocks with NaN / inf, zeroed before resampling

    def set_lead(self, lead_s: float) -> None:
        """The inner source's :meth:`SoundcardSource.set_lead` (the pass-through)."""
        if hasattr(self.inner, "set_lead"):
            self.inner.set_lead(lead_s)

    @property
    def plays_output(self) -> bool:  # type: ignore[override]
        return self.inner.plays_output

    def output_time(self, t: float) -> float | None:
        """The inner source's (the resampler is aligned: audio time ``t`` is the same
        instant at both rates)."""
        return self.inner.output_time(t)

    def start(self) -> None:
        self.inner.start()
        self.name = f"{self.inner.name} ({self.inner.sample_rate} Hz -> {self.sample_rate} Hz)"

    def read(self, timeout_s: float = 1.0) -> Block | None:
        while self._pending.size < self.block_size:
            b = self.inner.read(timeout_s)
            if b is None:
                return None
            s0, x = b
            if s0 > self._inner_next:  # the inner clock jumped (reconnect): keep the gap
                gap = (s0 - self._inner_next) * self.sample_rate // self.inner.sample_rate
                self._next += gap - gap % self.block_size
            self._inner_next = s0 + x.shape[0]
            if not np.all(np.isfinite(x)):  # before the filter smears a NaN over its taps
                self.nonfinite_blocks += 1
                x = np.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0)
            self._pending = np.concatenate([self._pending, self._rs.process(x)])
        blk = self._pending[: self.block_size].copy()
        self._pending = self._pending[self.block_size :]
        start = self._next
        self._next += self.block_size
        return start, blk

    def stop(self) -> None:
        self.inner.stop()

    def stats(self) -> dict:
        st = dict(self.inner.stats())
        st["device_rate"] = self.inner.sample_rate
        st["nonfinite_device_blocks"] = self.nonfinite_blocks
        return st


# --------------------------------------------------------------------------- files


class ArraySource(AudioSource):
    """Replay an in-memory mono (or (n, ch)) array block by block.

    ``speed=0``: as fast as the consumer reads; ``speed>0``: paced so block k is delivered
    no earlier than ``k * block_size / sample_rate / speed`` wall seconds after start.
    The last partial block is zero-padded to ``block_size``.

    ``play=True`` (needs ``speed=1``) plays the audio to ``output_device`` through a
    **callback-driven** PortAudio output stream, and the replay is then **paced by the
    device's clock**: the callback only copies the next samples of a buffer prepared at
    :meth:`start` (the whole track, resampled once if the device does not take the
    model's rate) and counts what it handed over; :meth:`read` releases block k once the
    device has taken its samples (the count is interpolated with the wall clock between
    callbacks so blocks flow evenly). The engine's audio clock thus follows what is
    played, an engine hiccup never starves the device, and the device never runs dry
    because of the engine. The track is preceded by ``preroll_s`` of silence and
    :meth:`start` returns once the device has taken it: an output that is slow to start
    (PulseAudio's ALSA plugin here takes ~70 ms, then nothing for ~2 s, then runs at
    1.000x) delays the show instead of stalling it in its first bars. Stats:
    ``output_underflows``, ``output_latency_ms``, ``output_rate``, ``output_start_s``
    (the start-up wait), ``device_clock_rate`` (audio seconds per wall second, ~1.0).

    ``lead_s`` (broadcast mode, ``l2d live --delay-bars``; with ``play``): the replay runs
    ``lead_s`` ahead of what the audience *hears* (the device's position minus its output
    latency), so the sound comes ``lead_s`` after the engine took it, as the engine's
    delayed outputs do; the track is followed by ``lead_s`` of silence, so that the
    device has played all of it when the replay ends.
    """

    def __init__(
        self,
        samples: np.ndarray,
        sample_rate: int,
        *,
        block_size: int = 512,
        speed: float = 0.0,
        play: bool = False,
        output_device: str | int | None = None,
        name: str = "array",
        stall_timeout_s: float = 2.0,
        preroll_s: float = 0.3,
        lead_s: float = 0.0,
    ) -> None:
        if block_size < 16 or block_size > 16384:
            raise ParameterError(f"block_size must be in 16..16384 samples, got {block_size}")
        if speed < 0:
            raise ParameterError(f"speed must be >= 0 (0 = as fast as possible), got {speed}")
        if play and speed != 1.0:
            raise ParameterError(f"play=True (--play) needs speed 1 (real time), got {speed}")
        y = np.asarray(samples, dtype=np.float32)
        if y.ndim == 2:
            y = y.mean(axis=1)
        if y.ndim != 1:
            raise ParameterError(f"samples must be (n,) or (n, channels), got shape {y.shape}")
        self.samples = np.ascontiguousarray(y)
        self.sample_rate = int(sample_rate)
        self.block_size = int(block_size)
        self.speed = float(speed)
        self.play = bool(play)
        self.output_device = output_device
        self.name = name
        self.stall_timeout_s = float(stall_timeout_s)
        self.preroll_s = max(0.0, float(preroll_s))
        self.lead_s = 0.0
        self._tail = 0  # samples of silence after the track (lead_s)
        self.set_lead(lead_s)
        self._pre = 0  # silence samples (at out_rate) before the track in the play buffer
        self.output_start_s = 0.0
        self._pos = 0
        self._t0 = 0.0
        self.blocks_read = 0
        self.late_blocks = 0
        # playback (callback) state
        self._stream = None
        self._play_buf = self.samples
        self.out_rate = self.sample_rate
        self.latency_s = 0.0
        self.underflows = 0
        self._played = 0  # samples (at out_rate) handed to the device, written by callback
        self._cb_t = 0.0
        self._cb_n = 0
        self._t_end = 0.0
        self._dac_times = StreamTimes(self.sample_rate)  # the play buffer's sample 0 (DAC)

    @property
    def duration_s(self) -> float:
        return len(self.samples) / self.sample_rate

    def set_lead(self, lead_s: float) -> None:
        """Set ``lead_s`` (see the class docstring; before :meth:`start`; only with
        ``play``: without an output device there is no sound to delay)."""
        if not 0 <= lead_s <= 120:
            raise ParameterError(f"lead_s must be in 0..120 s, got {lead_s}")
        self.lead_s = float(lead_s) if self.play else 0.0
        self._tail = int(round(self.lead_s * self.sample_rate))

    # ---------------------------------------------------------------- playback
    def _callback(self, outdata, frames, time_info, status) -> None:  # noqa: ANN001
        # real-time thread: copy and count only (no allocation, no lock, never raise)
        try:
            if status.output_underflow:
                self.underflows += 1
            buf = self._play_buf
            p, n = self._played, buf.shape[0]
            k = max(0, min(frames, n - p))
            outdata[:k, 0] = buf[p : p + k]
            outdata[k:, 0] = 0.0
            mono = self._cb_t = time.monotonic()
            self._cb_n = frames
            self._played = p + frames
            if time_info is not None:
                self._dac_times.add(mono, time_info.currentTime, time_info.outputBufferDacTime, p)
        except BaseException:  # noqa: BLE001 - must never propagate into PortAudio
            outdata.fill(0)

    def _open_output(self) -> None:
        import sounddevice as sd

        dev = resolve_device(self.output_device, "output")
        try:
            try:  # the model's rate if the device takes it, else the device's own rate
                sd.check_output_settings(dev, 1, "float32", None, self.sample_rate)
                self.out_rate = self.sample_rate
            except Exception:  # noqa: BLE001 - PortAudio says no: use the device rate
                info = sd.query_devices(dev, "output")
                self.out_rate = int(info["default_samplerate"]) or self.sample_rate
            y = self.samples
            if self.out_rate != self.sample_rate:
                from math import gcd

                from scipy.signal import resample_poly

                g = gcd(self.out_rate, self.sample_rate)
                y = resample_poly(y, self.out_rate // g, self.sample_rate // g)
            self._pre = int(round(self.preroll_s * self.out_rate))
            tail = int(round(self.lead_s * self.out_rate))
            buf = np.zeros(self._pre + y.shape[0] + tail, np.float32)  # silence, track, tail
            buf[self._pre : self._pre + y.shape[0]] = y
            self._play_buf = buf
            self._played = 0
            self._dac_times = StreamTimes(self.out_rate)
            self._stream = sd.OutputStream(
                device=dev,
                samplerate=self.out_rate,
                channels=1,
                dtype="float32",
                blocksize=int(round(self.block_size * self.out_rate / self.sample_rate)),
                latency="high",
                callback=self._callback,
            )
            self._stream.start()
        except Exception as e:  # noqa: BLE001
            self._stream = None
            raise AudioError(
                f"audio output {self.output_device or 'default'}: cannot play at "
                f"{self.out_rate} Hz ({type(e).__name__}: {e})"
            ) from e
        self.latency_s = float(self._stream.latency)
        t_open = self._cb_t = time.monotonic()
        # wait for the device to take the pre-roll (its clock is running steadily then)
        while self._played < self._pre:
            if time.monotonic() - self._cb_t > self.stall_timeout_s + 3.0:
                self.stop()
                raise AudioError(
                    f"audio output {self.output_device or 'default'}: the device did not "
                    f"start (no callback for {self.stall_timeout_s + 3.0:g} s)"
                )
            time.sleep(0.002)
        self._t0 = time.monotonic()
        self.output_start_s = self._t0 - t_open

    def _device_position(self) -> float:
        """Track samples (at ``sample_rate``) the device has taken, interpolated since
        the last callback (the pre-roll excluded)."""
        dt = time.monotonic() - self._cb_t
        pos = self._played - self._cb_n + min(self._cb_n, dt * self.out_rate) - self._pre
        return pos * self.sample_rate / self.out_rate

    @property
    def plays_output(self) -> bool:  # type: ignore[override]
        return self.play

    def output_time(self, t: float) -> float | None:
        """``play``: when track time ``t`` leaves the output device, on the monotonic
        clock (the play buffer's sample 0 dated by the median of the DAC times PortAudio
        reports, :class:`StreamTimes`, plus the pre-roll and ``t``); else None."""
        s0 = self._dac_times.sample0() if self.play else None
        return None if s0 is None else s0 + self._pre / self.out_rate + t

    def clock_rate(self) -> float | None:
        """Audio seconds the device took per wall second so far (None before 1 s)."""
        if not self.play or not self._t0:
            return None
        wall = (self._t_end or time.monotonic()) - self._t0
        if wall < 1.0:
            return None
        pos = min(self._device_position(), self.samples.shape[0])
        return round(pos / self.sample_rate / wall, 4)

    # ---------------------------------------------------------------- interface
    def start(self) -> None:
        self._pos = 0
        self.blocks_read = 0
        self._t_end = 0.0
        self._t0 = time.monotonic()
        if self.play:
            self._open_output()

    def read(self, timeout_s: float = 1.0) -> Block | None:
        n = len(self.samples) + self._tail
        if self._pos >= n:
            self._t_end = self._t_end or time.monotonic()
            return None
        start = self._pos
        e = min(start + self.block_size, n)
        if self._stream is not None:  # paced by the device clock (lead_s ahead of the ear)
            ahead = (self.lead_s - self.latency_s) * self.sample_rate if self.lead_s else 0.0
            while self._device_position() + ahead < e:
                if time.monotonic() - self._cb_t > self.stall_timeout_s:
                    raise AudioError(
                        f"audio output {self.output_device or 'default'} stalled: no "
                        f"callback for {self.stall_timeout_s:g} s"
                    )
                time.sleep(0.002)
        elif self.speed > 0:
            due = self._t0 + start / self.sample_rate / self.speed
            wait = due - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            elif wait < -0.1:
                self.late_blocks += 1
        blk = np.zeros(self.block_size, np.float32)
        e = min(e, len(self.samples))
        if e > start:
            blk[: e - start] = self.samples[start:e]
        self._pos = start + self.block_size
        self.blocks_read += 1
        return start, blk

    def stop(self) -> None:
        o, self._stream = self._stream, None
        if o is not None:
            self._t_end = self._t_end or time.monotonic()
            try:
                o.stop()
                o.close()
            except Exception:  # noqa: BLE001
                pass

    def stats(self) -> dict:
        st = {"dropped_blocks": 0, "late_blocks": self.late_blocks, "overflows": 0}
        if self.play:
            st.update(
                output_underflows=self.underflows,
                output_latency_ms=round(self.latency_s * 1e3, 1),
                output_rate=self.out_rate,
                output_start_s=round(self.output_start_s, 3),
                device_clock_rate=self.clock_rate(),
                output_delay_s=self.lead_s,
            )
        return st


class FileSource(ArraySource):
    """Replay an audio file (wav, flac, ogg, mp3), resampled to ``sample_rate`` if given.

    See :class:`ArraySource` for ``speed`` and ``play``.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        sample_rate: int | None = None,
        block_size: int = 512,
        speed: float = 0.0,
        play: bool = False,
        output_device: str | int | None = None,
        lead_s: float = 0.0,
    ) -> None:
        from learn2dance.realtime.audio.files import load_audio

        y, sr = load_audio(path, sr=sample_rate, mono=True)
        super().__init__(
            y,
            sr,
            block_size=block_size,
            speed=speed,
            play=play,
            output_device=output_device,
            name=str(path),
            lead_s=lead_s,
        )
        self.path = Path(path)


def open_source(
    spec: str,
    *,
    sample_rate: int = 44100,
    block_size: int = 512,
    speed: float = 1.0,
    play: bool = False,
    channels: int = 1,
    output_device: str | int | None = None,
) -> AudioSource:
    """``spec`` is ``"default"``, a device index or name, or an existing audio file path."""
    p = Path(spec)
    if spec not in ("", "default") and p.suffix and (p.is_file() or "/" in spec):
        return FileSource(
            p,
            sample_rate=sample_rate,
            block_size=block_size,
            speed=speed,
            play=play,
            output_device=output_device,
        )
    if speed == 0:
        raise ParameterError("--speed 0 (as fast as possible) needs a file --input, not a device")
    return SoundcardSource(spec, sample_rate=sample_rate, block_size=block_size, channels=channels)
