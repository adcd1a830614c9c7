"""The broadcast pass-through's delay: a sample stream delayed by an exact number of
samples, inside a real-time audio callback (``l2d live --pass-through``).

:class:`DelayRing` holds ``delay + max_block`` samples, preallocated. Each call of
:meth:`DelayRing.process` first writes the callback's input samples, then reads the
same number of output samples ``delay`` samples behind them: output sample ``j`` (counted
since :meth:`DelayRing.reset`) is input sample ``j - delay``, silence for ``j < delay``,
whatever the sizes of the calls. Nothing allocates, locks, logs or raises there: the
copies are slice assignments into the ring and into the caller's output array.
"""

from __future__ import annotations

import numpy as np

from learn2dance.realtime.errors import ParameterError

#: the largest callback PortAudio hands the sound-card source (its block size limit)
MAX_BLOCK = 16384


class DelayRing:
    """``out[j] = x[j - delay]`` (silence before) over a stream cut into calls of at most
    ``max_block`` samples."""

    def __init__(self, delay: int, max_block: int = MAX_BLOCK, capacity: int = 0) -> None:
        if max_block < 1:
            raise ParameterError(f"max_block must be >= 1 sample, got {max_block}")
        self.max_block = int(max_block)
        cap = max(int(capacity), int(delay) + self.max_block)
        self._buf = np.zeros(cap, dtype=np.float32)
        self.delay = 0
        self.set_delay(delay)
        self._w = 0  # samples written since reset (monotonic)
        #: calls with more than ``max_block`` samples (answered with silence, counted)
        self.oversize_calls = 0

    @property
    def capacity(self) -> int:
        return int(self._buf.shape[0])

    @property
    def max_delay(self) -> int:
        """The longest delay this ring holds (``capacity - max_block``)."""
        return self.capacity - self.max_block

    @property
    def total_written(self) -> int:
        return self._w

    def set_delay(self, delay: int) -> None:
        """Set the delay in samples (0..:attr:`max_delay`); call before the stream runs,
        then :meth:`reset`."""
        delay = int(delay)
        if not 0 <= delay <= self.capacity - self.max_block:
            raise ParameterError(
                f"delay must be 0..{self.capacity - self.max_block} samples, got {delay}"
            )
        self.delay = delay

    def reset(self) -> None:
        """Start over: silence for the next ``delay`` samples."""
        self._w = 0

    def process(self, x: np.ndarray, out: np.ndarray) -> None:
        """Write the 1-D float32 ``x`` and fill ``out`` (same length) with the samples
        ``delay`` behind it. Allocation-free; for the real-time callback."""
        n = x.shape[0]
        buf, cap = self._buf, self._buf.shape[0]
        if n > self.max_block:  # cannot hold it: silence, and the stream goes on
            self.oversize_calls += 1
            out[:] = 0.0
            self._w += n
            return
        w = self._w
        pos = w % cap
        first = min(n, cap - pos)
        buf[pos : pos + first] = x[:first]
        if first < n:
            buf[: n - first] = x[first:n]
        r = w - self.delay  # absolute index of out[0] in the input stream
        quiet = min(n, max(0, -r))  # output before the first input sample: silence
        if quiet:
            out[:quiet] = 0.0
        if quiet < n:
            m = n - quiet
            pos = (r + quiet) % cap
            first = min(m, cap - pos)
            out[quiet : quiet + first] = buf[pos : pos + first]
            if first < m:
                out[quiet + first : n] = buf[: m - first]
        self._w = w + n
