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
  block by block. ``speed=1`` paces blocks in real time (and ``play=True`` also plays them
  to the output device so the audience hears the music); ``speed=0`` delivers them as fast
  as the engine takes them (tests, batch runs, benchmarks). An :class:`ArraySource` replays
  an in-memory array the same way.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .errors import AudioError, ParameterError

Block = tuple[int, np.ndarray]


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
        self._mono = np.zeros(16384, dtype=np.float32)
        self._stream = None
        self._next_sample = 0
        self._error: BaseException | None = None
        self.status_flags = 0  # PortAudio input overflow / underflow flags seen
        self.callback_errors = 0
        self.reconnects = 0
        self.blocks_read = 0
        self._last_data_wall = 0.0
        self.name = str(device)

    # the real-time callback: copy, count, never raise
    def _callback(self, indata, frames, time_info, status) -> None:  # noqa: ANN001
        try:
            if status:
                self.status_flags += 1
            m = self._mono[:frames]
            if indata.shape[1] == 1:
                m[:] = indata[:, 0]
            else:
                np.mean(indata, axis=1, out=m)
            self._ring.write(m)
        except BaseException as e:  # noqa: BLE001 - must never propagate into PortAudio
            self.callback_errors += 1
            self._error = e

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

    def start(self) -> None:
        self._open()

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
                return start, out
            now = time.monotonic()
            stream = self._stream
            dead = stream is None or not stream.active
            if dead or now - self._last_data_wall > self.stall_timeout_s:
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
        }


# --------------------------------------------------------------------------- files


class ArraySource(AudioSource):
    """Replay an in-memory mono (or (n, ch)) array block by block.

    ``speed=0``: as fast as the consumer reads; ``speed>0``: paced so block k is delivered
    no earlier than ``k * block_size / sample_rate / speed`` wall seconds after start.
    ``play=True`` (with ``speed=1``) also writes the audio to the default output device.
    The last partial block is zero-padded to ``block_size``.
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
    ) -> None:
        if block_size < 16 or block_size > 16384:
            raise ParameterError(f"block_size must be in 16..16384 samples, got {block_size}")
        if speed < 0:
            raise ParameterError(f"speed must be >= 0 (0 = as fast as possible), got {speed}")
        y = np.asarray(samples, dtype=np.float32)
        if y.ndim == 2:
            y = y.mean(axis=1)
        if y.ndim != 1:
            raise ParameterError(f"samples must be (n,) or (n, channels), got shape {y.shape}")
        self.samples = np.ascontiguousarray(y)
        self.sample_rate = int(sample_rate)
        self.block_size = int(block_size)
        self.speed = float(speed)
        self.play = bool(play) and self.speed > 0
        self.output_device = output_device
        self.name = name
        self._pos = 0
        self._t0 = 0.0
        self._out = None
        self.blocks_read = 0
        self.late_blocks = 0

    @property
    def duration_s(self) -> float:
        return len(self.samples) / self.sample_rate

    def start(self) -> None:
        self._pos = 0
        self.blocks_read = 0
        self._t0 = time.monotonic()
        if self.play:
            import sounddevice as sd

            try:
                self._out = sd.OutputStream(
                    device=resolve_device(self.output_device, "output"),
                    samplerate=self.sample_rate,
                    channels=1,
                    dtype="float32",
                    blocksize=self.block_size,
                )
                self._out.start()
            except AudioError:
                raise
            except Exception as e:
                raise AudioError(f"audio output {self.output_device!r}: {e}") from e

    def read(self, timeout_s: float = 1.0) -> Block | None:
        n = len(self.samples)
        if self._pos >= n:
            return None
        start = self._pos
        blk = self.samples[start : start + self.block_size]
        if blk.shape[0] < self.block_size:
            blk = np.concatenate([blk, np.zeros(self.block_size - blk.shape[0], np.float32)])
        else:
            blk = blk.copy()
        self._pos += self.block_size
        if self.speed > 0:
            due = self._t0 + start / self.sample_rate / self.speed
            wait = due - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            elif wait < -0.1:
                self.late_blocks += 1
            if self._out is not None:
                try:
                    self._out.write(blk)  # blocking write paces playback by the device
                except Exception as e:  # noqa: BLE001
                    raise AudioError(f"audio output: {e}") from e
        self.blocks_read += 1
        return start, blk

    def stop(self) -> None:
        o, self._out = self._out, None
        if o is not None:
            try:
                o.stop()
                o.close()
            except Exception:  # noqa: BLE001
                pass

    def stats(self) -> dict:
        return {"dropped_blocks": 0, "late_blocks": self.late_blocks, "overflows": 0}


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
    ) -> None:
        from .audio_io import load_audio

        y, sr = load_audio(path, sr=sample_rate, mono=True)
        super().__init__(
            y,
            sr,
            block_size=block_size,
            speed=speed,
            play=play,
            output_device=output_device,
            name=str(path),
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
) -> AudioSource:
    """``spec`` is ``"default"``, a device index or name, or an existing audio file path."""
    p = Path(spec)
    if spec not in ("", "default") and p.suffix and (p.is_file() or "/" in spec):
        return FileSource(p, sample_rate=sample_rate, block_size=block_size, speed=speed, play=play)
    if speed == 0:
        raise ParameterError("--speed 0 (as fast as possible) needs a file --input, not a device")
    return SoundcardSource(spec, sample_rate=sample_rate, block_size=block_size, channels=channels)
